"""The IS-MPC controller object: ``step(t, state) -> torques``, one QP per control step.

    auxiliary trajectory (8) -> prediction model (9) -> tail and stability row (10)-(13)
    -> torque rows (15) -> cost L_r + L_u + L_a -> QP -> u^k -> τ^k by eq. (17)

No simulator is needed: a user's real-time loop calls :meth:`ISMPC.step` every δ seconds.

One path: eq. (9) is evaluated for all stages in one batch (:class:`BatchPitchDynamics`), the QP
is built with a builder made once per controller (:mod:`condensed` or :mod:`sparse`) and updated
per step, and solved in a solver workspace. The straightforward per-stage construction is the
oracle of the tests (``tests/oracles.py``), which check that both give the same QP and solution.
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
import pinocchio as pin

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.budget import saturated_stability_projection, set_iteration_limit, stability_projection
from wipmpc.ismpc.condensed import CondensedQPBuilder, StageData
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.cost import heading_jacobian
from wipmpc.ismpc.estimator import make_estimator
from wipmpc.ismpc.feedforward import FEEDFORWARD_GROUND_ONLY, reference_inputs
from wipmpc.ismpc.feedforward import applies as feedforward_applies
from wipmpc.ismpc.heading import heading_of_step
from wipmpc.ismpc.joint_stops import JointStops
from wipmpc.ismpc.latency import LatencyCompensation
from wipmpc.ismpc.measurement import DropoutBridge, checked_input
from wipmpc.ismpc.posture import PostureMargin, TorqueMarginPosture
from wipmpc.ismpc.prediction import (
    HorizonModel,
    Trajectory,
    auxiliary_trajectory,
    horizon_model,
    rollout,
)
from wipmpc.ismpc.preparation import Preparation
from wipmpc.ismpc.qp import QP
from wipmpc.ismpc.sparse import SparseQPBuilder
from wipmpc.ismpc.stability import TerminalPitch, terminal_pitch_closed_form
from wipmpc.ismpc.task_reference import ShapedReference
from wipmpc.ismpc.trust_region import TrustRegion
from wipmpc.references.trajectories import Reference
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import held_torque_friction
from wipmpc.solvers import make_workspace, sparse_solvers
from wipmpc.solvers.backend import QPBackend
from wipmpc.solvers.lazy import LazyRowsWorkspace
from wipmpc.solvers.registry import QPResult, check_solver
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
        qp_ok: Whether the QP was solved (else U is the shifted previous solution, projected on
            the stability row (13)).
        qp_status: The backend's word.
        timing_ms: Wall time per phase: "estimation" (the measurement check, the dropout bridge and the
            estimator's update), "linearization", "build", "solve", with the latency prediction
            "latency"; "total", the whole :meth:`ISMPC.plan` call (what a real-time loop waits for);
            and "total_cpu", the CPU time of that call on its thread (what it cost without preemption);
            "preparation", when the step used one, the wall time :meth:`ISMPC.prepare` took before it
            (not in "total").
        model: The prediction model (9) along the auxiliary trajectory.
        slack: Slacks of the soft state limits (zero when every limit holds in the prediction).
        qp_factory: Returns the step's QP (see :attr:`qp`).
        qp_solution: The solution in :attr:`qp`'s variables.
        disturbance: The estimate ŵ of the generalized disturbance force in the model of this step
            (:mod:`wipmpc.ismpc.estimator`), or None without the estimator.
        friction: The estimated damping [N·m·s/rad] (row 0) and Coulomb friction [N·m] (row 1) of each
            actuated joint (columns in ``robot.actuator_names`` order; the URDF's modelled values plus
            the estimated corrections, ``[estimator] friction``; the estimate, also over the warm-up
            steps while the model keeps the URDF's), or None when friction is not estimated.
        inertial: The estimate θ̂ of the adapted inertial parameters after this step's update
            (:mod:`wipmpc.ismpc.adaptation`; names in ``controller.estimator.adaptation.parameters.names``;
            the model enters it between this step and the next), or None without adaptation.
        measured: The state the step received (x(t_{k−d}) under a latency of d steps; the plan starts
            from its prediction to t_k, :mod:`wipmpc.ismpc.latency`), or None for ``prediction`` x^k.
        delay_steps: The latency the step assumed [control steps] when the estimator identifies it
            (``[estimator] identify_delay``, :mod:`wipmpc.ismpc.latency_id`), else None.
        predicted_state: Whether the measurement was not finite (a sensor dropout) and the step
            planned from the controller's own prediction of x(t_k) instead (``dropout_steps`` of
            :class:`~wipmpc.ismpc.config.ISMPCConfig`); :attr:`measured` is then None.
        nu_filtered: The state observer's ν̂ at the measured state (``[estimator] observer``,
            :mod:`wipmpc.ismpc.observer`): the plan started from (q̃, ν̂) instead of the measured
            ν̃ (through the latency prediction under a latency); None without the observer.
        on_stop: Per arm joint, +1 / −1 when the step held it on its lower / upper stop, 0 when
            free (``joint_stops``, :mod:`wipmpc.ismpc.joint_stops`); None without.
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
    friction: np.ndarray | None = field(default=None, compare=False)
    inertial: np.ndarray | None = field(default=None, compare=False)
    measured: RobotState | None = field(default=None, repr=False, compare=False)
    nu_filtered: np.ndarray | None = field(default=None, repr=False, compare=False)
    predicted_state: bool = field(default=False, compare=False)
    delay_steps: int | None = field(default=None, compare=False)
    on_stop: np.ndarray | None = field(default=None, compare=False)

    @functools.cached_property
    def qp(self) -> QP:
        """The step's QP, for checks and diagnostics (built on first access).

        Condensed formulation: over x = (U, slacks) with every row (torque rows (15), stability
        row (13), soft state-limit rows), whatever variables the solver saw.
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
        workspace: A QP backend workspace to use instead of the one of ``config.solver`` (e.g. a
            benchmark's baseline backend).
    """

    def __init__(
        self, robot: Robot, task: Task, reference: Reference, config: ISMPCConfig, workspace: QPBackend | None = None
    ) -> None:
        check_solver(config.solver)
        config.check_sizes(task.dim, robot.n_a)
        check_reference(reference, task.dim)
        if config.reference_feedforward and not feedforward_applies(task.dim):
            raise ConfigError("ISMPCConfig.reference_feedforward", FEEDFORWARD_GROUND_ONLY.format(m=task.dim))
        d = config.latency_steps
        estimator_config = config.estimator
        if d and estimator_config is not None:  # the residual pairs the delayed states with τ_{k−1−d}
            estimator_config = dataclasses.replace(estimator_config, delay_steps=d)
        self.estimator = make_estimator(robot, estimator_config)  # offset-free: ŵ enters self.pitch
        if self.estimator is not None and self.estimator.adaptation is not None:
            # the adapted inertial parameters go into a copy: the caller's model (maybe the plant's) stays
            robot = dataclasses.replace(robot, model=pin.Model(robot.model))
        self.robot = robot
        self.task = task
        self.reference = reference
        self.config = config
        self.pitch = BatchPitchDynamics(robot)
        self._workspace = make_workspace(config.solver) if workspace is None else workspace
        if config.formulation == "sparse" and not self._workspace.capabilities.sparse:
            raise ConfigError(
                "ISMPCConfig.solver",
                f"'{config.solver}' takes dense matrices only; the sparse formulation needs one of: "
                + ", ".join(sparse_solvers()),
            )
        # only solvers that start from a guess get one (quadprog and DAQP's workspace do not)
        self._uses_warm_start = self._workspace.capabilities.warm_start
        if config.formulation == "condensed" and config.lazy_rows and not self._workspace.capabilities.opaque:
            self._workspace = LazyRowsWorkspace(self._workspace)
        self._builder = make_builder(robot, config, self._workspace)
        set_iteration_limit(self._workspace, config.step_budget.solver_iterations)
        self._previous: Trajectory | None = None
        self._prepared: Preparation | None = None  # the next step's measurement-free part (prepare())
        self._adaptation_due = False  # an update's θ̂ not yet written into the model (_write_adaptation)
        self._qp_failures = 0
        self._clock_in = time.thread_time()  # CPU clock at the current plan() call's start (the step budget's origin)
        self._overruns = 0
        self._last_plan: Plan | None = None
        self._trust = TrustRegion(config.trust_region, config.trust_region_adaptive, config.W_u)
        self._shaper = ShapedReference(config.K, config.delta_p, config.reference_limits)
        self.latency = LatencyCompensation(robot, d, config.dt) if d else None  # known latency: x̂(t_k)
        self._identifier = None if self.estimator is None else self.estimator.delay_identifier
        if self._identifier is not None:  # an identified latency ([estimator] identify_delay): d̂ of them
            self.latency = LatencyCompensation(robot, self._identifier.max_steps, config.dt)
            self.latency.active = 0
        self._measured: RobotState | None = None
        self._dropout = DropoutBridge(robot, config.dropout_steps, config.dt)  # a non-finite measurement: x̂(t_k)
        self._nu_filtered: np.ndarray | None = None
        self._friction: np.ndarray | None = None  # (b, τ_c) per actuator as estimated (Plan.friction)
        self._actuator_v = robot.idx_v_actuators
        self.stops = None  # arm joints resting on a stop that carries their load (joint_stops)
        if config.joint_stops and robot.n_a:  # (a robot without arm joints has no stop to rest on)
            self.stops = JointStops(robot.q_a_lower, robot.q_a_upper, robot.tau_limit[2:])
        self.posture = None
        if config.posture_margin > 0:
            self.posture = TorqueMarginPosture(
                robot,
                task,
                self.pitch,
                config.q_a_preferred,
                config.W_p,
                PostureMargin(share=config.posture_margin),
                config.dt,
            )

    @property
    def qp_failures(self) -> int:
        """How many QPs failed since the last reset (each fell back on the shifted previous solution)."""
        return self._qp_failures

    @property
    def overruns(self) -> int:
        """How many steps since the last reset used up their time budget (``ISMPCConfig.step_budget``).

        A step over budget before its solve skips it and falls back on the shifted previous plan
        projected on the stability row (13); one whose solve ends over budget keeps its solution
        (the time is spent either way), or falls back if the solve failed (counted here, not in
        :attr:`qp_failures`).
        """
        return self._overruns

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
        self._prepared = None

    def reset(self) -> None:
        """Forgets the previous solution: the next step starts from zero inputs (footnote 2)."""
        self._previous = None
        self._prepared = None
        self._adaptation_due = False
        self._qp_failures = 0
        self._overruns = 0
        self._last_plan = None
        self._nu_filtered = None
        self._friction = None
        self._dropout.reset()
        if self.estimator is not None:
            self.estimator.reset()
            self.pitch.set_disturbance(None)
            if self.estimator.apply_adaptation(self.robot.model):  # back to the nominal π₀
                self.pitch.model_changed()
        if self.latency is not None:
            self.latency.reset()
        if self.posture is not None:
            self.posture.reset()
        if self.stops is not None:  # (the estimator's reset above clears its held rows)
            self.stops.reset()

    def step(self, t: float, state: RobotState) -> np.ndarray:
        """Computes the torques to apply over [t, t + δ) [N·m], in τ order (wheels, then q_a) (see :meth:`plan`).

        The array is the caller's (a copy of ``last_plan.tau``, which the estimator reads back as the
        torque applied over the interval): writing into it changes nothing in the controller.
        """
        return self.plan(t, state).tau.copy()

    def prepare(self, t_next: float | None = None) -> None:
        """Does the next step's work that needs no measurement, now (the real-time iteration's preparation).

        Call it after sending the torque of :meth:`step`, while waiting for the next state: the next
        :meth:`step` then only adds what the measurement changes (its own linearization sample, the
        estimator's update, the QP), and returns its torque sooner. It computes the same torques
        as without the call, to rounding (:mod:`wipmpc.ismpc.preparation`); a step that finds no
        preparation made for it does all of the work itself.

        Args:
            t_next: The next step's time [s] (default: this step's + δ); a step at another time
                evaluates its reference itself.
        """
        started = time.perf_counter()
        self._prepared = None
        self._write_adaptation()
        previous, last = self._previous, self._last_plan
        if previous is None or last is None:
            return
        cfg, pitch = self.config, self.pitch
        N, dt = cfg.horizon, cfg.delta_p
        t = last.t + cfg.dt if t_next is None else float(t_next)
        placeholder = np.zeros(self.robot.nq), np.zeros(self.robot.nv)  # x^{k+1}: not known yet
        aux = auxiliary_trajectory(*placeholder, previous, cfg.dt / dt)  # eq. (8), samples 1..N
        u_lin = np.vstack([aux.u, np.zeros(self.robot.n_u)])
        # eq. (9)'s Pinocchio passes at samples 1..N − 1, movable to the next estimate (without an
        # estimator there is none); samples 0 and N pending
        movable = self.estimator is not None
        samples = pitch.rigid_body_samples(aux.q, aux.nu, u_lin, sensitivity=movable, pending=(0, N))
        h, J = self.task.values_and_jacobians(aux.q[1:])
        r_d, r_d_dot = self._stage_reference(t)
        J_theta = None
        if cfg.heading_linearization:
            J_theta = heading_jacobian(self.task, aux.q[1:], aux.nu[1:], J, h, cfg.K)
        self._prepared = Preparation(
            previous=previous,
            reference=self.reference,
            task=self.task,
            t=t,
            model_version=pitch.model_version,
            samples=samples,
            h=h,
            J=J,
            r_d=r_d,
            r_d_dot=r_d_dot,
            J_theta=J_theta,
            milliseconds=1e3 * (time.perf_counter() - started),
        )

    def _stage_reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(r_d, ṙ_d) at the stage times t + i δ_p of a step at ``t``: i = 0..N with the feed-forward, else 1..N."""
        cfg = self.config
        first = 0 if cfg.reference_feedforward else 1
        return self.reference.evaluate(t + cfg.delta_p * np.arange(first, cfg.horizon + 1))

    def _write_adaptation(self) -> None:
        """π₀ + C θ̂ of the last update into the model, if θ̂ moved enough (and ŵ less what it explains).

        Between two steps (in :meth:`prepare`, else at the next step's start): a step plans with
        the model of the θ̂ before its own update and the ŵ that update made relative to it (the
        residual's ξ_model), so that the model does not change between a step's preparation and
        its feedback. Into Ψ, α, φ* and eqs. (9)-(17) from the next step on.
        """
        if not self._adaptation_due:
            return
        self._adaptation_due = False
        if self.estimator is not None and self.estimator.apply_adaptation(self.robot.model):
            self.pitch.model_changed()

    def plan(self, t: float, state: RobotState) -> Plan:
        """One IS-MPC iteration; returns the torques and everything computed on the way.

        Without the stability constraint the prediction can diverge (the ablation); a non-finite
        prediction is no linearization point, so the next step restarts from zero inputs
        (footnote 2), and a non-finite torque is replaced by zero and counted as a QP failure.

        With ``latency_steps = d`` ``state`` is taken as x(t − d δ): the plan starts from its
        prediction to t through the last d torques (:mod:`wipmpc.ismpc.latency`). With the state
        observer (``[estimator] observer``) it starts from (q̃, ν̂), ν̂ the filtered velocity. A state
        with a non-finite entry (a lost measurement) is replaced by the controller's own prediction
        for up to ``dropout_steps`` steps in a row (:mod:`wipmpc.ismpc.measurement`).

        Raises:
            ValueError: ``state`` does not have the robot's sizes, or ``t`` is not a finite time.
        """
        self._clock_in = c_in = time.thread_time()  # the step's clocks start here: the estimator is part of it
        t_in = time.perf_counter()
        t, state = checked_input(self.robot, t, state)
        self._write_adaptation()  # the last step's θ̂, unless prepare() wrote it
        measured = state
        bridged = self._dropout.bridge(t, state, self._last_plan, self.pitch.w, self.pitch.friction)
        self._measured = None if bridged is not None else measured
        self._nu_filtered = None
        if bridged is not None:  # a dropout: plan from x̂(t_k); the estimator only keeps the torque
            state = bridged
            if self.estimator is not None:
                self.estimator.skip(t, self._last_plan)
        elif self.estimator is not None:  # ŵ from the last interval, into eqs. (9), (10)-(13), (15), (17)
            if self.stops is not None:  # the rows of joints the last interval held on a stop: its reaction's
                self.estimator.hold_rows(3 + np.flatnonzero(self.stops.side))
            self.estimator.update(t, state, self._last_plan)
            self._adaptation_due = True  # θ̂ enters the model after this step (_write_adaptation)
            friction = self.estimator.friction_estimate
            if friction is not None:  # (b, τ_c) of each actuated joint, for Plan.friction
                self._friction = np.array([friction.by_joint[n] for n in self.robot.actuator_names]).T
            if self.estimator.warmed_up:
                w = self.estimator.at_posture(measured.q)  # arm rows extrapolated to q (posture_extrapolation)
                self.pitch.set_disturbance(w, friction)
            else:  # the first, noisiest estimates stay out of the model ([estimator] warmup_steps)
                self.pitch.set_disturbance(None)
            if self.estimator.nu_filtered is not None:  # the observer's ν̂ of eq. (2') replaces ν̃
                self._nu_filtered = self.estimator.nu_filtered.copy()
                state = RobotState(q=measured.q.copy(), nu=self._nu_filtered.copy())
        t_estimated = time.perf_counter()
        latency_ms = 0.0
        if self.latency is not None and bridged is None:  # the measured (old) state predicted forward to t
            if self._identifier is not None:
                self.latency.active = self._identifier.delay  # d̂ ([estimator] identify_delay)
            start = measured if self._nu_filtered is None else state
            state = self.latency.predict(start, self.pitch.w, self.pitch.friction)
            latency_ms = 1e3 * (time.perf_counter() - t_estimated)
        memory = {} if self._previous is None else self._previous.memory
        self._trust.load(memory.get("trust_region"))
        self._shaper.load(memory.get("shaped_reference"))
        lost = not (np.isfinite(state.q).all() and np.isfinite(state.nu).all())
        failures = self._qp_failures
        with np.errstate(over="ignore", invalid="ignore"):
            plan = self._plan(t, state)
        if lost:  # a lost measurement (not bridged) is no QP failure
            self._qp_failures = failures
        if not np.isfinite(plan.tau_commanded).all():
            self._qp_failures += int(plan.qp_ok and not lost)
            zero = np.zeros(self.robot.n_u)
            status = "no measurement" if lost else "non-finite"
            plan = dataclasses.replace(plan, tau=zero, tau_commanded=zero, qp_ok=False, qp_status=status)
        pred = plan.prediction
        if not (np.isfinite(pred.q).all() and np.isfinite(pred.nu).all()):
            self._previous = None
        if self.latency is not None:
            self.latency.record(plan.tau)
            plan.timing_ms["latency"] = latency_ms
        plan.timing_ms["estimation"] = 1e3 * (t_estimated - t_in)
        plan.timing_ms["total"] = 1e3 * (time.perf_counter() - t_in)  # the whole call, as a real-time loop sees it
        plan.timing_ms["total_cpu"] = 1e3 * (time.thread_time() - c_in)
        self._last_plan = plan
        return plan

    def _plan(self, t: float, state: RobotState) -> Plan:
        """Eqs. (8)-(17) from batched evaluations and the QP builder made once.

        The tests compare it with the straightforward per-stage construction of ``tests/oracles.py``.
        """
        cfg, robot, pitch = self.config, self.robot, self.pitch
        N, dt = cfg.horizon, cfg.delta_p  # the prediction stage δ_p (δ unless stage_dt is set)
        q, nu = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        c0 = self._clock_in  # the budget counts from the call's start (estimation, latency prediction)
        t0 = time.perf_counter()

        # Auxiliary trajectory, eq. (8) (x^k held with zero inputs at the first iteration).
        first = self._previous is None
        aux = self.initial_auxiliary(q, nu) if first else auxiliary_trajectory(q, nu, self._previous, cfg.dt / dt)
        # Eq. (9) at the N auxiliary samples and eq. (11) at x* = (q*, 0), u = 0, in one batch.
        q_lin, nu_lin, u_lin = aux.q.copy(), aux.nu.copy(), np.empty((N + 1, robot.n_u))
        q_star = q_lin[N]  # a view: the last sample of the batch
        q_star[3] = pitch.equilibrium_pitch_fast(q_star)  # eq. (10)
        nu_lin[N] = 0.0
        u_lin[:N] = aux.u
        u_lin[N] = 0.0
        prep, self._prepared = self._prepared, None
        if prep is not None and not (
            prep.serves(self._previous, pitch.model_version, pitch.estimate_version)
            and prep.reference is self.reference
            and prep.task is self.task
        ):  # a replaced reference or task voids it too
            prep = None
        feedforward = cfg.reference_feedforward
        if prep is None:
            lin = pitch.linearize_many(q_lin, nu_lin, u_lin, cfg.torque_configuration, cfg.pitch_coupling)
            h, J = self.task.values_and_jacobians(aux.q if feedforward else aux.q[1:])
        else:  # samples 0 (x^k) and N (φ*) here, 1..N − 1 prepared at the last estimate
            ends = (0, N)
            samples = pitch.complete_samples(prep.samples, ends, q_lin[[0, N]], nu_lin[[0, N]], u_lin[[0, N]])
            lin = pitch.linearize_samples(samples, cfg.torque_configuration, cfg.pitch_coupling)
            h, J = prep.h, prep.J
            if feedforward:  # the reference feed-forward also takes sample 0's
                h0, J0 = self.task.values_and_jacobians(aux.q[:1])
                h, J = np.concatenate([h0, h]), np.concatenate([J0, J])
        model = horizon_model(lin, dt, N, aux)
        tail = terminal_pitch_closed_form(pitch, float(q_star[3]), lin.A[N], lin.f_value[N], q_star)
        t1 = time.perf_counter()

        r_d, r_d_dot = (prep.r_d, prep.r_d_dot) if prep is not None and prep.t == t else self._stage_reference(t)
        u_ref = None
        if feedforward:  # L_u about the inputs the reference needs, from the samples i = 0..N
            u_ref = reference_inputs(J[:, :, :2], r_d_dot, dt, robot.n_u)
            h, J, r_d, r_d_dot = h[1:], J[1:], r_d[1:], r_d_dot[1:]
        heading = heading_of_step(q, aux, r_d, h, cfg)
        r_d, r_d_dot = self._shaper(r_d, r_d_dot, h, J, nu, heading)
        q_pref = None
        if self.posture is not None:  # L_a's preferred postures with torque margin, stage by stage
            q_pref = self.posture.update(
                q, self.pitch.w if self.estimator is not None else None, t + dt * np.arange(N), self.reference.evaluate
            )
        held = None
        if self.stops is not None:  # near a stop its load presses it into: the stop carries it (joint_stops)
            held = self.stops.update(q, nu, self._holding_torque)
        problem = self._builder.build(
            StageData(
                model=model,
                tail=tail,
                J=J,
                h=h,
                v_phi_bar=aux.nu[1:, 2],
                r_d=r_d,
                r_d_dot=r_d_dot,
                q=q,
                nu=nu,
                u_bar=aux.u,
                rho=self._trust.rho,
                heading=None if heading is None else heading[:2],
                J_theta=(
                    heading_jacobian(self.task, aux.q[1:], aux.nu[1:], J, h, cfg.K) if prep is None else prep.J_theta
                )
                if cfg.heading_linearization
                else None,
                theta_bar=aux.q[1:, 2],
                q_bar=aux.q[:N] if cfg.torque_configuration else None,
                nu_bar=aux.nu[:N] if cfg.torque_configuration else None,
                q_a_preferred=q_pref,
                u_ref=u_ref,
                held=held,
            )
        )
        t2 = time.perf_counter()

        budget = cfg.step_budget
        # no time left to solve (a hard budget only: otherwise a simulation would depend on the machine's
        # load); the first step (no previous plan to fall back on) always solves
        if budget.hard and not first and budget.spent(c0, time.thread_time()):
            result = QPResult(None, "over budget")
        else:
            warm = problem.warm_start(aux.u) if self._uses_warm_start else None
            if isinstance(self._workspace, LazyRowsWorkspace) and budget.hard:
                self._workspace.deadline_cpu_s = c0 + 1e-3 * budget.budget_ms
            result, _ = problem.solve(self._workspace, warm)
        t3 = time.perf_counter()
        n_slack = problem.n_slack
        overrun = budget.spent(c0, time.thread_time())
        self._overruns += int(overrun)
        if result.ok:
            U = problem.inputs(result.x)
            slack = problem.slack(result.x)
        else:
            skipped = result.status == "over budget"  # not solved at all: not a failed solve
            U, slack = self._fallback(t, aux, result, n_slack, (model, q, nu, tail), count=not skipped)
        plan = self._finish(
            t,
            q,
            nu,
            U,
            slack,
            aux,
            model,
            tail,
            result,
            (c0, t0, t1, t2, t3),
            qp_factory=problem.full_qp,
            qp_solution=self._solution_of_full_qp(problem, result, U, slack),
        )
        if prep is not None:  # done before the call, not in its total
            plan.timing_ms["preparation"] = prep.milliseconds
        return plan

    def _fallback(
        self, t: float, aux: Trajectory, result: object, n_slack: int, linear: tuple, count: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """A failed (``count``: counted) or skipped QP: the shifted previous solution, zero slacks.

        With the stability constraint on, the shifted solution is projected on its row (13) at this
        step's linearization ``linear`` = (model, q, ν, tail) (:func:`budget.stability_projection`),
        its first input then replaced by the one of the saturated torque the motors give, and the
        later inputs projected again so that the plan meets (13) with it
        (:func:`budget.saturated_stability_projection`).
        """
        self._qp_failures += int(count)
        logger.debug("QP at t=%.3f s: %s; using the shifted previous solution", t, result.status)
        row = rhs = None
        if self.config.stability_constraint:
            model, q, nu, tail = linear
            row, rhs = self._builder.stability_row(model, q, nu, tail)  # eq. (13)
            # the first input the one of the saturated torque the motors give; the later ones meet (13) with it
            U = saturated_stability_projection(
                aux.u, row, rhs, self.config.W_u, model.Psi_inv[0], model.Psi_inv_alpha[0], self.robot.tau_limit
            )
            return U, np.zeros(n_slack)
        return stability_projection(aux.u, row, rhs, self.config.W_u), np.zeros(n_slack)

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
        clocks: tuple[float, float, float, float, float],
        qp_factory: object,
        qp_solution: np.ndarray | None,
    ) -> Plan:
        """Eq. (17) with the first input, the prediction for the next auxiliary trajectory, the Plan."""
        robot = self.robot
        c0, t0, t1, t2, t3 = clocks
        tau_cmd = model.Psi_inv[0] @ U[0] - model.Psi_inv_alpha[0]  # eq. (17): aux sample 0 is x^k
        prediction = rollout(q, nu, U, model, self.config.delta_p)
        held_torque = self.config.held_torque
        if held_torque != "start" and np.isfinite(tau_cmd).all():
            # τ is held over δ while Ψ, α (friction; with "midpoint" gravity, Coriolis too) follow the
            # state: evaluated at the plan's middle state x̄ = x(t_k + δ/2), the interval's mean acceleration is u
            s = 0.5 * self.config.dt / self.config.delta_p  # the first stage is δ_p long
            nu_bar = nu + s * (prediction.nu[1] - nu)
            held = None
            if held_torque == "midpoint":
                held = self.pitch.torque(q + s * (prediction.q[1] - q), nu_bar, U[0])
            elif self.pitch.friction is not None:  # "friction": the friction at the mean velocity
                held = tau_cmd + held_torque_friction(self.pitch.friction, robot.G_pin, self._actuator_v, nu, nu_bar)
            if held is not None:
                tau_cmd = within_limits(held, tau_cmd, robot.tau_limit)
        on_stop = None if self.stops is None else self.stops.side.copy()
        if on_stop is not None and on_stop.any() and result.ok:  # τ_M away from the stop, which takes the rest
            tau_cmd = tau_cmd.copy()
            joints = 2 + np.flatnonzero(on_stop)  # τ order: wheels, then q_a
            tau_cmd[joints] = self.stops.motor_torques()[joints - 2]
        tau = np.minimum(np.maximum(tau_cmd, -robot.tau_limit), robot.tau_limit)  # saturated at ±τ_M
        self._previous = prediction
        self._trust.update(U, aux.u if result.ok else None)
        prediction.memory.update(trust_region=self._trust.state(), shaped_reference=self._shaper.state())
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
            friction=self._friction,
            inertial=None if self.estimator is None else self.estimator.inertial_estimate,
            measured=self._measured,
            predicted_state=self._measured is None,
            delay_steps=None if self._identifier is None else self._identifier.delay,
            nu_filtered=None if self._nu_filtered is None else self._nu_filtered.copy(),
            on_stop=on_stop,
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
            return np.concatenate([U.reshape(-1), slack])
        if result.x.size == problem.full_qp_size:
            return result.x
        return np.concatenate([result.x, np.zeros(problem.n_slack)])

    def _holding_torque(self, q: np.ndarray) -> np.ndarray:
        """The arm torques of eq. (17) that hold q at rest (ν = 0, u = 0; ŵ and friction as modelled) [N·m]."""
        return self.pitch.torque(q, np.zeros(self.robot.nv), np.zeros(self.robot.n_u))[2:]

    def initial_auxiliary(self, q: np.ndarray, nu: np.ndarray) -> Trajectory:
        """The first auxiliary trajectory (footnote 2's zero inputs): x^k held at every sample.

        Footnote 2 sets the first iteration's inputs to zero; rolled out from x^k (as this did until
        2026-12-25), zero inputs let the unstable pitch run away over the preview (φ from 0.05 to
        1.1 rad in 0.9 s on navigation-sine, to 4.2 rad from 0.25 rad), and eq. (9) linearized about
        a robot lying on the floor asked −10 N·m of wheels that had to push forward: ALTER-EGO tilted
        by 0.25-0.7 rad, or at φ* with a pitch rate of ±1-2 rad/s, fell within 0.2 s on both plants.
        Linearized about x^k held (zero inputs, the state where it is) it recovers from all of those.
        Linearizing again about the first plan (an SQP start) changed none of them and made the
        paper's controller, without the bounded reference, cycle on a 3-m set-point.
        """
        N, n_u = self.config.horizon, self.robot.n_u
        return Trajectory(q=np.repeat(q[None], N + 1, 0), nu=np.repeat(nu[None], N + 1, 0), u=np.zeros((N, n_u)))


def check_reference(reference: Reference, task_dim: int) -> None:
    """Raises a one-line ConfigError unless ``reference`` gives (r_d, ṙ_d) of the task's m entries at t = 0."""
    name = type(reference).__name__
    try:
        r, r_dot = reference.evaluate(np.zeros(1))
    except Exception as error:  # a user's reference: whatever it raises, say where
        raise ConfigError("ISMPC reference", f"{name}.evaluate([0.0]) raised {type(error).__name__}: {error}") from None
    for value, what in ((r, "r_d"), (r_dot, "ṙ_d")):
        if np.shape(value) != (1, task_dim):
            raise ConfigError(
                "ISMPC reference",
                f"{name}.evaluate([0.0]) gives {what} of shape {np.shape(value)}; the task needs (1, {task_dim})",
            )


def make_builder(robot: Robot, config: ISMPCConfig, workspace: QPBackend) -> CondensedQPBuilder | SparseQPBuilder:
    """The QP builder of the configured formulation, in the variables that suit the backend."""
    if config.formulation == "sparse":
        return SparseQPBuilder(robot, config)
    # w-variables pay off for solvers with native bounds that see every row; with lazy rows the
    # torque limits are better left as rows, which can stay out of the solver (bounds cannot).
    bounds = workspace.capabilities.native_bounds and not config.lazy_rows and not config.torque_configuration
    return CondensedQPBuilder(
        robot.n_u, robot.nq, robot.nv, robot.tau_limit, config, bounds=bounds, actuated_names=robot.actuated_names
    )


def within_limits(tau: np.ndarray, tau_start: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``tau`` within ±τ_M, or no further out than ``tau_start`` (eq. (17) at x^k, which the QP's rows (15) bound).

    The held torque (``held_torque`` "friction" or "midpoint") differs from the one the rows (15)
    bounded by what the state changes over half an interval: near a limit the motor cannot give that
    difference, and a run's commanded torque stays what the QP asked for at most.
    """
    return np.minimum(np.maximum(tau, np.minimum(-limit, tau_start)), np.maximum(limit, tau_start))
