"""Closed-loop simulation: controller and plant, sampled every δ, logged, with fall detection."""

from __future__ import annotations

import gc
import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wipmpc.disturbances import Disturbances, Push
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.log import SimulationLog
from wipmpc.plants import PLANTS, Plant
from wipmpc.problem import Problem
from wipmpc.robot.skeleton import Skeleton
from wipmpc.robustness import model_assumptions

logger = logging.getLogger(__name__)


@dataclass
class SimulationResult:
    """A run's log and how it ended.

    Attributes:
        log: The time series.
        status: "ok" (ran to its end), "fell" (|φ| passed the fall threshold), "failed" (an error
            stopped it) or "interrupted" (``stop`` returned a reason, or KeyboardInterrupt).
        message: Why it ended early, if it did.
        qp_failures: QPs that failed (each fell back on the shifted previous solution).
        plant: The plant's name.
        disturbances: The ``disturbances`` block of the summary (pushes with the impulse applied).
        overruns: Controller steps over their time budget (``ISMPC.overruns``).
    """

    log: SimulationLog
    status: str
    message: str
    qp_failures: int
    plant: str
    disturbances: dict[str, Any] = field(default_factory=dict)
    overruns: int = 0


def make_plant(problem: Problem, name: str | None = None) -> Plant:
    """The plant of the scenario (or ``name``), built on the robot of its model mismatch and payload.

    Plants are looked up in :data:`wipmpc.plants.PLANTS`. The controller keeps ``problem.robot``;
    the reduced-model plant integrates the perturbed copy of :func:`~wipmpc.robot.perturb.perturb_robot`,
    the MuJoCo plant applies the perturbation itself.
    """
    where = f"{problem.scenario.source}: [simulation] plant" if name is None else "plant"
    return PLANTS.get(name or problem.scenario.simulation.plant, where)(problem)


def _push_segments(pushes: tuple[Push, ...], t: float, dt: float) -> list[tuple[float, list[int]]]:
    """[t, t + dt) cut at the pushes' start and end times: (length, indices of the active pushes)."""
    eps = 1e-9
    cuts = sorted({t, t + dt, *(e for p in pushes for e in (p.time_s, p.end_s) if t + eps < e < t + dt - eps)})
    if len(cuts) == 2:  # not cut: step by δ itself (t + δ − t may differ from δ in the last bit)
        return [(dt, [i for i, p in enumerate(pushes) if p.time_s <= t + 0.5 * dt < p.end_s])]
    segments = []
    for a, b in itertools.pairwise(cuts):
        mid = 0.5 * (a + b)
        segments.append((b - a, [i for i, p in enumerate(pushes) if p.time_s <= mid < p.end_s]))
    return segments


class _Sensor:
    """Between plant and controller: Gaussian noise on (q, ν), a delay of whole steps, lost measurements."""

    def __init__(self, disturbances: Disturbances, n_a: int, rng: np.random.Generator) -> None:
        self.q_std, self.nu_std = disturbances.noise.std(n_a)
        self.noisy = not disturbances.noise.is_zero
        self.delay = disturbances.delay_steps
        self.rng = rng
        self.dropout = disturbances.dropout
        # a stream of its own, so that a run's noise draws do not depend on its dropouts
        self.drop_rng = np.random.default_rng(int(rng.integers(2**63))) if self.dropout > 0 else None
        self.buffer: list[RobotState] = []

    def measure(self, state: RobotState) -> RobotState:
        """The state the controller sees at this step (call once per step, in order)."""
        if self.noisy:
            q = state.q + self.q_std * self.rng.standard_normal(state.q.size)
            nu = state.nu + self.nu_std * self.rng.standard_normal(state.nu.size)
            state = RobotState(q=q, nu=nu)
        self.buffer.append(state)
        seen = self.buffer[max(0, len(self.buffer) - 1 - self.delay)]
        del self.buffer[: max(0, len(self.buffer) - 1 - self.delay)]
        if self.drop_rng is not None and self.drop_rng.random() < self.dropout:  # a lost measurement
            return RobotState(q=np.full(seen.q.size, np.nan), nu=np.full(seen.nu.size, np.nan))
        return seen


def simulate(
    problem: Problem,
    controller: ISMPC | None = None,
    plant: Plant | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    rng: np.random.Generator | None = None,
    stop: Callable[[], str] | None = None,
) -> SimulationResult:
    """Runs the closed loop for the scenario's duration (or ``duration_s``).

    The scenario's disturbances act here: each push is applied through ``plant.set_external_force``
    over exactly [time, time + duration) (control intervals are cut at its ends), and the controller
    sees the plant's state through the sensor noise and delay (``rng`` draws the noise; by default
    a generator seeded with the disturbances' seed). Model mismatch and payload are in the plant
    (see :func:`make_plant`). The log holds the true state; with noise or delay the measured one
    is in ``log.extra["q_measured"]`` / ``["nu_measured"]`` (what the controller saw at step k).

    The run stops early when the robot falls, a step raises, ``stop()`` returns a reason (e.g.
    "SIGTERM"; checked before each step) or a KeyboardInterrupt arrives; what was computed is kept.
    BLAS is pinned to one thread and garbage collection is kept out of the timed steps.
    With the scenario's ``[simulation] prepare`` the loop calls ``controller.prepare(t_next)`` after
    each step (a controller without the method is run without).
    """
    from threadpoolctl import threadpool_limits

    scenario = problem.scenario
    robot = problem.robot
    controller = controller or ISMPC(problem.model_robot, problem.model_task, problem.reference, problem.config)
    prepare = scenario.simulation.prepare and hasattr(controller, "prepare")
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
    disturbances = scenario.disturbances
    heading = float(problem.initial_state.q[2])
    for push in disturbances.pushes:  # bad names fail here, before the run
        robot.frame_id(robot.point_frame(push.body), f"{scenario.source}: [disturbances] push body")
    forces = [push.force_world(heading) for push in disturbances.pushes]
    applied = [0.0] * len(disturbances.pushes)
    pushes = disturbances.pushes
    push_bodies = sorted({push.body for push in pushes})
    sensor = _Sensor(disturbances, robot.n_a, rng or np.random.default_rng(disturbances.seed))
    measured: dict[str, list] = {"q": [], "nu": []}
    lost = bridged = 0  # measurements lost (dropout), and of those planned from the controller's prediction
    estimates: list[np.ndarray] = []  # ŵ of the disturbance estimator, per step
    frictions: list[np.ndarray] = []  # its (b, τ_c) per actuated joint, when it estimates friction
    inertial: list[np.ndarray] = []  # θ̂ of the inertial-parameter adaptation, per step
    on_stop: list[np.ndarray] = []  # the arm joints each step held on a stop (joint_stops)
    delays: list[int] = []  # the identified latency d̂ per step ([estimator] identify_delay)
    preparations: list[float] = []  # the wall time of the prepare() each step used [ms] (NaN: none)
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
                touched = getattr(plant, "touched_ground", None)  # MuJoCo: a body other than the wheels
                if touched:
                    status, message = "fell", f"body touched the ground ({touched}) at t = {t:.2f} s"
                    break
                reason = stop() if stop is not None else ""
                if reason:
                    status, message = "interrupted", f"{reason} at t = {t:.2f} s"
                    break
                seen = state if disturbances.ideal_sensing else sensor.measure(state)
                if not disturbances.ideal_sensing:
                    measured["q"].append(seen.q)
                    measured["nu"].append(seen.nu)
                plan = controller.plan(t, seen)
                if not (np.all(np.isfinite(seen.q)) and np.all(np.isfinite(seen.nu))):
                    lost += 1
                    bridged += int(bool(getattr(plan, "predicted_state", False)))
                if plan.disturbance is not None:
                    estimates.append(plan.disturbance)
                if plan.friction is not None:
                    frictions.append(plan.friction)
                if plan.inertial is not None:
                    inertial.append(plan.inertial)
                if getattr(plan, "on_stop", None) is not None:
                    on_stop.append(plan.on_stop)
                if getattr(plan, "delay_steps", None) is not None:
                    delays.append(plan.delay_steps)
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
                if prepare:
                    preparations.append(plan.timing_ms.get("preparation", np.nan))
                rows["qp_ok"].append(plan.qp_ok)
                if progress is not None:
                    progress(k, steps)
                if k == steps:
                    break
                if pushes:
                    for length, active in _push_segments(pushes, t, dt):
                        for body in push_bodies:
                            total = sum((forces[i] for i in active if pushes[i].body == body), np.zeros(3))
                            plant.set_external_force(body, total)
                        for i in active:
                            applied[i] += pushes[i].force_n * length
                        state = plant.step(plan.tau, length)
                else:
                    state = plant.step(plan.tau, dt)
                if prepare:  # the next step's measurement-free part, as a real-time loop does meanwhile
                    controller.prepare((k + 1) * dt)
                if k % 50 == 49:
                    gc.collect(0)
        except KeyboardInterrupt:
            status, message = "interrupted", f"SIGINT at t = {rows['t'][-1] if rows['t'] else 0.0:.2f} s"
        except Exception as e:
            status, message = "failed", f"{type(e).__name__}: {e}".splitlines()[0]
            logger.debug("simulation failed at step %d", len(rows["t"]), exc_info=True)
        finally:
            if gc_was_enabled:
                gc.enable()
    n = min(len(v) for v in rows.values())  # an interrupted step may have logged part of its row
    nq, nv, nu_ = robot.nq, robot.nv, robot.n_u
    m = problem.task.dim

    def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.array(rows[key][:n], dtype=float).reshape((n, *shape))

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
        qp_ok=np.array(rows["qp_ok"][:n], dtype=bool),
    )
    if measured["q"]:
        log.extra["q_measured"] = np.array(measured["q"][:n], dtype=float).reshape(n, nq)
        log.extra["nu_measured"] = np.array(measured["nu"][:n], dtype=float).reshape(n, nv)
    if estimates:
        log.extra["disturbance"] = np.array(estimates[:n], dtype=float).reshape(-1, nv)
    if delays:
        log.extra["delay_steps"] = np.array(delays[:n], dtype=float)
    if on_stop:
        held = on_stop[:n]
        log.extra["on_stop"] = np.array(held, dtype=float).reshape(len(held), robot.n_a)
    if prepare:
        log.extra["preparation_ms"] = np.array(preparations[:n], dtype=float)
    if frictions:
        log.extra["friction"] = np.array(frictions[:n], dtype=float).reshape(-1, 2, len(robot.actuator_names))
        log.extra["friction_joints"] = np.array(robot.actuator_names)
    adaptation = getattr(getattr(controller, "estimator", None), "adaptation", None)
    if inertial and adaptation is not None:
        names = adaptation.parameters.names
        log.extra["inertial"] = np.array(inertial[:n], dtype=float).reshape(-1, len(names))
        log.extra["inertial_names"] = np.array(names)
        log.extra["inertial_units"] = np.array(adaptation.parameters.units)
    block = disturbances.summary(robot.n_a, heading, dt)
    estimator_on = getattr(controller, "estimator", None) is not None
    block["model"] = model_assumptions(robot, disturbances.perturbation, estimator_on, problem.controller_robot)
    block["measurements_lost"] = lost
    block["measurements_bridged"] = bridged
    for entry, impulse in zip(block["pushes"], applied):
        entry["applied_impulse_ns"] = impulse
    return SimulationResult(
        log=log,
        status=status,
        message=message,
        qp_failures=controller.qp_failures,
        plant=getattr(plant, "name", type(plant).__name__),
        disturbances=block,
        overruns=getattr(controller, "overruns", 0),
    )
