"""Inertial parameters of the robot model and the regressor of eq. (2) in them.

Each Pinocchio joint j carries one rigid-body inertia with the 10 dynamic parameters

    π_j = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)    (about the joint origin)

and the inverse dynamics is linear in them, τ_pin = Y(q, v, a) π (``pin.computeJointTorqueRegressor``).
Through the rolling constraint (eq. 2: M = G_pinᵀ M_pin G_pin, c = G_pinᵀ h_pin) the reduced
model is linear in them too:

    M(q) ν̇ + c(q, ν) = G_pinᵀ Y(q, G_pin ν, G_pin ν̇) π.                (2'')

The controller adapts a few of them (:mod:`wipmpc.ismpc.adaptation`): π = π₀ + C θ, with θ a
small vector of physical quantities. Three kinds of column of C:

- ``body``: the mass and first moment (m, m c) of one joint's inertia (the body: the URDF's root
  link and every link locked to it) — a CoM offset and a mass error of that body;
- ``payload``: a point mass at a frame's origin (a hand), added to its parent joint — a payload;
- ``scale``: one factor on π₀ of every link but the adapted bodies — the arms' and the wheels' masses
  and inertias wrong by the same factor (on the adapted bodies too, it ran against their own mass:
  body −6.5 kg, scale +0.42 on a robot whose links were all × 0.72, and the robot fell).

θ is estimated in units of its typical size (``InertialParameterSet.size``), so that one
covariance setting fits kilograms and kilogram-metres alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from wipmpc.robot.description import Robot

#: The Pinocchio joint of the body (the URDF's root link and every link locked to it).
BODY_JOINT = "base_pitch"


@dataclass(frozen=True)
class InertialParameterSet:
    """The adapted parameters θ and how they enter the model: π = π₀ + C θ.

    Attributes:
        names: One name per entry of θ, e.g. "body.mass", "body.mc_x", "payload[left_hand].mass", "scale".
        units: The unit of each entry ("kg", "kg·m", "1").
        C: Shape (10 (njoints − 1), p): the change of the stacked π of every joint per unit of θ.
        size: Typical size of each entry (θ is estimated in these units).
        lower, upper: Physical bounds on θ (a payload's mass ≥ 0, a body mass > 0, ...).
        pi_nominal: π₀ of every joint but the universe, stacked, shape (10 (njoints − 1),).
        joints: The Pinocchio joints whose π changes with θ.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    C: np.ndarray
    size: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    pi_nominal: np.ndarray
    joints: tuple[int, ...] = ()

    @property
    def p(self) -> int:
        """Number of adapted parameters."""
        return len(self.names)


def dynamic_parameters(model: Any) -> np.ndarray:
    """π of every joint but the universe, stacked (Pinocchio's regressor order), shape (10 (njoints − 1),)."""
    return np.concatenate([np.asarray(model.inertias[j].toDynamicParameters()) for j in range(1, model.njoints)])


def point_mass_parameters(mass: float, position: np.ndarray) -> np.ndarray:
    """π of a point mass at ``position`` of its joint's frame: (m, m p, m(|p|² I − p pᵀ) in π's order)."""
    p = np.asarray(position, dtype=float)
    I = mass * (p @ p * np.eye(3) - np.outer(p, p))
    return np.r_[mass, mass * p, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]]


def inertia_is_physical(pi_j: np.ndarray) -> bool:
    """Whether one joint's π is a rigid body: m > 0 and a positive definite rotational inertia at the CoM."""
    if pi_j[0] <= 0.0:
        return bool(pi_j[0] == 0.0 and not np.any(pi_j[1:]))  # a joint with no body at all
    inertia = pin.Inertia.FromDynamicParameters(np.asarray(pi_j, dtype=float))
    return bool(np.linalg.eigvalsh(np.asarray(inertia.inertia)).min() > 0.0)


def set_dynamic_parameters(model: Any, pi: np.ndarray, joints: tuple[int, ...] | None = None) -> None:
    """Writes the stacked π into ``model.inertias`` (of ``joints``; None: every joint but the universe).

    A joint whose π is zero gets ``Inertia.Zero()`` (its CoM m c / m is undefined).
    """
    for j in range(1, model.njoints) if joints is None else joints:
        pi_j = np.asarray(pi[10 * (j - 1) : 10 * j], dtype=float)
        model.inertias[j] = pin.Inertia.FromDynamicParameters(pi_j) if np.any(pi_j) else pin.Inertia.Zero()


def joints_of(C: np.ndarray) -> tuple[int, ...]:
    """The Pinocchio joints whose π the columns of C change."""
    rows = np.flatnonzero(np.any(C != 0.0, axis=1))
    return tuple(sorted({int(r) // 10 + 1 for r in rows}))


def parameter_set(
    robot: Robot, bodies: tuple[str, ...] = ("body",), payloads: tuple[str, ...] = (), scale: bool = False
) -> InertialParameterSet:
    """The parameters θ to adapt and their map C into π (see the module docstring).

    Args:
        robot: The nominal model (π₀ is read from it).
        bodies: "body" (the root link) or frame/link names: the mass and first moment of the
            inertia of each one's joint.
        payloads: Hand labels or frame names: a point mass at each frame's origin.
        scale: One factor on π₀ of every link but the adapted bodies.

    Raises:
        UnknownNameError: A name is neither "body", a hand label nor a frame of the model.
    """
    model = robot.model
    pi0 = dynamic_parameters(model)
    total = robot.total_mass
    columns: list[np.ndarray] = []
    names: list[str] = []
    units: list[str] = []
    size: list[float] = []
    lower: list[float] = []
    upper: list[float] = []

    def column() -> np.ndarray:
        return np.zeros(pi0.size)

    body_joints: set[int] = set()
    for body in bodies:
        joint = model.getJointId(BODY_JOINT) if body == "body" else model.frames[robot.frame_id(body)].parentJoint
        body_joints.add(joint)
        m_j = float(model.inertias[joint].mass)
        m_ref = m_j if m_j > 0.0 else 0.1 * total
        for k, (label, unit) in enumerate((("mass", "kg"), ("mc_x", "kg·m"), ("mc_y", "kg·m"), ("mc_z", "kg·m"))):
            col = column()
            col[10 * (joint - 1) + k] = 1.0
            columns.append(col)
            names.append(f"{body}.{label}")
            units.append(unit)
            if k == 0:  # the mass stays within [½, 2] of its model value
                size.append(0.3 * m_ref)
                lower.append(-0.5 * m_j)
                upper.append(m_ref)
            else:  # the CoM within 20 cm of the model's
                size.append(0.05 * m_ref)
                lower.append(-0.2 * m_ref)
                upper.append(0.2 * m_ref)
    for frame_name in payloads:
        frame = model.frames[robot.frame_id(robot.hands.get(frame_name, frame_name))]
        col = column()
        joint = frame.parentJoint
        col[10 * (joint - 1) : 10 * joint] = point_mass_parameters(1.0, np.asarray(frame.placement.translation))
        columns.append(col)
        names.append(f"payload[{frame.name}].mass")
        units.append("kg")
        size.append(0.05 * total)
        lower.append(0.0)
        upper.append(0.5 * total)
    if scale:  # the links whose mass and first moment are not adapted on their own (arms, wheels)
        col = pi0.copy()
        for joint in body_joints:
            col[10 * (joint - 1) : 10 * joint] = 0.0
        columns.append(col)
        names.append("scale")
        units.append("1")
        size.append(0.3)
        lower.append(-0.5)
        upper.append(1.0)
    C = np.stack(columns, axis=1) if columns else np.zeros((pi0.size, 0))
    return InertialParameterSet(
        names=tuple(names),
        units=tuple(units),
        C=C,
        size=np.array(size),
        lower=np.array(lower),
        upper=np.array(upper),
        pi_nominal=pi0,
        joints=joints_of(C),
    )


def reduced_regressor(robot: Robot, data: object, q: np.ndarray, nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    """G_pinᵀ Y(q, G_pin ν, G_pin ν̇) of eq. (2''): M ν̇ + c = (this) π, shape (nv, 10 (njoints − 1))."""
    G = robot.G_pin
    Y = pin.computeJointTorqueRegressor(robot.model, data, robot.pin_configuration(q), G @ nu, G @ nu_dot)
    return G.T @ Y
