"""The robot's own full nonlinear model (1)-(2), integrated by fixed-step RK4.

The plant applies the URDF's joint damping and Coulomb friction exactly as the robot carries them
(whatever the joint map's ``model_joint_friction`` says about the controller): the smooth model
τ_f = −b q̇ − τ_c tanh(q̇/ε), ε = 0.05 rad/s, of :mod:`wipmpc.robot.joint_dynamics`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from wipmpc.dynamics.forward_dynamics import ReducedDynamics
from wipmpc.dynamics.reduced_model import RobotState, actuation_matrix, dynamics_terms, q_dot
from wipmpc.plants.plant import register
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import friction_in_reduced

if TYPE_CHECKING:
    from wipmpc.problem import Problem


class ReducedModelPlant:
    """Integrates eqs. (1)-(2) (not the prediction model) with the torque held over each step.

    Args:
        robot: The robot model (the plant may be a different Robot than the controller's).
        substep_s: RK4 step [s]; each ``step`` is split into equal substeps no longer than this.
    """

    name = "reduced"
    joint_stops = False  # no mechanical joint limits: a load beyond the motors moves the joint past its limit

    def __init__(self, robot: Robot, substep_s: float = 0.005) -> None:
        self.robot = robot
        self.substep_s = float(substep_s)
        self.data = robot.model.createData()
        self.E = actuation_matrix(robot)
        self._q = np.zeros(robot.nq)
        self._nu = np.zeros(robot.nv)
        self._forces: dict[int, np.ndarray] = {}
        friction = robot.friction
        self._friction = None if friction is None or friction.is_zero else friction
        # the fast evaluation of eq. (2) (same function as dynamics_terms + solve, fewer copies)
        self._dynamics = ReducedDynamics(robot, self._friction)

    def reset(self, state: RobotState) -> None:
        """Places the robot in ``state``."""
        self._q = np.array(state.q, dtype=float)
        self._nu = np.array(state.nu, dtype=float)

    @property
    def state(self) -> RobotState:
        """The current state (copies)."""
        return RobotState(q=self._q.copy(), nu=self._nu.copy())

    def set_external_force(self, frame: str, force_world: np.ndarray) -> None:
        """Applies a world-frame force [N] at the origin of ``frame`` (held until set again)."""
        fid = self.robot.frame_id(self.robot.point_frame(frame))
        force = np.asarray(force_world, dtype=float)
        if np.any(force):
            self._forces[fid] = force.copy()
        else:
            self._forces.pop(fid, None)

    def _generalized_external_force(self, q: np.ndarray) -> np.ndarray:
        """Σ G_pinᵀ J_frameᵀ F: the external forces projected on ν (they do work through ν only)."""
        total = np.zeros(self.robot.nv)
        q_pin = self.robot.pin_configuration(q)
        for fid, force in self._forces.items():
            J = pin.computeFrameJacobian(self.robot.model, self.data, q_pin, fid, pin.LOCAL_WORLD_ALIGNED)
            total += self.robot.G_pin.T @ (J[:3].T @ force)
        return total

    def _deriv_reference(self, q: np.ndarray, nu: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇, ν̇) of eqs. (1)-(2) through :func:`dynamics_terms` (the straightforward route)."""
        M, c = dynamics_terms(self.robot, self.data, q, nu)
        rhs = self.E @ tau - c - friction_in_reduced(self._friction, self.robot.G_pin, nu)  # eq. (2)
        if self._forces:
            rhs = rhs + self._generalized_external_force(q)
        return q_dot(q, nu), np.linalg.solve(M, rhs)

    def _deriv(self, q: np.ndarray, nu: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇, ν̇) of eqs. (1)-(2): M = G_pinᵀ M_pin G_pin, c = G_pinᵀ h_pin, ν̇ = M⁻¹(Eτ − c)."""
        force = self._generalized_external_force(q) if self._forces else None
        return self._dynamics.derivative(q, nu, tau, force)

    def step(self, tau: np.ndarray, duration_s: float) -> RobotState:
        """RK4 over ``duration_s`` with τ saturated at ±τ_M and held."""
        tau = np.clip(np.asarray(tau, dtype=float), -self.robot.tau_limit, self.robot.tau_limit)
        n = max(1, int(np.ceil(duration_s / self.substep_s - 1e-9)))
        h = duration_s / n
        q, nu = self._q, self._nu
        for _ in range(n):
            k1q, k1v = self._deriv(q, nu, tau)
            k2q, k2v = self._deriv(q + 0.5 * h * k1q, nu + 0.5 * h * k1v, tau)
            k3q, k3v = self._deriv(q + 0.5 * h * k2q, nu + 0.5 * h * k2v, tau)
            k4q, k4v = self._deriv(q + h * k3q, nu + h * k3v, tau)
            q = q + (h / 6.0) * (k1q + 2 * k2q + 2 * k3q + k4q)
            nu = nu + (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v)
        self._q, self._nu = q, nu
        return self.state

    def close(self) -> None:
        """Nothing to free."""


@register("reduced")
def reduced_plant(problem: Problem) -> ReducedModelPlant:
    """The reduced-model plant of a problem; it integrates the perturbed copy of the robot.

    The controller keeps ``problem.robot``; the plant gets :func:`~wipmpc.robot.perturb.perturb_robot`
    of the scenario's model mismatch and payload.
    """
    from wipmpc.robot.perturb import perturb_robot

    where = f"{problem.scenario.source}: [disturbances]"
    robot = perturb_robot(problem.robot, problem.scenario.disturbances.perturbation, where)
    return ReducedModelPlant(robot, substep_s=problem.scenario.simulation.substep)
