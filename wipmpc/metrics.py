"""Figures of merit of a run, as written to summary.json."""

from __future__ import annotations

from typing import Any

import numpy as np

from wipmpc.robustness import estimate_summary
from wipmpc.simulation import SimulationResult


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "max": float(np.max(values)),
    }


def summarize(
    result: SimulationResult,
    scenario: str,
    transient_s: float,
    stability_constraint: bool,
    torque_tolerance: float = 1e-6,
) -> dict[str, Any]:
    """The summary of a run: status, tracking error after the transient, torques, step time, disturbances."""
    log = result.log
    err = log.tracking_error
    after = err[log.t >= transient_s] if log.t.size else err
    limit = log.tau_limit
    over = np.abs(log.tau_commanded) > limit + torque_tolerance
    at_limit = np.abs(log.tau) >= limit * (1 - 1e-6)
    # the first step includes one-off set-up work: leave it out of the timing statistics
    timing = log.mpc_ms[1:] if log.mpc_ms.size > 1 else log.mpc_ms
    return {
        "scenario": scenario,
        "status": result.status,
        "fell": result.status == "fell",
        "message": result.message,
        "plant": result.plant,
        "sim_time_s": float(log.t[-1]) if log.t.size else 0.0,
        "transient_s": float(transient_s),
        "tracking_error_m": {
            "rms_after_transient": float(np.sqrt(np.mean(after**2))) if after.size else float("nan"),
            "max_after_transient": float(np.max(after)) if after.size else float("nan"),
            "final": float(err[-1]) if err.size else float("nan"),
        },
        "torque_nm": {
            "actuators": list(log.actuator_names),
            "max_abs": np.max(np.abs(log.tau), axis=0).tolist() if log.t.size else [],
            "limit": limit.tolist(),
            "fraction_at_limit": at_limit.mean(axis=0).tolist() if log.t.size else [],
        },
        "torque_limit_violations": int(np.count_nonzero(over)),
        "mpc_ms": _stats(timing),
        "qp_failures": int(result.qp_failures),
        "stability_constraint": bool(stability_constraint),
        "steps": int(log.t.size),
        "disturbances": result.disturbances,
        "disturbance_estimate": estimate_summary(log),
    }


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
        q_lower, q_upper: Position limits [rad], shape (n_a,).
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
