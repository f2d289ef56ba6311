"""Parameters of the IS-MPC (Sect. IV-V), validated once when built from a scenario."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.ismpc.budget import StepBudget
from wipmpc.ismpc.estimator import EstimatorConfig
from wipmpc.ismpc.heading import HeadingSettings
from wipmpc.ismpc.measurement import DEFAULT_DROPOUT_STEPS
from wipmpc.ismpc.state_limits import StateLimits
from wipmpc.ismpc.task_reference import ReferenceLimits
from wipmpc.scenarios.checks import MAX_STAGE_RATIO, stage_dt_in_range

FORMULATIONS = ("condensed", "sparse")
DEFAULT_ESTIMATOR = EstimatorConfig()  # offset-free by default (docs/ROBUSTNESS.md)
DEFAULT_SOLVER = "daqp"  # exact, iteration-limited (quadprog can cycle on degenerate QPs); docs/PERFORMANCE.md


def weight_sizes(task_dim: int, n_a: int) -> dict[str, int]:
    """The number of entries of each weight for a task of ``task_dim`` and a robot of ``n_a`` arm joints."""
    return {"K": task_dim, "W_r": task_dim, "W_u": 2 + n_a, "W_p": n_a, "W_v": n_a, "q_a_preferred": n_a}


@dataclass(frozen=True)
class ISMPCConfig:
    """IS-MPC parameters.

    The options for large motions (``reference_limits``, ``trust_region``, ``heading``,
    ``step_budget``) default to off here, the paper's controller; a scenario built by
    :func:`wipmpc.problem.build_problem` gets the robust defaults of docs/LARGE_MOTIONS.md.

    Attributes:
        horizon: N, number of prediction stages [-] (the paper: 25).
        dt: δ, the control interval [s] (the paper: 0.02): one QP, one torque every δ.
        stage_dt: δ_p, the length of a prediction stage [s], ≥ δ; None: δ_p = δ, the paper's grid
            (T_c = N δ). A coarser grid previews further, T_c = N δ_p, at the same QP size; the
            auxiliary trajectory (8) is then the previous prediction resampled δ later
            (:func:`wipmpc.ismpc.prediction.auxiliary_trajectory`; docs/LARGE_MOTIONS.md).
        K: Diagonal of the gain K of eq. (16), shape (m,).
        W_r: Diagonal of W_r (task velocity tracking), shape (m,).
        W_u: Diagonal of W_u (input regularization), shape (2 + n_a,).
        W_p: Diagonal of W_p (arm position preference), shape (n_a,).
        W_v: Diagonal of W_v (arm velocity preference), shape (n_a,).
        q_a_preferred: Preferred arm posture of L_a [rad], shape (n_a,) (the paper: 0).
        stability_constraint: Whether the stability constraint (13) is in the QP (off for the ablation).
        solver: Name of the QP backend.
        state_limits: Soft joint and velocity limits along the horizon, or None.
        formulation: "condensed" (decision variables: the inputs, or their torque-like image w)
            or "sparse" (inputs and predicted states, a multistage QP for long horizons).
        lazy_rows: On the condensed formulation, hand inequality rows to the solver lazily
            (constraint generation, :mod:`wipmpc.solvers.lazy`): the same solution, fewer rows.
        W_pitch: Weight of the optional pitch-regulation cost Σ ‖η^{k+i} − η*‖² along the horizon
            (:mod:`wipmpc.ismpc.pitch_cost`); 0, the default, is the paper's cost.
        reference_limits: Bounds on the velocity reference (16) (:mod:`wipmpc.ismpc.task_reference`).
        trust_region: Weight ρ of the trust region ρ ‖U − Ū‖²_{W_u} about the auxiliary inputs Ū
            (:mod:`wipmpc.ismpc.trust_region`); 0 leaves the paper's cost. With
            ``trust_region_adaptive`` it is the largest ρ, used only while successive plans cycle.
        heading: The heading-aware term for targets behind (:mod:`wipmpc.ismpc.heading`).
        step_budget: Per-step CPU-time budget and solver iteration limit (:mod:`wipmpc.ismpc.budget`;
            the fast path only: the reference path is the unbounded oracle).
        estimator: The disturbance estimator for offset-free tracking (:mod:`wipmpc.ismpc.estimator`,
            on by default), or None for the model as it is.
        heading_linearization: Linearize the task velocity J(q)ν of L_r in the heading θ too,
            J(q̄)ν + ∂(Jν̄)/∂θ (θ − θ̄), instead of J(q̄)ν alone (:mod:`wipmpc.ismpc.cost`;
            docs/LARGE_MOTIONS.md: it removes the linearization cycles at their source).
        latency_steps: The known measurement latency d [control steps]: the controller predicts
            each measured state forward through the d torques it applied since
            (:mod:`wipmpc.ismpc.latency`) and the estimator pairs its states with the torque d
            steps earlier. 0 (the default): the measurement is the current state. At most N.
        torque_configuration: Linearize the torque rows (15) in the arm posture too,
            τ_i ≈ Ψ̄_i⁻¹(u_i − ᾱ_i) + ∂τ/∂q_a (q_a^{k+i} − q̄_a^{k+i}) with q_a^{k+i} affine in U,
            so that the QP sees which postures unload a joint at its torque limit (condensed only).
        posture_margin: μ of :mod:`wipmpc.ismpc.posture`: L_a's preferred posture shifts toward
            postures whose gravity torques (scaled by the load ŵ implies) stay below μ τ_M; 0: off.
        pitch_coupling: Keep in eq. (9) the first-order effect of the rest of the state,
            C̄ (z − z̄) with z = (q_a, v, ω, v_a) (:mod:`wipmpc.ismpc.prediction`), which the paper
            freezes at the auxiliary trajectory (condensed only, without ``W_pitch``).
        dropout_steps: The most consecutive non-finite measurements (sensor dropouts) the controller
            bridges with its own prediction of the state (:mod:`wipmpc.ismpc.measurement`); past
            them, or at 0, such a step returns a zero torque marked ``no measurement``.
        reference_feedforward: Measure L_u from the inputs the reference needs, Σ ‖u − u_r‖²_{W_u},
            instead of from zero (:mod:`wipmpc.ismpc.feedforward`): u_r are the differences of the
            least-W_u velocities that give ṙ_d at the auxiliary samples. Off: the paper's L_u.
        held_torque: What of eq. (17) is evaluated at the plan's state of the control interval's
            middle, x̄ = x(t_k + δ/2), for the torque held over it (Ψ, α change while it is held):
            "friction" (the default), each actuated joint's friction at the interval's mean
            velocity (:func:`~wipmpc.robot.joint_dynamics.held_torque_friction`; nothing without
            friction in the model); "midpoint" (opt-in), all of eq. (17) at x̄: the interval's mean
            acceleration is then u (from a state with the arms at 0.6 rad/s eq. (17) of x^k misses
            it by 1.35 rad/s², x̄'s by 0.11), but the model's gravity at the posture ahead drives an
            idle arm lighter than its model further from hanging (navigation-sine at links × 0.85:
            an arm 1.08 rad from hanging, where the default keeps both within 0.3); "start": all at
            x^k, the paper's (docs/ROBUSTNESS.md).
        joint_stops: The arm joints' position limits are mechanical stops that carry load (a real
            arm's, the MuJoCo plant's): a joint its motor holds on a stop at its most is kept there
            in the plan, and the stop gives what the motor does not (:mod:`wipmpc.ismpc.joint_stops`;
            condensed only). Off: every load is the motor's, the paper's model.
    """

    horizon: int = 25
    dt: float = 0.02
    stage_dt: float | None = None
    K: np.ndarray = None  # type: ignore[assignment]
    W_r: np.ndarray = None  # type: ignore[assignment]
    W_u: np.ndarray = None  # type: ignore[assignment]
    W_p: np.ndarray = None  # type: ignore[assignment]
    W_v: np.ndarray = None  # type: ignore[assignment]
    q_a_preferred: np.ndarray = None  # type: ignore[assignment]
    stability_constraint: bool = True
    solver: str = DEFAULT_SOLVER
    state_limits: StateLimits | None = None
    W_pitch: float = 0.0
    formulation: str = "condensed"
    lazy_rows: bool = True
    reference_limits: ReferenceLimits = field(default_factory=ReferenceLimits)
    trust_region: float = 0.0
    trust_region_adaptive: bool = True
    heading: HeadingSettings = field(default_factory=HeadingSettings)
    step_budget: StepBudget = field(default_factory=StepBudget)
    estimator: EstimatorConfig | None = DEFAULT_ESTIMATOR
    heading_linearization: bool = False
    latency_steps: int = 0
    torque_configuration: bool = False
    posture_margin: float = 0.0
    pitch_coupling: bool = False
    reference_feedforward: bool = False
    dropout_steps: int = DEFAULT_DROPOUT_STEPS
    held_torque: str = "friction"
    joint_stops: bool = False

    def __post_init__(self) -> None:
        h = self.horizon
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1:
            raise ConfigError("ISMPCConfig.horizon", f"must be a whole number of stages ≥ 1, got {h!r}")
        dt = self.dt
        if isinstance(dt, bool) or not (isinstance(dt, numbers.Real) and math.isfinite(dt) and dt > 0):
            raise ConfigError("ISMPCConfig.dt", f"must be a control period > 0 s, got {self.dt!r}")
        sd = self.stage_dt
        if sd is not None and not stage_dt_in_range(sd, self.dt):
            raise ConfigError(
                "ISMPCConfig.stage_dt",
                f"must be in [δ, {MAX_STAGE_RATIO:g} δ] = [{self.dt:g}, {MAX_STAGE_RATIO * self.dt:g}] s, got {sd!r}",
            )
        if self.formulation not in FORMULATIONS:
            raise ConfigError(
                "ISMPCConfig.formulation", f"'{self.formulation}' is not one of: {', '.join(FORMULATIONS)}"
            )
        d = self.latency_steps
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d <= self.horizon:
            raise ConfigError(
                "ISMPCConfig.latency_steps",
                f"must be a whole number of control steps in [0, N = {self.horizon}], got {d!r}",
            )
        n = self.dropout_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ConfigError("ISMPCConfig.dropout_steps", f"must be a whole number of control steps ≥ 0, got {n!r}")
        if self.torque_configuration and self.formulation != "condensed":
            raise ConfigError("ISMPCConfig.torque_configuration", "needs the condensed formulation")
        if self.pitch_coupling and (self.formulation != "condensed" or self.W_pitch > 0):
            raise ConfigError("ISMPCConfig.pitch_coupling", "needs the condensed formulation and W_pitch = 0")
        if self.posture_margin and self.formulation != "condensed":
            raise ConfigError("ISMPCConfig.posture_margin", "needs the condensed formulation")
        if self.joint_stops and self.formulation != "condensed":
            raise ConfigError("ISMPCConfig.joint_stops", "needs the condensed formulation")
        e = self.estimator
        if d and e is not None and e.delay_steps not in (0, d):
            raise ConfigError(
                "ISMPCConfig.latency_steps",
                f"{d} contradicts the estimator's delay_steps = {e.delay_steps}: one latency, give it once",
            )

    def check_sizes(self, task_dim: int, n_a: int) -> None:
        """Raises a one-line ConfigError unless every weight has the size of this task and robot.

        K, W_r: m entries (the task's); W_u: 2 + n_a; W_p, W_v, q_a_preferred: n_a (:func:`weight_sizes`).
        """
        for name, size in weight_sizes(task_dim, n_a).items():
            value = getattr(self, name)
            shape = None if value is None else np.shape(value)
            if shape != (size,):
                raise ConfigError(
                    f"ISMPCConfig.{name}",
                    f"needs {size} entries for this task (m = {task_dim}) and robot (n_a = {n_a}), got "
                    + ("none" if shape is None else f"shape {shape}"),
                )

    def with_paper_rows(self) -> ISMPCConfig:
        """This config with the paper's rows (15), pitch model (9) and L_a: no state terms, no posture margin.

        What both formulations build (the state-linearized terms are condensed-only): the QP the
        formulation comparisons (tests, ``wipmpc bench --conditioning``) compare.
        """
        return dataclasses.replace(self, torque_configuration=False, posture_margin=0.0, pitch_coupling=False)

    @property
    def delta_p(self) -> float:
        """δ_p, the length of a prediction stage [s] (``stage_dt``, or δ)."""
        return self.dt if self.stage_dt is None else float(self.stage_dt)

    @property
    def preview_s(self) -> float:
        """T_c = N δ_p, how far the prediction looks ahead [s]."""
        return self.horizon * self.delta_p

    @staticmethod
    def make(
        task_dim: int,
        n_a: int,
        horizon: int = 25,
        dt: float = 0.02,
        K: float | list[float] = 1.0,
        stage_dt: float | None = None,
        W_r: float | list[float] = 1.0,
        W_u: float | list[float] = 1.0,
        W_p: float | list[float] = 1.0,
        W_v: float | list[float] = 1.0,
        q_a_preferred: float | list[float] = 0.0,
        stability_constraint: bool = True,
        solver: str = DEFAULT_SOLVER,
        state_limits: StateLimits | None = None,
        formulation: str = "condensed",
        lazy_rows: bool = True,
        W_pitch: float = 0.0,
        reference_limits: ReferenceLimits | None = None,
        trust_region: float = 0.0,
        trust_region_adaptive: bool = True,
        heading: HeadingSettings | None = None,
        step_budget: StepBudget | None = None,
        estimator: EstimatorConfig | None = DEFAULT_ESTIMATOR,
        heading_linearization: bool = False,
        latency_steps: int = 0,
        torque_configuration: bool = False,
        posture_margin: float = 0.0,
        pitch_coupling: bool = False,
        reference_feedforward: bool = False,
        dropout_steps: int = DEFAULT_DROPOUT_STEPS,
        held_torque: str = "friction",
        joint_stops: bool = False,
    ) -> ISMPCConfig:
        """Builds a config, broadcasting scalar weights to the diagonal of the right size.

        The unit weights here are placeholders: :func:`wipmpc.ismpc.defaults.paper_weights` gives
        the paper's of Sect. V for a robot and task (what a scenario file without ``[weights]``
        gets), e.g. ``ISMPCConfig.make(..., **vars(paper_weights(robot, task.dim, task.jacobian(q))))``.
        """

        def diag(value: float | list[float], size: int) -> np.ndarray:
            arr = np.asarray(value, dtype=float)
            return np.full(size, float(arr)) if arr.ndim == 0 else arr.copy()

        return ISMPCConfig(
            horizon=int(horizon),
            dt=float(dt),
            stage_dt=None if stage_dt is None else float(stage_dt),
            K=diag(K, task_dim),
            W_r=diag(W_r, task_dim),
            W_u=diag(W_u, 2 + n_a),
            W_p=diag(W_p, n_a),
            W_v=diag(W_v, n_a),
            q_a_preferred=diag(q_a_preferred, n_a),
            stability_constraint=bool(stability_constraint),
            solver=solver,
            state_limits=state_limits,
            formulation=formulation,
            lazy_rows=bool(lazy_rows),
            W_pitch=float(W_pitch),
            reference_limits=reference_limits or ReferenceLimits(),
            trust_region=float(trust_region),
            trust_region_adaptive=bool(trust_region_adaptive),
            heading=heading or HeadingSettings(),
            step_budget=step_budget or StepBudget(),
            estimator=estimator,
            heading_linearization=bool(heading_linearization),
            latency_steps=latency_steps,
            torque_configuration=bool(torque_configuration),
            posture_margin=float(posture_margin),
            pitch_coupling=bool(pitch_coupling),
            reference_feedforward=bool(reference_feedforward),
            dropout_steps=dropout_steps,
            held_torque=held_torque,
            joint_stops=bool(joint_stops),
        )
