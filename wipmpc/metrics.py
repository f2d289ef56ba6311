"""Figures of merit of a run, as written to summary.json."""

from __future__ import annotations

from typing import Any

import numpy as np

from wipmpc.simulation import SimulationResult


def _stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "max": float(np.max(values)),
    }


def summarize(result: SimulationResult, scenario: str, transient_s: float, stability_constraint: bool,
              torque_tolerance: float = 1e-6) -> dict[str, Any]:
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
    }
