"""Reduced nonholonomic model of a WIP robot, eqs. (1)-(3).

    q̇ = G(q) ν                                   (1)
    ν̇ = −M⁻¹(q) (c(q, ν) − E τ)                 (2)

M, c and E are Pinocchio's full-model terms projected through the rolling-without-slipping
constraint: with the planar root joint's velocity in its local frame the map G_pin from ν to
Pinocchio's velocity is constant, so M = G_pinᵀ M_pin G_pin, c = G_pinᵀ h_pin(q, G_pin ν) and
E = G_pinᵀ B_pin, which comes out exactly as eq. (3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wipmpc.jit import kernel
from wipmpc.robot.description import Robot


@dataclass(frozen=True)
class RobotState:
    """The robot state x = (q, ν) in reduced coordinates.

    Attributes:
        q: (x [m], y [m], θ [rad], φ [rad], q_a [rad]), shape (4 + n_a,).
        nu: (v [m/s], ω [rad/s], v_φ [rad/s], v_a [rad/s]), shape (3 + n_a,).
    """

    q: np.ndarray
    nu: np.ndarray

    @property
    def eta(self) -> np.ndarray:
        """The pitch state η = (φ, v_φ)."""
        return np.array([self.q[3], self.nu[2]])


def kinematic_map(q: np.ndarray) -> np.ndarray:
    """G(q) of eq. (1): q̇ = G(q) ν, shape (4 + n_a, 3 + n_a)."""
    n_a = q.shape[0] - 4
    G = np.zeros((4 + n_a, 3 + n_a))
    G[0, 0] = np.cos(q[2])
    G[1, 0] = np.sin(q[2])
    G[2, 1] = 1.0
    G[3, 2] = 1.0
    G[4:, 3:] = np.eye(n_a)
    return G


def q_dot(q: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """q̇ = G(q) ν, eq. (1), without building G."""
    qd = np.empty_like(q)
    qd[0] = nu[0] * np.cos(q[2])
    qd[1] = nu[0] * np.sin(q[2])
    qd[2] = nu[1]
    qd[3] = nu[2]
    qd[4:] = nu[3:]
    return qd


def actuation_matrix(robot: Robot) -> np.ndarray:
    """E of eq. (3): E = G_pinᵀ B_pin, shape (3 + n_a, 2 + n_a)."""
    return robot.G_pin.T @ robot.B_pin


@kernel("void(f8[:, :], f8[:, :], f8[:, :])")
def reduced_inertia(M_pin, G, M):
    """M = G_pinᵀ M_pin G_pin of eq. (2) into ``M``, M_pin read off its upper triangle (CRBA's)."""
    nvp, nv = G.shape
    MG = np.empty((nvp, nv))
    for i in range(nvp):
        for c in range(nv):
            acc = 0.0
            for k in range(nvp):
                acc += (M_pin[i, k] if i <= k else M_pin[k, i]) * G[k, c]
            MG[i, c] = acc
    for r in range(nv):
        for c in range(nv):
            acc = 0.0
            for k in range(nvp):
                acc += G[k, r] * MG[k, c]
            M[r, c] = acc


def mass_matrix(robot: Robot, data: object, q: np.ndarray) -> np.ndarray:
    """Reduced inertia matrix M(q) = G_pinᵀ M_pin G_pin of eq. (2)."""
    q_pin = robot.pin_configuration(q)
    M_pin = pin.crba(robot.model, data, q_pin)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    return robot.G_pin.T @ M_pin @ robot.G_pin


def bias_forces(robot: Robot, data: object, q: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Reduced force vector c(q, ν) (gravity, centrifugal, Coriolis) of eq. (2)."""
    q_pin = robot.pin_configuration(q)
    return robot.G_pin.T @ pin.nonLinearEffects(robot.model, data, q_pin, robot.G_pin @ nu)


def dynamics_terms(robot: Robot, data: object, q: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M(q), c(q, ν)) of eq. (2)."""
    return mass_matrix(robot, data, q), bias_forces(robot, data, q, nu)


def forward_dynamics(
    robot: Robot, data: object, q: np.ndarray, nu: np.ndarray, tau: np.ndarray, E: np.ndarray | None = None
) -> np.ndarray:
    """ν̇ = −M⁻¹ (c − E τ), eq. (2)."""
    M, c = dynamics_terms(robot, data, q, nu)
    E = actuation_matrix(robot) if E is None else E
    return np.linalg.solve(M, E @ tau - c)


def mechanical_energy(robot: Robot, data: object, q: np.ndarray, nu: np.ndarray) -> float:
    """Kinetic plus potential energy [J]: ½ νᵀ M ν + gravity potential."""
    M = mass_matrix(robot, data, q)
    potential = pin.computePotentialEnergy(robot.model, data, robot.pin_configuration(q))
    return float(0.5 * nu @ M @ nu + potential)
