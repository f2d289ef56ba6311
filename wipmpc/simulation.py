"""Closed-loop simulation: controller and plant, sampled every δ, logged, with fall detection."""

from __future__ import annotations

import gc
import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.log import SimulationLog
from wipmpc.plants.plant import Plant
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import Problem
from wipmpc.robot.skeleton import Skeleton

logger = logging.getLogger(__name__)


@dataclass
class SimulationResult:
    """A run's log and how it ended.

    Attributes:
        log: The time series.
        status: "ok", "fell" (|φ| passed the fall threshold) or "failed" (an error stopped it).
        message: Why it ended early, if it did.
        qp_failures: QPs that failed (each fell back on the shifted previous solution).
        plant: The plant's name.
    """

    log: SimulationLog
    status: str
    message: str
    qp_failures: int
    plant: str


def make_plant(problem: Problem, name: str | None = None) -> Plant:
    """The plant of the scenario (or ``name``)."""
    name = name or problem.scenario.simulation.plant
    if name == "mujoco":
        from wipmpc.plants.mujoco import MujocoPlant  # optional dependency

        return MujocoPlant(problem.robot, problem.scenario)
    return ReducedModelPlant(problem.robot, substep_s=problem.scenario.simulation.substep)


def simulate(
    problem: Problem,
    controller: ISMPC | None = None,
    plant: Plant | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Runs the closed loop for the scenario's duration (or ``duration_s``).

    The run stops early when the robot falls or a step raises; what was computed is kept.
    BLAS is pinned to one thread and garbage collection is kept out of the timed steps.
    """
    from threadpoolctl import threadpool_limits

    scenario = problem.scenario
    robot = problem.robot
    controller = controller or ISMPC(robot, problem.task, problem.reference, problem.config)
    plant = plant or make_plant(problem)
    dt = problem.config.dt
    duration = scenario.simulation.duration if duration_s is None else duration_s
    steps = int(round(duration / dt))
    skeleton = Skeleton(robot)
    rows: dict[str, list] = {
        k: []
        for k in (
            "t",
            "q",
            "nu",
            "tau",
            "tau_cmd",
            "r",
            "r_d",
            "phi_star",
            "eta_u",
            "eta_u_target",
            "skeleton",
            "mpc_ms",
            "qp_ok",
        )
    }
    status, message = "ok", ""
    plant.reset(problem.initial_state)
    state: RobotState = plant.state
    gc_was_enabled = gc.isenabled()
    with threadpool_limits(limits=1, user_api="blas"):
        gc.disable()
        try:
            for k in range(steps + 1):
                t = k * dt
                if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.nu))):
                    status, message = "failed", f"non-finite state at t = {t:.2f} s"
                    break
                if abs(state.q[3]) > scenario.simulation.fall_pitch:
                    status, message = (
                        "fell",
                        f"|φ| = {abs(state.q[3]):.2f} rad > {scenario.simulation.fall_pitch} at t = {t:.2f} s",
                    )
                    break
                plan = controller.plan(t, state)
                r_d, _ = problem.reference.evaluate(np.array([t]))
                eta = np.array([state.q[3], state.nu[2]])
                rows["t"].append(t)
                rows["q"].append(state.q)
                rows["nu"].append(state.nu)
                rows["tau"].append(plan.tau)
                rows["tau_cmd"].append(plan.tau_commanded)
                rows["r"].append(problem.task.value(state.q))
                rows["r_d"].append(r_d[0])
                rows["phi_star"].append(plan.tail.phi_star)
                rows["eta_u"].append(plan.tail.eta_u(eta))
                rows["eta_u_target"].append(plan.tail.eta_u_target)
                rows["skeleton"].append(skeleton.points(state.q))
                rows["mpc_ms"].append(plan.timing_ms["total"])
                rows["qp_ok"].append(plan.qp_ok)
                if progress is not None:
                    progress(k, steps)
                if k == steps:
                    break
                state = plant.step(plan.tau, dt)
                if k % 50 == 49:
                    gc.collect(0)
        except Exception as e:
            status, message = "failed", f"{type(e).__name__}: {e}"
            logger.debug("simulation failed", exc_info=True)
        finally:
            if gc_was_enabled:
                gc.enable()
    n = len(rows["t"])
    nq, nv, nu_ = robot.nq, robot.nv, robot.n_u
    m = problem.task.dim

    def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.array(rows[key], dtype=float).reshape((n, *shape))

    log = SimulationLog(
        t=arr("t", ()),
        q=arr("q", (nq,)),
        nu=arr("nu", (nv,)),
        tau=arr("tau", (nu_,)),
        tau_commanded=arr("tau_cmd", (nu_,)),
        tau_limit=robot.tau_limit.copy(),
        actuator_names=list(robot.actuator_names),
        r=arr("r", (m,)),
        r_d=arr("r_d", (m,)),
        task_kind=problem.task.kind,
        phi_star=arr("phi_star", ()),
        eta_u=arr("eta_u", ()),
        eta_u_target=arr("eta_u_target", ()),
        skeleton=arr("skeleton", (len(skeleton.names), 3)),
        skeleton_names=list(skeleton.names),
        skeleton_edges=list(skeleton.edges),
        wheel_radius=robot.R,
        wheel_point_indices=skeleton.wheel_indices,
        mpc_ms=arr("mpc_ms", ()),
        qp_ok=np.array(rows["qp_ok"], dtype=bool),
    )
    return SimulationResult(
        log=log,
        status=status,
        message=message,
        qp_failures=controller.qp_failures,
        plant=getattr(plant, "name", type(plant).__name__),
    )
