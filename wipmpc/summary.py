"""The summary of a run (``summary.json``) as typed dataclasses.

:class:`Summary` holds what :func:`wipmpc.run.run_scenario` measured; :meth:`Summary.to_dict`
is exactly the content of ``summary.json``, with every non-finite number written as ``null`` (the
file is strict JSON: JavaScript's ``JSON.parse`` reads it).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wipmpc.criterion import Verdict

#: What a run can end as, with the exit status of ``wipmpc run``.
EXIT_STATUS = {"ok": 0, "failed": 1, "off-track": 3, "fell": 4, "interrupted": 130}


@dataclass(frozen=True)
class TrackingError:
    """Task error ‖r − r_d‖ [m]: RMS and max after the transient, and at the last step."""

    rms_after_transient: float
    max_after_transient: float
    final: float


@dataclass(frozen=True)
class TorqueStats:
    """Torques per actuator [N·m] and the step-to-step alternation of the wheel torques.

    Attributes:
        actuators: Names, in τ order.
        max_abs: Largest |τ| applied.
        limit: τ_M.
        fraction_at_limit: Share of the steps at the limit.
        alternating_share: Share of the steps at which a wheel's commanded torque alternates
            (:func:`wipmpc.chatter.alternating_share`).
    """

    actuators: list[str]
    max_abs: list[float]
    limit: list[float]
    fraction_at_limit: list[float]
    alternating_share: float


@dataclass(frozen=True)
class StepTimes:
    """Wall time of the controller steps [ms] (the first, set-up step left out)."""

    median: float
    p99: float
    max: float

    @staticmethod
    def of(values: np.ndarray) -> StepTimes:
        """The statistics of ``values`` (NaN when empty)."""
        if values.size == 0:
            return StepTimes(math.nan, math.nan, math.nan)
        return StepTimes(float(np.median(values)), float(np.percentile(values, 99)), float(np.max(values)))


@dataclass(frozen=True)
class Summary:
    """What a run showed.

    Attributes:
        scenario: Scenario name.
        status: "ok" (criterion met), "off-track" (balanced, criterion not met), "fell",
            "failed" (an error stopped it) or "interrupted" (SIGINT/SIGTERM).
        message: Why it is not ok, in one line ("" when ok).
        plant: The plant's name.
        sim_time_s: Simulated time reached [s].
        transient_s: Start of the tracking metrics [s].
        tracking_error_m: Task error.
        torque_nm: Torques.
        torque_limit_violations: Steps × actuators whose commanded torque exceeded τ_M.
        mpc_ms: Controller step times (with ``preparation_ms``: the steps' feedback, state to torque).
        preparation_ms: When the loop called the controller's ``prepare()`` between steps
            (``[simulation] prepare``): its times, else None.
        qp_failures: QPs that failed (each fell back on the shifted previous plan, projected onto
            the stability row (13)).
        overruns: Steps over their time budget (``[mpc] step_budget_ms``; see :mod:`wipmpc.ismpc.budget`).
        stability_constraint: Whether eq. (13) was in the QP.
        steps: Control steps logged.
        disturbances: Pushes, mismatch, sensing (see :mod:`wipmpc.disturbances`).
        solver: QP backend.
        horizon: N.
        formulation: "condensed" or "sparse".
        simulation_wall_s: Wall time of the closed loop [s].
        joint_limits: How the arm joints kept to their limits (see
            :func:`wipmpc.metrics.joint_limit_summary`).
        criterion: The acceptance criterion and its verdict.
        disturbance_estimate: The controller's final estimate ŵ of the generalized disturbance
            force and what it amounts to (:func:`wipmpc.robustness.estimate_summary`), or None
            without the estimator.
        stage_dt_s: δ_p, the length of a prediction stage [s] (``[mpc] stage_dt``): the plan
            previews N δ_p.
        state_aware_model: Whether the torque rows (15) and the pitch model (9) were linearized in
            the state too (``[mpc] torque_configuration``, ``pitch_coupling``; on by default when
            the controller's model has joint friction, the torque rows also on a task that moves
            the arms), and the posture margin μ (``[mpc] posture_margin``, 0: off).
        latency_steps: The measurement latency the controller was told and compensated
            (``[mpc] latency_steps``, ``--latency``; :mod:`wipmpc.ismpc.latency`) [control steps].
        static_load: For an arm task that stayed up but missed its criterion: ℓ, the least static load
            of its path on the plant (:func:`wipmpc.experiments.feasibility.path_load`); ℓ ≥ 1: no
            posture holds the path's worst point within the torque limits. None otherwise.
        joint_stops: ``enabled``: whether the controller took the arm joints' limits as stops that
            carry load (``[mpc] joint_stops``); ``held_s``: per joint it held on a stop, for how long [s].
        out_of_reach: For an arm task that stayed up but missed its criterion and whose path leaves
            the arm's reach: the first such point's time ``t_s``, its ``target_m`` and how far the
            closest posture found stays from it (``reach_error_m``); None otherwise.
        way_load: With ``static_load``: ℓ_way, the least largest load of a quasi-static way from the
            start posture onto the path (:func:`wipmpc.experiments.feasibility.way_load`); ℓ_way ≥ 1:
            the arm can get onto the path only with a swing. None otherwise.
        wheel_lift: On the reduced plant (no roll): how close the motion came to lifting a wheel,
            ``max_ratio`` and ``first_lift_s`` (:func:`wipmpc.metrics.wheel_lift`); a ratio past 1
            fails the criterion. None on MuJoCo, which simulates the roll.
        extra: Blocks added by extensions (written at the top level of summary.json).
    """

    scenario: str
    status: str
    message: str
    plant: str
    sim_time_s: float
    transient_s: float
    tracking_error_m: TrackingError
    torque_nm: TorqueStats
    torque_limit_violations: int
    mpc_ms: StepTimes
    qp_failures: int
    overruns: int
    stability_constraint: bool
    steps: int
    disturbances: dict[str, Any]
    solver: str
    horizon: int
    formulation: str
    simulation_wall_s: float
    joint_limits: dict[str, Any]
    criterion: Verdict
    disturbance_estimate: dict[str, Any] | None = None
    latency_steps: int = 0
    stage_dt_s: float = 0.0
    state_aware_model: dict[str, bool | float] = field(default_factory=dict)
    joint_stops: dict[str, Any] | None = None
    static_load: float | None = None
    out_of_reach: dict[str, Any] | None = None
    way_load: float | None = None
    wheel_lift: dict[str, Any] | None = None
    preparation_ms: StepTimes | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fell(self) -> bool:
        """Whether the robot fell."""
        return self.status == "fell"

    @property
    def exit_status(self) -> int:
        """The exit status of ``wipmpc run`` for this run (0 ok, 3 off-track, 4 fell, 1 failed)."""
        if self.status == "interrupted":
            return 143 if "SIGTERM" in self.message else 130
        return EXIT_STATUS[self.status]

    def to_dict(self) -> dict[str, Any]:
        """The content of summary.json (non-finite numbers as None)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        out["fell"] = self.fell
        out.update(self.extra)
        return jsonable(out)

    def to_json(self) -> str:
        """summary.json's text (strict JSON)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def jsonable(value: Any) -> Any:
    """``value`` with dataclasses, tuples and NumPy values turned into JSON types, NaN/inf into None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value
