"""Applying a :class:`~wipmpc.robot.perturbation.ModelPerturbation` to a Pinocchio robot model.

The reduced-model plant is built on the perturbed copy while the controller keeps the nominal
robot: the controller's model is then wrong by exactly the perturbation.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.robot.description import Robot, build_robot, load_joint_map
from wipmpc.robot.joint_dynamics import JointFriction
from wipmpc.robot.perturbation import JOINT_FRICTION_KEYS, ModelPerturbation

#: The Pinocchio joint that carries the body (the URDF's root link and every link locked to it).
BODY_JOINT = "base_pitch"


def check_perturbation(perturbation: ModelPerturbation, where: str = "perturbation") -> None:
    """Rejects scales that are not positive or values that are not finite.

    Raises:
        ConfigError: A scale is ≤ 0, the payload mass is < 0, or a value is not finite.
    """
    for key in ("mass_scale", "inertia_scale", "wheel_radius_scale"):
        value = getattr(perturbation, key)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(where, f"{key} must be > 0, got {value!r}")
    if not (math.isfinite(perturbation.friction_scale) and perturbation.friction_scale >= 0):
        raise ConfigError(where, f"friction_scale must be ≥ 0, got {perturbation.friction_scale!r}")
    for key in JOINT_FRICTION_KEYS:
        value = getattr(perturbation, key)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(where, f"{key} must be ≥ 0, got {value!r}")
    if not (math.isfinite(perturbation.payload_mass) and perturbation.payload_mass >= 0):
        raise ConfigError(where, f"payload_mass must be ≥ 0, got {perturbation.payload_mass!r}")
    if len(perturbation.com_offset) != 3 or not all(math.isfinite(v) for v in perturbation.com_offset):
        raise ConfigError(where, f"com_offset needs 3 finite entries, got {perturbation.com_offset!r}")


def perturb_robot(robot: Robot, perturbation: ModelPerturbation, where: str = "perturbation") -> Robot:
    """A copy of ``robot`` whose Pinocchio model is the "real" robot described by ``perturbation``.

    In this order: the wheel radius is changed by rebuilding the robot from its joint map with the
    ``wheel_radius`` override (so R, G_pin and the axle height change together); every link mass is
    multiplied by ``mass_scale`` and every rotational inertia (about the link's centre of mass) by
    ``inertia_scale``; the centre of mass of the URDF's root link (the body) moves by ``com_offset``
    in its frame (the links locked to it stay where they are); and a point mass
    ``payload_mass`` is appended to the parent joint of the payload frame at that frame's origin
    (not scaled); the joint damping and friction are multiplied by ``friction_scale``, then the
    extra wheel and arm damping and friction are added (:func:`plant_friction`).
    The identity perturbation returns ``robot`` itself.

    Args:
        robot: The nominal robot (left unchanged).
        perturbation: How the plant differs from it.
        where: Prefix of error messages (e.g. the scenario file and key).

    Returns:
        The perturbed robot; same coordinates, actuators and limits as ``robot``.

    Raises:
        ConfigError: A value is out of range, or the wheel radius must change but the robot has
            no joint-map file to rebuild from.
        UnknownNameError: The payload frame is neither a hand label nor a frame of the model.
    """
    import pinocchio as pin

    check_perturbation(perturbation, where)
    if perturbation.is_identity:
        return robot
    p = perturbation
    if p.payload_mass > 0:
        robot.hand_frame(p.payload_frame, f"{where}: payload_frame")  # fail before any work
    if p.wheel_radius_scale != 1.0:
        source = Path(robot.source)
        if not source.is_file():
            raise ConfigError(where, f"wheel_radius_scale needs the robot's joint-map file, not '{robot.source}'")
        jm = dataclasses.replace(load_joint_map(source), wheel_radius=robot.R * p.wheel_radius_scale)
        robot = build_robot(jm)
    model = pin.Model(robot.model)
    for jid in range(1, model.njoints):
        inertia = model.inertias[jid]
        if inertia.mass == 0.0:
            continue
        model.inertias[jid] = pin.Inertia(
            inertia.mass * p.mass_scale, np.array(inertia.lever), np.array(inertia.inertia) * p.inertia_scale
        )
    if any(p.com_offset):
        # the root link's own mass moves (as in the MuJoCo plant); links locked to it stay
        jid = model.getJointId(BODY_JOINT)
        root = next(f for f in model.frames if f.parentJoint == jid and f.type == pin.FrameType.BODY)
        mass = root.inertia.mass * p.mass_scale
        lever = root.placement.act(np.array(root.inertia.lever))
        offset = root.placement.rotation @ np.asarray(p.com_offset, dtype=float)
        model.inertias[jid] = _move_point_mass(model.inertias[jid], mass, lever, lever + offset)
    if p.payload_mass > 0:
        frame = model.frames[model.getFrameId(robot.hand_frame(p.payload_frame))]
        point = pin.Inertia(p.payload_mass, np.array(frame.placement.translation), np.zeros((3, 3)))
        model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + point
    return dataclasses.replace(robot, model=model, friction=plant_friction(robot, p))


def plant_friction(robot: Robot, perturbation: ModelPerturbation) -> JointFriction | None:
    """The joint friction the plant applies: the URDF's × ``friction_scale`` plus the extra values.

    The extra ``wheel_*`` and ``arm_*`` damping and Coulomb friction go on the wheel joints and the
    joints of q_a through the same smooth model as the URDF's (:mod:`wipmpc.robot.joint_dynamics`);
    the controller's robot keeps its own friction, so they are a mismatch its estimator absorbs.

    Returns:
        None when the robot has no friction and the perturbation adds none.
    """
    p = perturbation
    friction = robot.friction
    if friction is not None and p.friction_scale != 1.0:
        friction = friction.scaled(p.friction_scale)
    extra = p.extra_joint_friction(robot.actuator_names)
    if not extra:
        return friction
    if friction is None:
        nv = robot.model.nv
        friction = JointFriction(np.zeros(nv), np.zeros(nv), {name: (0.0, 0.0) for name in robot.actuator_names})
    index = {name: int(robot.model.joints[robot.model.getJointId(name)].idx_v) for name in extra}
    return friction.plus(extra, index)


def _move_point_mass(inertia: Any, mass: float, old: np.ndarray, new: np.ndarray) -> Any:
    """``inertia`` with a part of mass ``mass`` moved from point ``old`` to ``new`` (parallel axes)."""
    import pinocchio as pin

    def steiner(m: float, p: np.ndarray) -> np.ndarray:  # m (|p|² I − p pᵀ)
        return m * (p @ p * np.eye(3) - np.outer(p, p))

    total = inertia.mass
    com = np.array(inertia.lever)
    first_moment = total * com + mass * (new - old)
    about_origin = np.array(inertia.inertia) + steiner(total, com) - steiner(mass, old) + steiner(mass, new)
    com_new = first_moment / total
    return pin.Inertia(total, com_new, about_origin - steiner(total, com_new))
