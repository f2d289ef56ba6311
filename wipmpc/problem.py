"""From a validated scenario to the objects that run it: robot, task, reference, controller config."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.budget import DEFAULT_SOLVER_ITERATIONS, StepBudget
from wipmpc.ismpc.config import ISMPCConfig, weight_sizes
from wipmpc.ismpc.defaults import default_stage_dt, paper_weights
from wipmpc.ismpc.feedforward import FEEDFORWARD_GROUND_ONLY
from wipmpc.ismpc.feedforward import applies as feedforward_applies
from wipmpc.ismpc.heading import HeadingSettings
from wipmpc.ismpc.posture import DEFAULT_SHARE
from wipmpc.ismpc.stability import terminal_pitch
from wipmpc.ismpc.state_limits import StateLimits
from wipmpc.ismpc.task_reference import ReferenceLimits, default_reference_limits
from wipmpc.ismpc.trust_region import DEFAULT_TRUST_REGION
from wipmpc.references import REFERENCES, Reference
from wipmpc.robot.description import Robot, load_robot
from wipmpc.scenarios import checks
from wipmpc.scenarios.estimator_schema import check_names as check_adaptation_names
from wipmpc.scenarios.estimator_schema import check_sizes as check_estimator_sizes
from wipmpc.scenarios.schema import CONTROLLER_MODELS, MPCSpec, Scenario
from wipmpc.solvers import sparse_solvers
from wipmpc.solvers.registry import check_solver
from wipmpc.tasks import TASKS, Task


@dataclass(frozen=True)
class Problem:
    """Everything a closed-loop run needs, built once from a scenario."""

    scenario: Scenario
    robot: Robot
    task: Task
    reference: Reference
    config: ISMPCConfig
    initial_state: RobotState
    controller_robot: Robot | None = None  # the controller's model when it is not ``robot`` ([mpc] controller_model)
    controller_task: Task | None = None  # the task on it

    @property
    def model_robot(self) -> Robot:
        """The robot the controller is built on: ``robot`` (the description), or the plant's own."""
        return self.robot if self.controller_robot is None else self.controller_robot

    @property
    def model_task(self) -> Task:
        """The task on :attr:`model_robot`."""
        return self.task if self.controller_task is None else self.controller_task


def make_task(robot: Robot, scenario: Scenario) -> Task:
    """The task function of the scenario's [task] section."""
    spec = scenario.task
    return TASKS.get(spec.type, f"{scenario.source}: [task] type").from_params(
        robot, spec.params, f"{scenario.source}: [task]"
    )


def initial_state(robot: Robot, scenario: Scenario) -> RobotState:
    """The scenario's initial state; φ defaults to the static equilibrium φ* of the arm posture."""
    spec = scenario.initial_state
    where = f"{scenario.source}: [initial_state]"
    q_a = np.zeros(robot.n_a) if spec.q_a is None else np.asarray(spec.q_a, dtype=float)
    if q_a.size != robot.n_a:
        raise ConfigError(where, f"q_a needs {robot.n_a} entries ({', '.join(robot.actuated_names)}), got {q_a.size}")
    q = np.r_[spec.x, spec.y, spec.theta, 0.0, q_a]
    q[3] = PitchDynamics(robot).equilibrium_pitch(q) if spec.phi is None else spec.phi
    nu = np.zeros(robot.nv) if spec.nu is None else np.asarray(spec.nu, dtype=float)
    if nu.size != robot.nv:
        raise ConfigError(where, f"nu needs {robot.nv} entries (v, ω, v_φ, v_a), got {nu.size}")
    return RobotState(q=q, nu=nu)


def state_limits(robot: Robot, scenario: Scenario) -> StateLimits | None:
    """Soft state limits: the URDF's joint and velocity limits unless the scenario overrides them.

    Base speed limits default to what the wheel speed limit allows for each motion alone:
    |v| ≤ R ψ̇_max and |ω| ≤ R ψ̇_max / a.
    """
    spec = scenario.state_limits
    if not spec.enabled:
        return None
    where = f"{scenario.source}: [state_limits]"

    def sized(key: str, value: tuple[float, ...] | None, default: np.ndarray) -> np.ndarray:
        if value is None:
            return default.astype(float).copy()
        if len(value) != robot.n_a:
            raise ConfigError(
                where, f"{key} needs {robot.n_a} entries ({', '.join(robot.actuated_names)}), got {len(value)}"
            )
        return np.asarray(value, dtype=float)

    lower = sized("q_a_lower", spec.q_a_lower, robot.q_a_lower)
    upper = sized("q_a_upper", spec.q_a_upper, robot.q_a_upper)
    if np.any(lower >= upper):
        raise ConfigError(where, f"q_a_lower {lower.tolist()} must be below q_a_upper {upper.tolist()}")
    v_a = sized("v_a_max", spec.v_a_max, robot.v_a_limit)
    v_a = np.where(v_a > 0, v_a, np.inf)  # a URDF velocity of 0 means "not given"
    wheel = robot.wheel_velocity_limit
    return StateLimits(
        q_a_lower=lower,
        q_a_upper=upper,
        v_a_max=v_a,
        v_max=spec.v_max if spec.v_max is not None else robot.R * wheel,
        omega_max=spec.omega_max if spec.omega_max is not None else robot.R * wheel / robot.a,
        slack_linear=spec.slack_linear,
        slack_quadratic=spec.slack_quadratic,
    )


def reference_limits(robot: Robot, task: Task, mpc: MPCSpec) -> ReferenceLimits:
    """Bounds on the velocity reference (16): the scenario's, else the defaults of :mod:`task_reference`."""
    return default_reference_limits(robot, task, mpc.reference_speed, mpc.reference_accel)


WEIGHTS = ("W_r", "W_u", "W_p", "W_v")  # the cost's weights a scenario may leave to the defaults


def heading_settings(task: Task, mpc: MPCSpec, W_r: Any) -> HeadingSettings:
    """The heading-aware term (:mod:`wipmpc.ismpc.heading`): W_θ = mean(W_r) (0.5 m)² unless the scenario sets it."""
    if mpc.heading_weight is not None:
        return HeadingSettings(weight=mpc.heading_weight)
    if task.kind not in ("navigation", "hand_position"):
        return HeadingSettings()  # a user's task need not have a ground point first
    return HeadingSettings(weight=float(np.mean(W_r)) * 0.25)


def stage_dt(robot: Robot, mpc: MPCSpec, q: np.ndarray) -> float | None:
    """δ_p as the scenario sets it; unset, the one whose preview suits the robot's pitch mode.

    :func:`~wipmpc.ismpc.defaults.default_stage_dt` of λ_u* at the start posture ``q`` (a robot
    with no unstable pitch mode, or none that the model can say, keeps the paper's grid, δ_p = δ).
    """
    if mpc.stage_dt is not None:
        return mpc.stage_dt
    try:
        lambda_u = terminal_pitch(PitchDynamics(robot), q).lambda_u
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        return None
    if not np.isfinite(lambda_u) or lambda_u <= 0:
        return None
    return default_stage_dt(lambda_u, mpc.horizon, mpc.dt)


def cost_weights(robot: Robot, task: Task, mpc: MPCSpec, q: np.ndarray) -> dict[str, Any]:
    """W_r, W_u, W_p, W_v as the scenario sets them; each one it does not set, the paper's for this task.

    :func:`~wipmpc.ismpc.defaults.paper_weights` of the task's Jacobian at the start ``q``: Sect. V-A's
    for a task that moves no arm joint, Sect. V-B's by joint role for one that does.
    """
    paper = paper_weights(robot, task.dim, task.jacobian(q))
    return {key: getattr(paper, key) if getattr(mpc, key) is None else getattr(mpc, key) for key in WEIGHTS}


def step_budget(mpc: MPCSpec) -> StepBudget:
    """The per-step budget: δ/2 of CPU time unless the scenario sets it (0: none)."""
    ms = 0.5e3 * mpc.dt if mpc.step_budget_ms is None else mpc.step_budget_ms
    iterations = DEFAULT_SOLVER_ITERATIONS if mpc.solver_iterations is None else mpc.solver_iterations
    return StepBudget(budget_ms=ms if ms > 0 else np.inf, solver_iterations=iterations)


def build_problem(scenario: Scenario, robot: Robot | None = None) -> Problem:
    """Loads the robot and checks every size against it (weights, posture, reference dimension)."""
    where = str(scenario.source)
    robot = robot or load_robot(
        scenario.robot, relative_to=scenario.source.parent, where=f"{where}: [robot] description"
    )
    task = make_task(robot, scenario)
    reference = REFERENCES.get(scenario.reference.type, f"{where}: [reference] type")(**scenario.reference.params)
    if reference.dim != task.dim:
        raise ConfigError(
            where,
            f"[reference] {scenario.reference.type} is {reference.dim}-D but the {task.kind} task is {task.dim}-D",
        )
    check_reach(scenario, robot, task, reference)
    mpc = scenario.mpc
    for key, size in weight_sizes(task.dim, robot.n_a).items():
        value = getattr(mpc, key)
        if isinstance(value, list) and len(value) != size:
            section = "mpc" if key == "K" else "weights"
            raise ConfigError(
                where, f"[{section}] {key} needs {size} entries for this robot and task, got {len(value)}"
            )
    check_solver(mpc.solver, checks.where_of(scenario, "mpc.solver"))
    check_estimator_sizes(scenario.estimator, robot.nv, where)
    check_adaptation_names(scenario.estimator.adaptation, robot, where)
    if mpc.formulation == "sparse" and mpc.solver not in sparse_solvers():
        options = (scenario.origins.get(k) for k in ("mpc.formulation", "mpc.solver"))
        cli = [o for o in options if o and o != checks.OVERRIDE]
        raise ConfigError(
            " ".join(cli) if cli else where,
            ("" if cli else "[mpc] ")
            + f"solver '{mpc.solver}' takes dense matrices only; the sparse formulation needs one of: "
            + ", ".join(sparse_solvers()),
        )
    checks.check_timing(scenario)
    for key in ("torque_configuration", "pitch_coupling", "posture_margin", "joint_stops"):  # condensed QP only
        value = getattr(mpc, key)
        if value and (mpc.formulation != "condensed" or (key == "pitch_coupling" and mpc.W_pitch > 0)):
            need = "the condensed formulation" + (" and W_pitch = 0" if key == "pitch_coupling" else "")
            shown = "true" if value is True else f"{value:g}"
            raise ConfigError(checks.where_of(scenario, f"mpc.{key}"), f"{shown} needs {need}")
    checks.check_latency(scenario)
    checks.check_horizon(scenario, robot.n_u)
    checks.check_noise(scenario, robot.n_a)
    payload = scenario.disturbances.perturbation
    if payload.payload_mass > 0:
        robot.hand_frame(payload.payload_frame, checks.where_of(scenario, "disturbances.payload.frame"))
        own = robot.total_mass
        if payload.payload_mass > own:  # a hand carrying more than the whole robot: a unit or a typo
            by_option = checks.where_of(scenario, "disturbances.payload.frame")  # --payload sets both
            raise ConfigError(
                by_option if by_option.startswith("--") else checks.where_of(scenario, "disturbances.payload.mass"),
                f"{payload.payload_mass:g} kg is more than the robot's own {own:.1f} kg (a payload in grams?)",
            )
    for push in scenario.disturbances.pushes:  # bad names fail here, before the run
        robot.frame_id(robot.point_frame(push.body), push.origin or f"{where}: [disturbances] push body")
    if mpc.controller_model not in CONTROLLER_MODELS:
        raise ConfigError(
            checks.where_of(scenario, "mpc.controller_model"),
            f"'{mpc.controller_model}' is not one of: {', '.join(CONTROLLER_MODELS)}",
        )
    controller_robot = controller_task = None
    if mpc.controller_model == "plant":  # an oracle: the controller gets the plant's masses, CoM, payload, friction
        controller_robot = plant_model(robot, scenario)
        controller_task = make_task(controller_robot, scenario)
    model = robot if controller_robot is None else controller_robot  # what the derived settings see
    start = initial_state(robot, scenario)
    moves_arms = arm_task(task, start.q)
    weights = cost_weights(robot, task, mpc, start.q)
    config = ISMPCConfig.make(
        task_dim=task.dim,
        n_a=robot.n_a,
        horizon=mpc.horizon,
        dt=mpc.dt,
        stage_dt=stage_dt(model, mpc, start.q),
        K=mpc.K,
        **weights,
        q_a_preferred=mpc.q_a_preferred,
        stability_constraint=mpc.stability_constraint,
        solver=mpc.solver,
        state_limits=state_limits(robot, scenario),
        formulation=mpc.formulation,
        W_pitch=mpc.W_pitch,
        reference_limits=reference_limits(robot, task, mpc),
        trust_region=DEFAULT_TRUST_REGION if mpc.trust_region is None else mpc.trust_region,
        trust_region_adaptive=mpc.trust_region_adaptive,
        heading=heading_settings(task, mpc, weights["W_r"]),
        heading_linearization=mpc.heading_linearization,
        step_budget=step_budget(mpc),
        estimator=scenario.estimator,
        latency_steps=mpc.latency_steps,
        dropout_steps=mpc.dropout_steps,
        held_torque=mpc.held_torque,
        torque_configuration=torque_rows_in_state(model, scenario, moves_arms),
        posture_margin=posture_margin(scenario, moves_arms),
        pitch_coupling=state_aware(mpc.pitch_coupling, model, scenario),
        reference_feedforward=reference_feedforward(task, scenario),
        joint_stops=joint_stops(scenario),
    )
    checks.check_initial_pitch(scenario, float(start.q[3]))
    limits = config.state_limits or measured_limits(robot, scenario)
    checks.check_posture(scenario, robot.actuated_names, start.q[4:], limits.q_a_lower, limits.q_a_upper)
    return Problem(scenario, robot, task, reference, config, start, controller_robot, controller_task)


#: How far beyond the heights a hand reaches at rest a reference may go before it is taken for a
#: mistake (units, a typo) and refused [m]; a nearer one runs with the arm held at its limit (arm-limit).
REACH_TOLERANCE_M = 0.1


def check_reach(scenario: Scenario, robot: Robot, task: Task, reference: Reference) -> None:
    """Refuses a hand task whose reference leaves the hand's heights by more than :data:`REACH_TOLERANCE_M`.

    The heights are the task frame's at rest over the arm joints' ranges
    (:func:`~wipmpc.experiments.feasibility.reach_heights`; the base moves it anywhere in x, y); the
    reference is sampled every 0.05 s over the run.

    Raises:
        ConfigError: The first time at which the reference is out of reach, its height and the range.
    """
    if task.kind != "hand_position" or robot.n_a == 0:
        return
    from wipmpc.experiments.feasibility import reach_heights

    duration = float(scenario.simulation.duration)
    times = np.linspace(0.0, duration, int(min(2000, duration / 0.05)) + 1)
    z = reference.evaluate(times)[0][:, 2]
    low, high = reach_heights(robot, task)
    out = (z < low - REACH_TOLERANCE_M) | (z > high + REACH_TOLERANCE_M)
    if not out.any():
        return
    k = int(np.argmax(out))
    frame = scenario.task.params.get("frame", "the task's frame")
    raise ConfigError(
        f"{scenario.source}: [reference]",
        f"the target is out of reach at t = {times[k]:.2f} s: a height of {z[k]:.3f} m, where the hand "
        f"'{frame}' reaches {low:.3f}-{high:.3f} m at rest (heights in m; within {REACH_TOLERANCE_M:g} m "
        "of that a run goes on, the arm at its limit)",
    )


def plant_model(robot: Robot, scenario: Scenario) -> Robot:
    """The robot as the scenario's plant has it, as a controller model (``[mpc] controller_model = "plant"``).

    :func:`~wipmpc.robot.perturb.perturb_robot` of the scenario's mismatch and payload, with the
    plant's joint friction (the URDF's × ``friction_scale`` plus the extra values) in the model.
    What a perfect estimate would give the controller: a run that fails with it fails for a reason
    other than the model error (the task asks more than the motors have, or more than the
    controller can do with any model).
    """
    from wipmpc.robot.perturb import perturb_robot

    true = perturb_robot(robot, scenario.disturbances.perturbation, checks.where_of(scenario, "disturbances"))
    if true.friction is not None and not true.friction.modeled:
        true = dataclasses.replace(true, friction=dataclasses.replace(true.friction, modeled=True))
    return true


def arm_task(task: Task, q: np.ndarray) -> bool:
    """Whether the task moves the arms: its Jacobian at ``q`` has a nonzero arm column (a hand task)."""
    J = np.asarray(task.jacobian(q), dtype=float)
    return bool(np.any(J[:, 3:] != 0.0))


def torque_rows_in_state(robot: Robot, scenario: Scenario, moves_arms: bool) -> bool:
    """``[mpc] torque_configuration`` as set; unset, on (condensed QP) with friction or an arm task.

    Unset, it is on when the model has joint friction or the task moves the arms (``moves_arms``:
    :func:`arm_task` at the initial configuration).

    The rows (15) linearized in the state let the QP see which wheel speeds and postures unload a
    joint at its limit: with joint friction in the model it is what keeps the robot up
    (:func:`state_aware`); on a hand task under links heavier than the model, it is what finds the
    postures within the elbow's limit (helix at masses × 1.15 on the reduced plant: 270 mm off
    without, 4.0 mm with; docs/ROBUSTNESS.md). Back to back on helix its step time was within the
    machine's noise (docs/PERFORMANCE.md).
    """
    mpc = scenario.mpc
    if mpc.torque_configuration is not None:
        return bool(mpc.torque_configuration)
    return mpc.formulation == "condensed" and (state_aware(None, robot, scenario) or moves_arms)


def posture_margin(scenario: Scenario, moves_arms: bool) -> float:
    """``[mpc] posture_margin`` as set; unset, the default share for an arm task, else 0.

    The default is :data:`~wipmpc.ismpc.posture.DEFAULT_SHARE` for a task that moves the arms
    (condensed QP), 0 (off) otherwise.
    """
    mpc = scenario.mpc
    if mpc.posture_margin is not None:
        return float(mpc.posture_margin)
    return DEFAULT_SHARE if mpc.formulation == "condensed" and moves_arms else 0.0


def joint_stops(scenario: Scenario) -> bool:
    """``[mpc] joint_stops`` as set; unset, on where the plant has the URDF's limits as stops (MuJoCo).

    The reduced plant has no stops (:mod:`wipmpc.ismpc.state_limits`); a real arm's mechanical
    stops are the user's to declare. Condensed QP only (:mod:`wipmpc.ismpc.joint_stops`).
    """
    mpc = scenario.mpc
    if mpc.joint_stops is not None:
        return bool(mpc.joint_stops)
    return mpc.formulation == "condensed" and scenario.simulation.plant == "mujoco"


def reference_feedforward(task: Task, scenario: Scenario) -> bool:
    """``[mpc] reference_feedforward`` as set; unset, on for a ground task (:mod:`wipmpc.ismpc.feedforward`).

    Raises:
        ConfigError: Set true for a task it is not defined for (a hand task).
    """
    setting = scenario.mpc.reference_feedforward
    if setting is None:
        return feedforward_applies(task.dim)
    if setting and not feedforward_applies(task.dim):
        raise ConfigError(f"{scenario.source}: [mpc] reference_feedforward", FEEDFORWARD_GROUND_ONLY.format(m=task.dim))
    return bool(setting)


def state_aware(setting: bool | None, robot: Robot, scenario: Scenario) -> bool:
    """``pitch_coupling`` as set; unset, on when the model has joint friction.

    That is the URDF's ``<dynamics>`` with ``model_joint_friction = true``, or the estimator's
    friction correction (``[estimator] friction``, by default on when the joint map does not model
    the URDF's friction), which puts an estimated friction in the model. Joint damping makes
    the pitch acceleration (9) depend on the velocities the plan gives the joints, which the
    paper's model freezes at the auxiliary trajectory: with 2 N·m·s/rad on the wheels, helix is
    38 mm off without it and 19.7 mm with it (the torque rows in the state: docs/ROBUSTNESS.md).
    """
    if setting is not None:
        return bool(setting)
    mpc, estimator = scenario.mpc, scenario.estimator
    friction = robot.friction
    urdf = friction is not None and not friction.is_zero
    estimated = (
        estimator is not None
        and estimator.enabled
        and (estimator.friction if estimator.friction is not None else urdf and not friction.modeled)
    )
    modelled = (urdf and friction.modeled) or bool(estimated)
    return modelled and mpc.formulation == "condensed" and mpc.W_pitch == 0


def measured_limits(robot: Robot, scenario: Scenario) -> StateLimits:
    """The joint and speed limits a run is checked and measured against.

    The scenario's [state_limits] values (URDF limits unless overridden), also when the controller
    runs without them (``enabled = false``).
    """
    import dataclasses

    on = dataclasses.replace(scenario, state_limits=dataclasses.replace(scenario.state_limits, enabled=True))
    limits = state_limits(robot, on)
    assert limits is not None  # enabled
    return limits
