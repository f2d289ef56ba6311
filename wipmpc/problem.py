"""From a validated scenario to the objects that run it: robot, task, reference, controller config."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.state_limits import StateLimits
from wipmpc.references import REFERENCE_TYPES, Reference
from wipmpc.robot.description import Robot, load_robot
from wipmpc.scenarios.estimator_schema import check_sizes as check_estimator_sizes
from wipmpc.scenarios.schema import Scenario
from wipmpc.solvers import sparse_solvers
from wipmpc.solvers.registry import check_solver
from wipmpc.tasks import HandPositionTask, NavigationTask, Task


@dataclass(frozen=True)
class Problem:
    """Everything a closed-loop run needs, built once from a scenario."""

    scenario: Scenario
    robot: Robot
    task: Task
    reference: Reference
    config: ISMPCConfig
    initial_state: RobotState


def make_task(robot: Robot, scenario: Scenario) -> Task:
    """The task function of the scenario's [task] section."""
    spec = scenario.task
    if spec.type == "navigation":
        return NavigationTask(spec.d)
    return HandPositionTask(robot, spec.frame, f"{scenario.source}: [task] frame")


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


def build_problem(scenario: Scenario, robot: Robot | None = None) -> Problem:
    """Loads the robot and checks every size against it (weights, posture, reference dimension)."""
    where = str(scenario.source)
    robot = robot or load_robot(scenario.robot, relative_to=scenario.source.parent)
    task = make_task(robot, scenario)
    reference = REFERENCE_TYPES[scenario.reference.type](**scenario.reference.params)
    if reference.dim != task.dim:
        raise ConfigError(
            where,
            f"[reference] {scenario.reference.type} is {reference.dim}-D but the {task.kind} task is {task.dim}-D",
        )
    mpc = scenario.mpc
    sizes = {
        "K": task.dim,
        "W_r": task.dim,
        "W_u": robot.n_u,
        "W_p": robot.n_a,
        "W_v": robot.n_a,
        "q_a_preferred": robot.n_a,
    }
    for key, size in sizes.items():
        value = getattr(mpc, key)
        if isinstance(value, list) and len(value) != size:
            section = "mpc" if key == "K" else "weights"
            raise ConfigError(
                where, f"[{section}] {key} needs {size} entries for this robot and task, got {len(value)}"
            )
    check_solver(mpc.solver, f"{where}: [mpc] solver")
    check_estimator_sizes(scenario.estimator, robot.nv, where)
    if mpc.formulation == "sparse" and mpc.solver not in sparse_solvers():
        raise ConfigError(
            where,
            f"[mpc] solver '{mpc.solver}' takes dense matrices only; formulation = \"sparse\" needs one of: "
            + ", ".join(sparse_solvers()),
        )
    config = ISMPCConfig.make(
        task_dim=task.dim,
        n_a=robot.n_a,
        horizon=mpc.horizon,
        dt=mpc.dt,
        K=mpc.K,
        W_r=mpc.W_r,
        W_u=mpc.W_u,
        W_p=mpc.W_p,
        W_v=mpc.W_v,
        q_a_preferred=mpc.q_a_preferred,
        stability_constraint=mpc.stability_constraint,
        solver=mpc.solver,
        state_limits=state_limits(robot, scenario),
        formulation=mpc.formulation,
        W_pitch=mpc.W_pitch,
        estimator=scenario.estimator,
    )
    return Problem(scenario, robot, task, reference, config, initial_state(robot, scenario))
