"""The IS-MPC controller object: ``step(t, state) -> torques``, one QP per control step.

    auxiliary trajectory (8) -> prediction model (9) -> tail and stability row (10)-(13)
    -> torque rows (15) -> cost L_r + L_u + L_a -> QP -> u^k -> τ^k by eq. (17)

No simulator is needed: a user's real-time loop calls :meth:`ISMPC.step` every δ seconds.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.constraints import torque_limit_rows
from wipmpc.ismpc.cost import arm_cost, input_cost, task_cost
from wipmpc.ismpc.pitch_cost import pitch_cost
from wipmpc.ismpc.prediction import (
    HorizonModel,
    Trajectory,
    auxiliary_trajectory,
    initial_auxiliary,
    linearize_horizon,
    rollout,
)
from wipmpc.ismpc.qp import QP
from wipmpc.ismpc.stability import TerminalPitch, stability_row, terminal_pitch
from wipmpc.ismpc.state_limits import limit_rows
from wipmpc.references.trajectories import Reference
from wipmpc.robot.description import Robot
from wipmpc.solvers.registry import check_solver, solve_qp
from wipmpc.tasks.task import Task

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Plan:
    """What one controller step computed.

    Attributes:
        t: Time of the step [s].
        tau: Torque to apply, eq. (17), saturated at ±τ_M [N·m].
        tau_commanded: Eq. (17) before saturation [N·m].
        U: The inputs u^k..u^{k+N−1}, shape (N, 2 + n_a).
        prediction: Predicted states x^{k+i|k}, i = 0..N.
        tail: The terminal pitch model and its unstable mode (eqs. 10-12).
        qp_ok: Whether the QP was solved (else U is the shifted previous solution).
        qp_status: The backend's word.
        timing_ms: Wall time per phase: "linearization", "build", "solve", "total".
        qp: The QP that was solved (for checks and diagnostics).
        model: The prediction model (9) along the auxiliary trajectory.
        slack: Slacks of the soft state limits (zero when every limit holds in the prediction).
    """

    t: float
    tau: np.ndarray
    tau_commanded: np.ndarray
    U: np.ndarray
    prediction: Trajectory
    tail: TerminalPitch
    qp_ok: bool
    qp_status: str
    timing_ms: dict[str, float]
    qp: QP
    model: HorizonModel
    slack: np.ndarray


def with_soft_rows(qp: QP, C: np.ndarray, P: np.ndarray, d: np.ndarray, rho1: float, rho2: float) -> QP:
    """Appends slacks s ≥ 0 and the rows C U − P s ≤ d to a QP over U, with cost ρ₁ Σs + ρ₂ ‖s‖²."""
    n, ns = qp.H.shape[0], P.shape[1]
    if ns == 0:
        return qp
    H = np.zeros((n + ns, n + ns))
    H[:n, :n] = qp.H
    H[n:, n:] = 2.0 * rho2 * np.eye(ns)
    g = np.r_[qp.g, np.full(ns, rho1)]
    blocks = []
    rhs = []
    if qp.G is not None:
        blocks.append(np.hstack([qp.G, np.zeros((qp.G.shape[0], ns))]))
        rhs.append(qp.h)
    blocks.append(np.hstack([C, -P]))
    rhs.append(d)
    blocks.append(np.hstack([np.zeros((ns, n)), -np.eye(ns)]))
    rhs.append(np.zeros(ns))
    A = None if qp.A is None else np.hstack([qp.A, np.zeros((qp.A.shape[0], ns))])
    return QP(H=H, g=g, G=np.vstack(blocks), h=np.concatenate(rhs), A=A, b=qp.b)


class ISMPC:
    """Intrinsically Stable MPC for a WIP robot (Sect. IV).

    Args:
        robot: The robot model.
        task: The task function h, J (eq. 7).
        reference: The desired task trajectory r_d(t).
        config: Horizon, sampling time, weights, stability constraint switch, QP solver.
    """

    def __init__(self, robot: Robot, task: Task, reference: Reference, config: ISMPCConfig) -> None:
        check_solver(config.solver)
        self.robot = robot
        self.task = task
        self.reference = reference
        self.config = config
        self.pitch = PitchDynamics(robot)
        self._H_u = input_cost(config.horizon, config)
        self._previous: Trajectory | None = None
        self._qp_failures = 0
        self._last_plan: Plan | None = None

    @property
    def qp_failures(self) -> int:
        """How many QPs failed since the last reset (each fell back on the shifted previous solution)."""
        return self._qp_failures

    @property
    def last_plan(self) -> Plan | None:
        """The diagnostics of the last step."""
        return self._last_plan

    def reset(self) -> None:
        """Forgets the previous solution: the next step starts from zero inputs (footnote 2)."""
        self._previous = None
        self._qp_failures = 0
        self._last_plan = None

    def step(self, t: float, state: RobotState) -> np.ndarray:
        """Computes the torques to apply over [t, t + δ) [N·m], in τ order (wheels, then q_a)."""
        return self.plan(t, state).tau

    def plan(self, t: float, state: RobotState) -> Plan:
        """One IS-MPC iteration; returns the torques and everything computed on the way.

        Without the stability constraint the prediction can diverge (the ablation); a non-finite
        prediction is no linearization point, so the next step restarts from zero inputs
        (footnote 2), and a non-finite torque is replaced by zero and counted as a QP failure.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            plan = self._plan(t, state)
        if not np.all(np.isfinite(plan.tau_commanded)):
            self._qp_failures += int(plan.qp_ok)
            zero = np.zeros(self.robot.n_u)
            plan = dataclasses.replace(plan, tau=zero, tau_commanded=zero, qp_ok=False, qp_status="non-finite")
        pred = plan.prediction
        if not (np.all(np.isfinite(pred.q)) and np.all(np.isfinite(pred.nu))):
            self._previous = None
        self._last_plan = plan
        return plan

    def _plan(self, t: float, state: RobotState) -> Plan:
        cfg, robot = self.config, self.robot
        N, dt = cfg.horizon, cfg.dt
        q, nu = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        t0 = time.perf_counter()

        # Auxiliary trajectory, eq. (8) (zero inputs at the first iteration).
        if self._previous is None:
            aux = initial_auxiliary(self.pitch, q, nu, N, dt)
        else:
            aux = auxiliary_trajectory(q, nu, self._previous)
        model = linearize_horizon(self.pitch, aux, dt)  # eq. (9)
        tail = terminal_pitch(self.pitch, aux.q[N])  # eqs. (10)-(12)
        m = self.task.dim
        h = np.empty((N, m))
        J = np.empty((N, m, robot.nv))
        for i in range(1, N + 1):
            h[i - 1], J[i - 1] = self.task.value_and_jacobian(aux.q[i])
        t1 = time.perf_counter()

        r_d, r_d_dot = self.reference.evaluate(t + dt * np.arange(1, N + 1))
        nu_lin0 = np.r_[nu[:2], nu[3:]]
        H_r, g_r = task_cost(J, h, aux.nu[1:, 2], r_d, r_d_dot, nu_lin0, cfg)
        H_a, g_a = arm_cost(q[4:], nu[3:], N, robot.n_u, cfg)
        if cfg.W_pitch > 0:  # optional pitch regulation (a baseline, not the paper's cost)
            H_p, g_p = pitch_cost(model, np.array([q[3], nu[2]]), tail.eta_star, cfg.W_pitch)
            H_a, g_a = H_a + H_p, g_a + g_p
        G, h_in = torque_limit_rows(model, robot.tau_limit)  # eq. (15)
        A = b = None
        if cfg.stability_constraint:
            row, rhs = stability_row(model, np.array([q[3], nu[2]]), tail)  # eq. (13)
            A, b = row[None, :], np.array([rhs])
        qp = QP(H=self._H_u + H_r + H_a, g=g_r + g_a, G=G, h=h_in, A=A, b=b)
        warm = aux.u.reshape(-1)
        n_slack = 0
        if cfg.state_limits is not None:
            rows = limit_rows(cfg.state_limits, q, nu, N, dt, robot.actuated_names)
            qp = with_soft_rows(
                qp, rows.C, rows.P, rows.d, cfg.state_limits.slack_linear, cfg.state_limits.slack_quadratic
            )
            n_slack = rows.n_slack
            warm = np.r_[warm, np.zeros(n_slack)]
        t2 = time.perf_counter()

        result = solve_qp(qp, cfg.solver, warm_start=warm)
        t3 = time.perf_counter()
        slack = np.zeros(n_slack)
        if result.ok:
            U = result.x[: N * robot.n_u].reshape(N, robot.n_u)
            slack = result.x[N * robot.n_u :]
        else:
            self._qp_failures += 1
            U = aux.u.copy()  # the shifted previous solution
            logger.debug("QP at t=%.3f s: %s; using the shifted previous solution", t, result.status)

        tau_cmd = model.Psi_inv[0] @ U[0] - model.Psi_inv_alpha[0]  # eq. (17): aux sample 0 is x^k
        tau = np.clip(tau_cmd, -robot.tau_limit, robot.tau_limit)
        prediction = rollout(q, nu, U, model, dt)
        self._previous = prediction
        t4 = time.perf_counter()
        plan = Plan(
            t=float(t),
            tau=tau,
            tau_commanded=tau_cmd,
            U=U,
            prediction=prediction,
            tail=tail,
            qp_ok=result.ok,
            qp_status=result.status,
            timing_ms={
                "linearization": 1e3 * (t1 - t0),
                "build": 1e3 * (t2 - t1),
                "solve": 1e3 * (t3 - t2),
                "total": 1e3 * (t4 - t0),
            },
            qp=qp,
            model=model,
            slack=slack,
        )
        self._last_plan = plan
        return plan
