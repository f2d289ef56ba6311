"""The fast evaluation of eqs. (1)-(2) and its RK4 step, shared by the reduced plant and the controller.

    q̇ = G(q) ν                                               (1)
    M(q) ν̇ + c(q, ν) + G_pinᵀ τ_f(G_pin ν) = E τ + f          (2)

with τ_f the joint friction (:mod:`wipmpc.robot.joint_dynamics`) and f a generalized force (the
plant's external pushes, the controller's disturbance estimate ŵ). The same function as
:func:`wipmpc.dynamics.reduced_model.forward_dynamics` (plus friction), with fewer copies: one
CRBA, one bias-force evaluation and a Cholesky solve per call.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from wipmpc.dynamics.reduced_model import actuation_matrix, q_dot
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import JointFriction


class ReducedDynamics:
    """(q̇, ν̇) of eqs. (1)-(2) for one robot; holds its own ``pinocchio.Data`` (one instance per thread).

    Args:
        robot: The robot model.
        friction: The joint friction to apply (None or zero: none); it can be changed per call.
    """

    def __init__(self, robot: Robot, friction: JointFriction | None = None) -> None:
        self.robot = robot
        self.data = robot.model.createData()
        self.E = actuation_matrix(robot)
        self.friction = None if friction is None or friction.is_zero else friction
        self._G = robot.G_pin
        self._GT = np.ascontiguousarray(robot.G_pin.T)
        self._q_pin = robot.q_pin_reference.copy()
        self._data_M = robot.model.createData()  # CRBA only: its lower triangle is never written
        M = pin.crba(robot.model, robot.model.createData(), pin.neutral(robot.model) + 0.1)
        self._crba_fills_lower = bool(np.any(np.tril(M, -1) != 0.0))

    def derivative(
        self,
        q: np.ndarray,
        nu: np.ndarray,
        tau: np.ndarray,
        force: np.ndarray | None = None,
        friction: JointFriction | bool | None = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(q̇, ν̇): ν̇ = M⁻¹(E τ − c − G_pinᵀ τ_f + f), eq. (2).

        Args:
            q: Configuration, shape (4 + n_a,).
            nu: Velocities, shape (3 + n_a,).
            tau: Torques [N·m], shape (2 + n_a,).
            force: Generalized force f added to the right-hand side, or None.
            friction: ``True``: :attr:`friction`; otherwise the friction to apply (None: none).
        """
        model = self.robot.model
        q_pin = self.robot.pin_configuration(q, self._q_pin)
        M_pin = pin.crba(model, self._data_M, q_pin)
        if not self._crba_fills_lower:
            M_pin = M_pin + M_pin.T - np.diag(np.diag(M_pin))
        v_pin = self._G @ nu
        h_pin = pin.nonLinearEffects(model, self.data, q_pin, v_pin)
        f = self.friction if friction is True else friction
        if isinstance(f, JointFriction) and not f.is_zero:
            h_pin = h_pin + f.torque_pin(v_pin)
        rhs = self.E @ tau - self._GT @ h_pin  # eq. (2)
        if force is not None:
            rhs = rhs + force
        _, nu_dot, info = lapack.dposv(self._GT @ M_pin @ self._G, rhs)
        if info != 0:  # not positive definite (cannot happen for a physical model): the LU route
            nu_dot = np.linalg.solve(self._GT @ M_pin @ self._G, rhs)
        return q_dot(q, nu), nu_dot

    def rk4(
        self,
        q: np.ndarray,
        nu: np.ndarray,
        tau: np.ndarray,
        duration_s: float,
        substeps: int,
        force: np.ndarray | None = None,
        friction: JointFriction | bool | None = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(q, ν) after ``duration_s`` with τ and f held: ``substeps`` classical RK4 steps."""
        h = duration_s / substeps
        for _ in range(substeps):
            k1q, k1v = self.derivative(q, nu, tau, force, friction)
            k2q, k2v = self.derivative(q + 0.5 * h * k1q, nu + 0.5 * h * k1v, tau, force, friction)
            k3q, k3v = self.derivative(q + 0.5 * h * k2q, nu + 0.5 * h * k2v, tau, force, friction)
            k4q, k4v = self.derivative(q + h * k3q, nu + h * k3v, tau, force, friction)
            q = q + (h / 6.0) * (k1q + 2 * k2q + 2 * k3q + k4q)
            nu = nu + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v)
        return q, nu
