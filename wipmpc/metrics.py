"""Figures of merit of a run and the :class:`~wipmpc.summary.Summary` that gathers them."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from wipmpc.chatter import alternating_share
from wipmpc.criterion import judge
from wipmpc.log import SimulationLog
from wipmpc.summary import StepTimes, Summary, TorqueStats, TrackingError

if TYPE_CHECKING:
    from wipmpc.problem import Problem
    from wipmpc.robot.description import Robot
    from wipmpc.simulation import SimulationResult
from wipmpc.robustness import estimate_summary


def tracking_error(log: SimulationLog, transient_s: float) -> TrackingError:
    """RMS and max of ‖r − r_d‖ after the transient, and its last value [m] (NaN when none)."""
    err = log.tracking_error
    after = err[log.t >= transient_s] if log.t.size else err
    return TrackingError(
        rms_after_transient=float(np.sqrt(np.mean(after**2))) if after.size else math.nan,
        max_after_transient=float(np.max(after)) if after.size else math.nan,
        final=float(err[-1]) if err.size else math.nan,
    )


def torque_stats(log: SimulationLog) -> TorqueStats:
    """Largest |τ|, share of the steps at the limit and wheel-torque alternation, per actuator."""
    limit = log.tau_limit
    at_limit = np.abs(log.tau) >= limit * (1 - 1e-6)
    return TorqueStats(
        actuators=list(log.actuator_names),
        max_abs=np.max(np.abs(log.tau), axis=0).tolist() if log.t.size else [],
        limit=limit.tolist(),
        fraction_at_limit=at_limit.mean(axis=0).tolist() if log.t.size else [],
        alternating_share=alternating_share(log.tau_commanded),
    )


GRAVITY = 9.81  # [m/s²]


def wheel_lift(robot: Robot, log: SimulationLog) -> dict[str, Any]:
    """How close the run came to lifting a wheel: the roll the reduced model (1)-(2) does not have.

    The planar model keeps both wheels on the ground whatever the motion; a real robot tips over the
    outer wheel when the roll moment of its CoM's lateral acceleration outweighs its weight's. With
    the ground forces N_r, N_l at y = ∓a under the axle, the CoM at height h and lateral offset y_c
    in the heading frame, and its acceleration (a_lat, a_z) (central differences of Pinocchio's CoM
    along the log), quasi-static roll balance gives N_l − N_r = m ((g + a_z) y_c − a_lat h) / a, so
    a wheel's load reaches zero at the ratio |(g + a_z) y_c − a_lat h| / ((g + a_z) a) = 1.

    Returns:
        ``max_ratio`` (0 for fewer than three samples) and ``first_lift_s``, the first time it
        passed 1 (None if never).
    """
    import pinocchio as pin

    n = log.t.size
    if n < 3:
        return {"max_ratio": 0.0, "first_lift_s": None}
    data = robot.model.createData()
    buf = robot.q_pin_reference.copy()
    com = np.array([pin.centerOfMass(robot.model, data, robot.pin_configuration(q, buf)) for q in log.q])
    acc = np.gradient(np.gradient(com, log.t, axis=0), log.t, axis=0)
    theta = log.q[:, 2]
    lateral = np.column_stack([-np.sin(theta), np.cos(theta)])  # the heading frame's y in world
    y_c = np.einsum("ij,ij->i", com[:, :2] - log.q[:, :2], lateral)
    a_lat = np.einsum("ij,ij->i", acc[:, :2], lateral)
    g = np.maximum(GRAVITY + acc[:, 2], 1e-6 * GRAVITY)
    ratio = np.abs(g * y_c - a_lat * com[:, 2]) / (g * robot.a)
    ratio[[0, -1]] = ratio[[1, -2]]  # one-sided differences at the ends
    lifted = np.flatnonzero(ratio > 1.0)
    return {"max_ratio": float(ratio.max()), "first_lift_s": float(log.t[lifted[0]]) if lifted.size else None}


def summarize(result: SimulationResult, problem: Problem, wall_s: float = math.nan) -> Summary:
    """The summary of a run, its status judged against the scenario's criterion.

    A run that ended balanced ("ok" from the simulation) is ``ok`` when the criterion is met and
    ``off-track`` otherwise; falls, failures and interruptions keep their status.

    Args:
        result: The closed loop's log and how it ended.
        problem: What ran (scenario, robot, controller configuration).
        wall_s: Wall time of the closed loop [s].
    """
    scenario, log = problem.scenario, result.log
    transient = scenario.simulation.transient
    from wipmpc.problem import measured_limits

    error = tracking_error(log, transient)
    # commanded torques of eq. (17), before the saturation: a violation is the QP's, not the plant's
    violations = int(np.count_nonzero(np.abs(log.tau_commanded) > log.tau_limit + 1e-6))
    limits = measured_limits(problem.robot, problem.scenario)
    joints = joint_limit_summary(
        log,
        list(problem.robot.actuated_names),
        limits.q_a_lower,
        limits.q_a_upper,
        limits.v_a_max,
        enforced=problem.config.state_limits is not None,
    )
    excursion = max(joints["max_excursion_rad"], default=0.0)
    verdict = judge(
        scenario.acceptance(), error.rms_after_transient, error.final, excursion, violations, violated_limits(joints)
    )
    status, message = result.status, result.message
    lift = None
    if result.plant == "reduced":  # no roll in the model: say when the motion would have lifted a wheel
        from wipmpc.robot.perturb import perturb_robot

        lift = wheel_lift(perturb_robot(problem.robot, scenario.disturbances.perturbation), log)
        if lift["first_lift_s"] is not None:  # first: past it the run is not the robot's
            why = (
                f"a wheel would lift at t = {lift['first_lift_s']:.2f} s (roll ratio {lift['max_ratio']:.2f} > 1: "
                "the lateral acceleration's roll moment outweighs the weight's; the reduced plant has no roll, "
                "--plant mujoco has)"
            )
            verdict = dataclasses.replace(verdict, met=False, why=why + ("" if verdict.met else f"; {verdict.why}"))
    if status != "ok":  # a run that did not end balanced meets no criterion
        verdict = dataclasses.replace(verdict, met=False, why=f"{status}: {message}")
    elif not verdict.met:
        status, message = "off-track", f"criterion {scenario.acceptance().describe()} not met: {verdict.why}"
    timing = log.mpc_ms[1:] if log.mpc_ms.size > 1 else log.mpc_ms  # the first step includes set-up work
    prepared = log.extra.get("preparation_ms")
    preparation = None if prepared is None else StepTimes.of(prepared[np.isfinite(prepared)])
    return Summary(
        scenario=scenario.name,
        status=status,
        message=message,
        plant=result.plant,
        sim_time_s=float(log.t[-1]) if log.t.size else 0.0,
        transient_s=float(transient),
        tracking_error_m=error,
        torque_nm=torque_stats(log),
        torque_limit_violations=violations,
        mpc_ms=StepTimes.of(timing),
        preparation_ms=preparation,
        qp_failures=int(result.qp_failures),
        overruns=int(result.overruns),
        stability_constraint=bool(scenario.mpc.stability_constraint),
        steps=int(log.t.size),
        disturbances=result.disturbances,
        solver=scenario.mpc.solver,
        horizon=scenario.mpc.horizon,
        formulation=scenario.mpc.formulation,
        simulation_wall_s=float(wall_s),
        joint_limits=joints,
        wheel_lift=lift,
        criterion=verdict,
        disturbance_estimate=estimate_summary(log),
        latency_steps=int(scenario.mpc.latency_steps),
        stage_dt_s=float(problem.config.delta_p),
        state_aware_model={
            "torque_rows": problem.config.torque_configuration,
            "pitch_model": problem.config.pitch_coupling,
            "posture_margin": problem.config.posture_margin,
        },
        joint_stops=stop_summary(log, problem),
    )


def stop_summary(log, problem) -> dict[str, Any]:
    """Whether the controller took the arm limits as stops (``[mpc] joint_stops``), and how long it held each joint.

    ``held_s``: per arm joint held at least one step, the time it spent held there, on its lower or upper
    stop [s] (:mod:`wipmpc.ismpc.joint_stops`).
    """
    out: dict[str, Any] = {"enabled": bool(problem.config.joint_stops), "held_s": {}}
    held = log.extra.get("on_stop")
    if held is not None and len(held):
        seconds = np.count_nonzero(np.asarray(held), axis=0) * float(problem.config.dt)
        names = list(log.actuator_names[2:])
        out["held_s"] = {names[j]: float(seconds[j]) for j in np.flatnonzero(seconds)}
    return out


def violated_limits(joints: dict) -> list[str]:
    """Each joint of ``joints["violations"]`` (:func:`joint_limit_summary`) with what it passed, for a verdict."""
    out = []
    for name in joints["violations"]:
        j = joints["joints"].index(name)
        parts = []
        if joints["max_excursion_rad"][j] > joints["tolerance_rad"]:
            parts.append(f"{joints['max_excursion_rad'][j]:.3g} rad past its position limit")
        if joints["max_speed_excursion_rad_s"][j] > joints["tolerance_rad_s"]:
            parts.append(f"{joints['max_speed_excursion_rad_s'][j]:.3g} rad/s past its speed limit")
        out.append(f"{name} " + " and ".join(parts))
    tolerance = f"(tolerance {joints['tolerance_rad']:g} rad, {joints['tolerance_rad_s']:g} rad/s)"
    return out[:-1] + [f"{out[-1]} {tolerance}"] if out else out


def joint_limit_summary(
    log,
    names: list[str],
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_max: np.ndarray,
    enforced: bool,
    tolerance_rad: float = 0.01,
    tolerance_rad_s: float = 0.05,
) -> dict[str, Any]:
    """How the arm joints kept to their position and speed limits in the plant.

    Args:
        log: The run's :class:`~wipmpc.log.SimulationLog`.
        names: Arm joint names, in q_a order.
        q_lower: Lower position limits [rad], shape (n_a,).
        q_upper: Upper position limits [rad], shape (n_a,).
        v_max: Speed limits [rad/s], shape (n_a,).
        enforced: Whether the controller had the soft state limits on.
        tolerance_rad: Excursion beyond a position limit that still counts as holding [rad].
        tolerance_rad_s: Excursion beyond a speed limit that still counts as holding [rad/s].

    Returns:
        Per joint: the limits, the range reached, the largest excursion beyond the limits;
        ``violations``: joints whose excursion passed the tolerance.
    """
    q_a = np.asarray(log.q, dtype=float)[:, 4:]
    v_a = np.asarray(log.nu, dtype=float)[:, 3:]
    n = q_a.shape[0]
    lower, upper, vmax = (np.asarray(a, dtype=float) for a in (q_lower, q_upper, v_max))
    if n:
        q_exc = np.maximum(np.maximum(lower - q_a.min(axis=0), q_a.max(axis=0) - upper), 0.0)
        v_peak = np.abs(v_a).max(axis=0)
    else:
        q_exc = v_peak = np.zeros(len(names))
    v_exc = np.maximum(v_peak - vmax, 0.0)
    violations = [
        name
        for j, name in enumerate(names)
        if q_exc[j] > tolerance_rad or (np.isfinite(vmax[j]) and v_exc[j] > tolerance_rad_s)
    ]

    def finite(values: np.ndarray) -> list[float | None]:
        return [float(v) if np.isfinite(v) else None for v in values]

    return {
        "enforced": bool(enforced),
        "joints": list(names),
        "lower": finite(lower),
        "upper": finite(upper),
        "min": q_a.min(axis=0).tolist() if n else [],
        "max": q_a.max(axis=0).tolist() if n else [],
        "max_excursion_rad": q_exc.tolist(),
        "speed_limit": finite(vmax),
        "max_abs_speed": v_peak.tolist(),
        "max_speed_excursion_rad_s": v_exc.tolist(),
        "tolerance_rad": float(tolerance_rad),
        "tolerance_rad_s": float(tolerance_rad_s),
        "violations": violations,
    }
