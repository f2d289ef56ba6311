"""The IS-MPC controller object: ``step(t, state) -> torques``, one QP per control step.

    auxiliary trajectory (8) -> prediction model (9) -> tail and stability row (10)-(13)
    -> torque rows (15) -> cost L_r + L_u + L_a -> QP -> u^k -> τ^k by eq. (17)

No simulator is needed: a user's real-time loop calls :meth:`ISMPC.step` every δ seconds.

Two paths compute the same QP (``tests/test_fast_path.py``): the *fast* one (the default) evaluates
eq. (9) for all stages in one batch (:class:`BatchPitchDynamics`), builds the QP with a builder made
once per controller (:mod:`condensed` or :mod:`sparse`) and solves it in a solver workspace; the
*reference* one (``ISMPCConfig.fast = False``) is the straightforward per-stage construction.
See docs/PERFORMANCE.md.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.condensed import CondensedQPBuilder, StageData
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.constraints import torque_limit_rows
from wipmpc.ismpc.cost import arm_cost, input_cost, task_cost
from wipmpc.ismpc.estimator import make_estimator
from wipmpc.ismpc.pitch_cost import pitch_cost
from wipmpc.ismpc.prediction import (
    HorizonModel,
    Trajectory,
    auxiliary_trajectory,
    horizon_model,
    initial_auxiliary,
    linearize_horizon,
    rollout,
    rollout_fast,
    zoh_closed_form,
)
from wipmpc.ismpc.qp import QP, with_soft_rows
from wipmpc.ismpc.sparse import SparseQPBuilder
from wipmpc.ismpc.stability import TerminalPitch, stability_row, terminal_pitch, terminal_pitch_closed_form
from wipmpc.ismpc.state_limits import limit_rows
from wipmpc.references.trajectories import Reference
from wipmpc.robot.description import Robot
from wipmpc.solvers import make_workspace, sparse_solvers
from wipmpc.solvers.lazy import LazyRowsWorkspace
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
        timing_ms: Wall time per phase: "linearization", "build", "solve", "total"; and
            "total_cpu", the CPU time of the step's thread (what the step cost without preemption).
        model: The prediction model (9) along the auxiliary trajectory.
        slack: Slacks of the soft state limits (zero when every limit holds in the prediction).
        qp_factory: Returns the step's QP (see :attr:`qp`).
        qp_solution: The solution in :attr:`qp`'s variables.
        disturbance: The estimate ŵ of the generalized disturbance force in the model of this step
            (:mod:`wipmpc.ismpc.estimator`), or None without the estimator.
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
    model: HorizonModel
    slack: np.ndarray
    qp_factory: Callable[[], QP] = field(repr=False, compare=False)
    qp_solution: np.ndarray | None = field(default=None, repr=False, compare=False)
    disturbance: np.ndarray | None = field(default=None, compare=False)

    @functools.cached_property
    def qp(self) -> QP:
        """The step's QP, for checks and diagnostics (built on first access on the fast path).

        Condensed formulation: over x = (U, slacks), in the layout of the reference path (torque
        rows (15), stability row (13), soft state-limit rows), whatever variables the solver saw.
        Sparse formulation: the multistage QP over the stage variables and slacks.
        :attr:`qp_solution` is the solution in the same variables.
        """
        return self.qp_factory()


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
        self.pitch = BatchPitchDynamics(robot)
        self._H_u = input_cost(config.horizon, config)
        self._workspace = None
        self._builder = None
        if config.fast:
            self._workspace = make_workspace(config.solver)
            if config.formulation == "sparse" and not self._workspace.sparse:
                raise ConfigError(
                    "ISMPCConfig.solver",
                    f"'{config.solver}' takes dense matrices only; the sparse formulation needs one of: "
                    + ", ".join(sparse_solvers()),
                )
            # only solvers that start from a guess get one (quadprog and DAQP's workspace do not)
            self._uses_warm_start = getattr(self._workspace, "uses_warm_start", True)
            if config.formulation == "condensed" and config.lazy_rows and not getattr(self._workspace, "opaque", False):
                self._workspace = LazyRowsWorkspace(self._workspace)
            self._builder = make_builder(robot, config, self._workspace)
        self._previous: Trajectory | None = None
        self._qp_failures = 0
        self._last_plan: Plan | None = None
        self.estimator = make_estimator(robot, config.estimator)  # offset-free: ŵ enters self.pitch

    @property
    def qp_failures(self) -> int:
        """How many QPs failed since the last reset (each fell back on the shifted previous solution)."""
        return self._qp_failures

    @property
    def last_plan(self) -> Plan | None:
        """The diagnostics of the last step."""
        return self._last_plan

    @property
    def previous(self) -> Trajectory | None:
        """The last prediction (the next step's auxiliary trajectory, eq. (8)), or None."""
        return self._previous

    def restore(self, previous: Trajectory | None) -> None:
        """Sets the previous prediction, so that the next step linearizes along it (for checks)."""
        self._previous = previous

    def reset(self) -> None:
        """Forgets the previous solution: the next step starts from zero inputs (footnote 2)."""
        self._previous = None
        self._qp_failures = 0
        self._last_plan = None
        if self.estimator is not None:
            self.estimator.reset()
            self.pitch.set_disturbance(None)

    def step(self, t: float, state: RobotState) -> np.ndarray:
        """Computes the torques to apply over [t, t + δ) [N·m], in τ order (wheels, then q_a)."""
        return self.plan(t, state).tau

    def plan(self, t: float, state: RobotState) -> Plan:
        """One IS-MPC iteration; returns the torques and everything computed on the way.

        Without the stability constraint the prediction can diverge (the ablation); a non-finite
        prediction is no linearization point, so the next step restarts from zero inputs
        (footnote 2), and a non-finite torque is replaced by zero and counted as a QP failure.
        """
        if self.estimator is not None:  # ŵ from the last interval, into eqs. (9), (10)-(13), (15), (17)
            w = self.estimator.update(t, state, self._last_plan)
            self.pitch.set_disturbance(w, self.estimator.friction_estimate)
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
        if self.config.fast:
            return self._plan_fast(t, state)
        return self._plan_reference(t, state)

    def _plan_reference(self, t: float, state: RobotState) -> Plan:
        """The straightforward path: per-stage model evaluations, the QP assembled from scratch."""
        cfg, robot = self.config, self.robot
        N, dt = cfg.horizon, cfg.dt
        q, nu = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        c0 = time.thread_time()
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
        if result.ok:
            U = result.x[: N * robot.n_u].reshape(N, robot.n_u)
            slack = result.x[N * robot.n_u :]
        else:
            U, slack = self._fallback(t, aux, result, n_slack)
        return self._finish(
            t,
            q,
            nu,
            U,
            slack,
            aux,
            model,
            tail,
            result,
            rollout,
            (c0, t0, t1, t2, t3),
            qp_factory=lambda: qp,
            qp_solution=result.x if result.ok else None,
        )

    def _plan_fast(self, t: float, state: RobotState) -> Plan:
        """The fast path: the same QP from batched evaluations and a builder made once (a test compares)."""
        cfg, robot, pitch = self.config, self.robot, self.pitch
        N, dt = cfg.horizon, cfg.dt
        q, nu = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        c0 = time.thread_time()
        t0 = time.perf_counter()

        # Auxiliary trajectory, eq. (8) (zero inputs at the first iteration).
        if self._previous is None:
            aux = self._initial_auxiliary(q, nu)
        else:
            aux = auxiliary_trajectory(q, nu, self._previous)
        # Eq. (9) at the N auxiliary samples and eq. (11) at x* = (q*, 0), u = 0, in one batch.
        q_star = aux.q[N].copy()
        q_star[3] = pitch.equilibrium_pitch_fast(q_star)  # eq. (10)
        lin = pitch.linearize_many(
            np.vstack([aux.q[:N], q_star]),
            np.vstack([aux.nu[:N], np.zeros(robot.nv)]),
            np.vstack([aux.u, np.zeros(robot.n_u)]),
        )
        model = horizon_model(lin, dt, N)
        tail = terminal_pitch_closed_form(pitch, float(q_star[3]), lin.A[N], lin.f_value[N], q_star)
        h, J = self.task.values_and_jacobians(aux.q[1:])
        t1 = time.perf_counter()

        r_d, r_d_dot = self.reference.evaluate(t + dt * np.arange(1, N + 1))
        problem = self._builder.build(
            StageData(model=model, tail=tail, J=J, h=h, v_phi_bar=aux.nu[1:, 2], r_d=r_d, r_d_dot=r_d_dot, q=q, nu=nu)
        )
        t2 = time.perf_counter()

        warm = problem.warm_start(aux.u) if self._uses_warm_start else None
        result, _ = problem.solve(self._workspace, warm)
        t3 = time.perf_counter()
        n_slack = problem.n_slack
        if result.ok:
            U = problem.inputs(result.x)
            slack = problem.slack(result.x)
        else:
            U, slack = self._fallback(t, aux, result, n_slack)
        return self._finish(
            t,
            q,
            nu,
            U,
            slack,
            aux,
            model,
            tail,
            result,
            rollout_fast,
            (c0, t0, t1, t2, t3),
            qp_factory=problem.full_qp,
            qp_solution=self._solution_of_full_qp(problem, result, U, slack),
        )

    def _fallback(self, t: float, aux: Trajectory, result: object, n_slack: int) -> tuple[np.ndarray, np.ndarray]:
        """A failed QP: count it and reuse the shifted previous solution (zero slacks)."""
        self._qp_failures += 1
        logger.debug("QP at t=%.3f s: %s; using the shifted previous solution", t, result.status)
        return aux.u.copy(), np.zeros(n_slack)

    def _finish(
        self,
        t: float,
        q: np.ndarray,
        nu: np.ndarray,
        U: np.ndarray,
        slack: np.ndarray,
        aux: Trajectory,
        model: HorizonModel,
        tail: TerminalPitch,
        result: object,
        rollout_fn: object,
        clocks: tuple[float, float, float, float, float],
        qp_factory: object,
        qp_solution: np.ndarray | None,
    ) -> Plan:
        """Eq. (17) with the first input, the prediction for the next auxiliary trajectory, the Plan."""
        robot = self.robot
        c0, t0, t1, t2, t3 = clocks
        tau_cmd = model.Psi_inv[0] @ U[0] - model.Psi_inv_alpha[0]  # eq. (17): aux sample 0 is x^k
        tau = np.clip(tau_cmd, -robot.tau_limit, robot.tau_limit)
        prediction = rollout_fn(q, nu, U, model, self.config.dt)
        self._previous = prediction
        t4 = time.perf_counter()
        c4 = time.thread_time()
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
                "total_cpu": 1e3 * (c4 - c0),
            },
            qp_factory=qp_factory,
            qp_solution=qp_solution,
            model=model,
            slack=slack,
            disturbance=None if self.estimator is None else self.pitch.w.copy(),
        )
        self._last_plan = plan
        return plan

    def _solution_of_full_qp(
        self, problem: object, result: object, U: np.ndarray, slack: np.ndarray
    ) -> np.ndarray | None:
        """The solution in the variables of ``problem.full_qp()``."""
        if not result.ok:
            return None
        if self.config.formulation == "condensed":
            return np.r_[U.reshape(-1), slack]
        return result.x if result.x.size == problem.full_qp_size else np.r_[result.x, np.zeros(problem.n_slack)]

    def _initial_auxiliary(self, q: np.ndarray, nu: np.ndarray) -> Trajectory:
        """:func:`initial_auxiliary` from the batched linearization (zero inputs, eq. (9) frozen at x^k)."""
        N, dt, n_u = self.config.horizon, self.config.dt, self.robot.n_u
        lin = self.pitch.linearize_many(q[None], nu[None], np.zeros((1, n_u)))
        Phi, Gamma = zoh_closed_form(lin.A, dt)
        model = HorizonModel(
            A=np.repeat(lin.A, N, 0),
            B=np.repeat(lin.B, N, 0),
            f_bar=np.repeat(lin.f_bar, N, 0),
            Phi=np.repeat(Phi, N, 0),
            Gamma=np.repeat(Gamma, N, 0),
            Psi_inv=np.repeat(lin.Psi_inv, N, 0),
            Psi_inv_alpha=np.repeat(lin.Psi_inv_alpha, N, 0),
        )
        return rollout_fast(q, nu, np.zeros((N, n_u)), model, dt)


def make_builder(robot: Robot, config: ISMPCConfig, workspace: object) -> CondensedQPBuilder | SparseQPBuilder:
    """The QP builder of the configured formulation, in the variables that suit the backend."""
    if config.formulation == "sparse":
        return SparseQPBuilder(robot, config)
    # w-variables pay off for solvers with native bounds that see every row; with lazy rows the
    # torque limits are better left as rows, which can stay out of the solver (bounds cannot).
    bounds = bool(getattr(workspace, "prefers_bounds", False)) and not config.lazy_rows
    return CondensedQPBuilder(
        robot.n_u, robot.nq, robot.nv, robot.tau_limit, config, bounds=bounds, actuated_names=robot.actuated_names
    )
