"""The horizon study: how long a horizon plain MPC needs to keep balance, against IS-MPC.

The paper's claim (Sect. I): without an explicit stability constraint an MPC needs a long
prediction horizon to generate stable behaviours, "either by regulating to zero the body pitch
angle [...] or by tracking a pre-computed pitch trajectory", while IS-MPC, with the stability
constraint (13), is stable with a short one. For each horizon N the scenario runs three times, all
else equal (the scenario's weights, δ, duration):

- IS-MPC, with (13);
- the same MPC without (13): its cost has no term in the pitch at all, so no horizon can help;
- the MPC with pitch regulation and no (13), the baseline the claim is about: the cost gets
  W_pitch Σ_{i=1..N} ‖η^{k+i} − η*‖² (:mod:`wipmpc.ismpc.pitch_cost`), the same W_pitch at every N.

Each run reports whether it fell, the tracking error after the transient and the step time.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from wipmpc.errors import ConfigError
from wipmpc.summary import jsonable

DEFAULT_HORIZONS: tuple[int, ...] = (5, 10, 15, 25, 50, 75, 100)
#: W_pitch of the pitch-regulated baseline: unit weight on φ − φ* [rad] and v_φ [rad/s], as the
#: paper weighs the arm positions and velocities of L_a in the navigation task (W_p = W_v = I,
#: Sect. V-A): the pitch regulated like one more joint, not tuned to the study.
DEFAULT_PITCH_WEIGHT = 1.0
#: A balanced run whose RMS tracking error after the transient exceeds this has lost the task [m].
TASK_LOST_M = 0.1


@dataclass(frozen=True)
class HorizonRun:
    """One closed-loop run of the study.

    Attributes:
        horizon: N.
        stability_constraint: Whether the stability constraint (13) was in the QP.
        status: "ok", "off-track" (balanced, the scenario's criterion not met), "fell" or "failed".
        message: Why the run ended early, if it did.
        time_survived_s: Simulated time before the end of the run or the fall [s].
        rms_error_m: RMS tracking error after the transient [m] (NaN if it fell before).
        max_error_m: Maximum tracking error after the transient [m].
        final_error_m: Tracking error at the last sample [m].
        step_ms_median: Median controller step time [ms].
        step_ms_p99: 99th percentile of the step time [ms].
        qp_failures: QPs that failed (each fell back on the shifted previous solution).
        pitch_weight: W_pitch of the pitch-regulation cost (0: none, the paper's cost).
    """

    horizon: int
    stability_constraint: bool
    status: str
    message: str
    time_survived_s: float
    rms_error_m: float
    max_error_m: float
    final_error_m: float
    step_ms_median: float
    step_ms_p99: float
    qp_failures: int
    pitch_weight: float = 0.0

    @property
    def fell(self) -> bool:
        """True when the robot fell (|φ| passed the scenario's threshold)."""
        return self.status == "fell"

    @property
    def balanced(self) -> bool:
        """Whether the robot stayed up to the end (ok or off-track)."""
        return self.status in ("ok", "off-track")


@dataclass(frozen=True)
class HorizonStudy:
    """All runs of a study on one scenario.

    Attributes:
        scenario: The scenario's name.
        duration_s: Simulated time of each run [s].
        transient_s: Start of the tracking-error window [s].
        dt: δ, the control interval [s].
        horizons: The N tested, increasing.
        runs: One run per (N, controller).
        pitch_weight: W_pitch of the pitch-regulated baseline runs (0: the study has none).
    """

    scenario: str
    duration_s: float
    transient_s: float
    dt: float
    horizons: tuple[int, ...]
    runs: tuple[HorizonRun, ...] = field(default_factory=tuple)
    pitch_weight: float = 0.0
    stage_dt: float | None = None  # δ_p of a prediction stage [s]; None: δ

    def preview_s(self, horizon: int) -> float:
        """T_c = N δ_p [s]."""
        return horizon * (self.dt if self.stage_dt is None else self.stage_dt)

    @property
    def has_pitch_baseline(self) -> bool:
        """Whether the study ran the pitch-regulated baseline (W_pitch > 0, no (13))."""
        return self.pitch_weight > 0

    def run(self, horizon: int, stability_constraint: bool, pitch: bool = False) -> HorizonRun:
        """The run at N = ``horizon`` with or without the constraint (``pitch``: the pitch-regulated one)."""
        for r in self.runs:
            same = r.horizon == horizon and r.stability_constraint == stability_constraint
            if same and (r.pitch_weight > 0) == pitch:
                return r
        what = ", pitch regulation" if pitch else ""
        raise KeyError(f"no run at N = {horizon}, stability constraint {stability_constraint}{what}")

    def balanced_from(self, stability_constraint: bool, pitch: bool = False) -> int | None:
        """Smallest tested N from which no run (at that N or any larger one) fell, or None."""
        return self._from(stability_constraint, pitch, lambda r: r.balanced)

    def tracks_from(self, stability_constraint: bool, lost_m: float = TASK_LOST_M, pitch: bool = False) -> int | None:
        """Smallest tested N from which every run stays balanced with RMS error ≤ ``lost_m``, or None."""
        return self._from(
            stability_constraint,
            pitch,
            lambda r: r.balanced and math.isfinite(r.rms_error_m) and r.rms_error_m <= lost_m,
        )

    def _from(self, stability_constraint: bool, pitch: bool, good: Callable[[HorizonRun], bool]) -> int | None:
        result = None
        for n in reversed(self.horizons):
            if not good(self.run(n, stability_constraint, pitch)):
                break
            result = n
        return result


def parse_horizons(text: str) -> tuple[int, ...]:
    """Parses "5,10,25" into increasing distinct horizons ≥ 1.

    Raises:
        ConfigError: On anything else.
    """
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError as e:
        raise ConfigError("--horizons", f"must be comma-separated whole numbers, got {text!r}") from e
    if not values or values[0] < 1:
        raise ConfigError("--horizons", f"needs horizons ≥ 1, got {text!r}")
    return tuple(values)


def run_horizon_study(
    scenario_name: str,
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    duration_s: float | None = None,
    progress: Callable[[HorizonRun], None] | None = None,
    pitch_weight: float = DEFAULT_PITCH_WEIGHT,
) -> HorizonStudy:
    """Runs the scenario at each horizon: IS-MPC, no (13), and pitch regulation without (13).

    Args:
        scenario_name: A built-in scenario name or a scenario file.
        horizons: The N to test.
        duration_s: Simulated time per run [s] (default: the scenario's).
        progress: Called with each finished run.
        pitch_weight: W_pitch of the pitch-regulated baseline, the same at every N (0: leave the
            baseline out). IS-MPC and the plain MPC run the paper's cost (W_pitch = 0).

    Returns:
        The study, runs ordered by N, then IS-MPC, no (13), pitch regulation.

    The paper's claim is about the preview T_c = N δ: the study runs on the paper's grid δ_p = δ
    whatever the scenario's ``[mpc] stage_dt`` (the shipped files set 0.036 s), so that N and T_c
    mean what they mean in the paper.
    """
    from wipmpc.problem import build_problem
    from wipmpc.run import run_scenario
    from wipmpc.scenarios.schema import load_scenario

    base = load_scenario(scenario_name)
    base = base.with_overrides(mpc={"stage_dt": base.mpc.dt})  # the paper's grid (docstring)
    if not (math.isfinite(pitch_weight) and pitch_weight >= 0):
        raise ConfigError("--pitch-weight", f"must be ≥ 0, got {pitch_weight}")
    duration = None if duration_s is None else float(duration_s)
    # a run no longer than the transient is measured from t = 0 (as the report does), not judged on no sample:
    # a balanced run read as "task lost" and the conclusion stood on it
    transient = 0.0 if duration is not None and duration <= base.simulation.transient else None
    if transient is not None:
        base = base.with_overrides(simulation={"transient": transient})
    variants = [(True, 0.0), (False, 0.0)]  # the paper's cost
    if pitch_weight > 0:
        variants.append((False, float(pitch_weight)))
    horizons = tuple(sorted({int(n) for n in horizons}))
    if not horizons or horizons[0] < 1:
        raise ConfigError("horizons", f"needs horizons ≥ 1, got {list(horizons)}")
    for n in horizons:  # every range check (the QP's memory at N) before the first run
        scenario = base.with_overrides(
            mpc={"horizon": n}, simulation={} if duration is None else {"duration": duration}
        )
        scenario.origins["mpc.horizon"] = "--horizons"
        build_problem(scenario)
    runs: list[HorizonRun] = []
    for n in horizons:
        for stable, w_pitch in variants:
            with warnings.catch_warnings():
                if not stable:  # a falling robot overflows the linearization on its way down
                    warnings.simplefilter("ignore", RuntimeWarning)
                s = run_scenario(
                    base, horizon=n, stability_constraint=stable, W_pitch=w_pitch, duration=duration
                ).summary
            e = s.tracking_error_m
            run = HorizonRun(
                horizon=n,
                stability_constraint=stable,
                status=s.status,
                message=s.message,
                time_survived_s=s.sim_time_s,
                rms_error_m=e.rms_after_transient,
                max_error_m=e.max_after_transient,
                final_error_m=e.final,
                step_ms_median=s.mpc_ms.median,
                step_ms_p99=s.mpc_ms.p99,
                qp_failures=s.qp_failures,
                pitch_weight=w_pitch,
            )
            runs.append(run)
            if progress is not None:
                progress(run)
    scenario = base.with_overrides(simulation={} if duration is None else {"duration": duration})
    return HorizonStudy(
        scenario=base.name,
        duration_s=scenario.simulation.duration,
        transient_s=scenario.simulation.transient,
        dt=scenario.mpc.dt,
        stage_dt=scenario.mpc.stage_dt,
        horizons=horizons,
        runs=tuple(runs),
        pitch_weight=float(pitch_weight),
    )


def _mm(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{1e3 * x:.1f}"


def _outcome(r: HorizonRun) -> str:
    if r.balanced:
        lost = not (math.isfinite(r.rms_error_m) and r.rms_error_m <= TASK_LOST_M)
        return "balanced, **task lost**" if lost else "balanced"
    if r.status == "fell":
        return f"**fell** at {r.time_survived_s:.2f} s"
    return f"failed at {r.time_survived_s:.2f} s"


def conclusion(study: HorizonStudy) -> str:
    """One sentence on the paper's claim, from the table."""
    plain = study.balanced_from(False)
    ismpc = study.balanced_from(True)
    tested = f"N ∈ {{{', '.join(str(n) for n in study.horizons)}}}"
    if plain is None:
        plain_txt = f"plain MPC (no stability constraint) fell at every horizon tested ({tested})"
    else:
        plain_txt = (
            f"plain MPC (no stability constraint) stops falling at N = {plain} "
            f"(T_c = {study.preview_s(plain):.2f} s) and stays balanced at every longer horizon tested"
        )
    if ismpc is None:
        is_txt = "IS-MPC fell at the longest horizon tested"
    else:
        is_txt = f"IS-MPC keeps balance from N = {ismpc} (T_c = {study.preview_s(ismpc):.2f} s)"
        tracks = study.tracks_from(True)
        if tracks is None:
            is_txt += f" but loses the task (RMS error > {1e3 * TASK_LOST_M:g} mm) at the longest horizon tested"
        elif tracks != ismpc:
            is_txt += (
                f" and tracks the task from N = {tracks} (T_c = {study.preview_s(tracks):.2f} s); "
                "at shorter horizons it "
                f"stays balanced but loses the task (RMS error > {1e3 * TASK_LOST_M:g} mm)"
            )
    text = f"On {study.scenario}, {plain_txt}; {is_txt}."
    if study.has_pitch_baseline:
        text += " " + _pitch_conclusion(study)
    return text


def _pitch_conclusion(study: HorizonStudy) -> str:
    w = f"W_pitch = {study.pitch_weight:g}"
    balanced = study.balanced_from(False, pitch=True)
    if balanced is None:
        return f"MPC with pitch regulation ({w}) and no stability constraint fell at the longest horizon tested."
    shorter = [n for n in study.horizons if n < balanced]
    fell = f"; it fell at N = {shorter[-1]}" if shorter else ""
    text = (
        f"MPC with pitch regulation ({w}) and no stability constraint stops falling at N = {balanced} "
        f"(T_c = {study.preview_s(balanced):.2f} s{fell})"
    )
    tracks = study.tracks_from(False, pitch=True)
    if tracks is None:
        text += f" but loses the task (RMS error > {1e3 * TASK_LOST_M:g} mm) at the longest horizon tested"
    elif tracks != balanced:
        text += f" and tracks the task from N = {tracks} (T_c = {study.preview_s(tracks):.2f} s)"
    return text + "."


def table_rows(study: HorizonStudy) -> tuple[list[str], list[list[str]]]:
    """The study as a table: header and one row per N."""
    header = [
        "N",
        "T_c [s]",
        "IS-MPC",
        "RMS [mm]",
        "max [mm]",
        "step median / p99 [ms]",
        "no stability constraint",
        "RMS [mm]",
        "max [mm]",
        "step median / p99 [ms]",
    ]
    if study.has_pitch_baseline:
        header += [
            f"pitch regulation (W_pitch = {study.pitch_weight:g}), no (13)",
            "RMS [mm]",
            "max [mm]",
            "step median / p99 [ms]",
        ]
    rows = []
    for n in study.horizons:
        runs = [study.run(n, True), study.run(n, False)]
        if study.has_pitch_baseline:
            runs.append(study.run(n, False, pitch=True))
        row = [str(n), f"{study.preview_s(n):.2f}"]
        for r in runs:
            step = f"{r.step_ms_median:.1f} / {r.step_ms_p99:.1f}"
            row += [_outcome(r), _mm(r.rms_error_m), _mm(r.max_error_m), step]
        rows.append(row)
    return header, rows


def caption(study: HorizonStudy) -> str:
    """What the table's runs are."""
    text = (
        f"Horizon study on `{study.scenario}`: {study.duration_s:g} s per run, δ = {study.dt:g} s, "
        f"prediction stages of δ_p = {study.preview_s(1):g} s (T_c = N δ_p), "
        f'tracking error after {study.transient_s:g} s ("task lost": RMS above {1e3 * TASK_LOST_M:g} mm); '
        "every other setting as in the scenario file."
    )
    if study.has_pitch_baseline:
        text += (
            " The pitch-regulation baseline adds W_pitch Σ_{i=1..N} ‖η^{k+i} − η*‖² (η = (φ, v_φ), "
            f"η* = (φ*, 0)) to the cost, W_pitch = {study.pitch_weight:g} at every N, and has no (13)."
        )
    return text


def markdown_table(study: HorizonStudy) -> str:
    """The study as a Markdown table, one row per N, with its caption and conclusion."""
    header, rows = table_rows(study)
    lines = [caption(study), "", "| " + " | ".join(header) + " |", "|" + "|".join("---:" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    lines += ["", conclusion(study), ""]
    return "\n".join(lines)


def study_from_json(data: dict[str, Any]) -> HorizonStudy:
    """Reads back what :func:`study_to_json` wrote."""
    names = {f.name for f in dataclasses.fields(HorizonRun)}

    def number(v: Any) -> Any:
        return math.nan if v is None else v

    runs = tuple(HorizonRun(**{k: number(v) for k, v in r.items() if k in names}) for r in data["runs"])
    return HorizonStudy(
        scenario=data["scenario"],
        duration_s=data["duration_s"],
        transient_s=data["transient_s"],
        dt=data["dt"],
        horizons=tuple(data["horizons"]),
        runs=runs,
        pitch_weight=float(data.get("pitch_weight") or 0.0),
    )


def study_to_json(study: HorizonStudy) -> dict[str, Any]:
    """The study as plain data (NaN written as null)."""

    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    data = asdict(study)
    data["runs"] = [{k: clean(v) for k, v in {**asdict(r), "fell": r.fell}.items()} for r in study.runs]
    data["balanced_from"] = {"ismpc": study.balanced_from(True), "no_stability_constraint": study.balanced_from(False)}
    if study.has_pitch_baseline:
        data["balanced_from"]["pitch_regulation"] = study.balanced_from(False, pitch=True)
    data["conclusion"] = conclusion(study)
    return data


def write_horizon_study(study: HorizonStudy, out: Path) -> list[Path]:
    """Writes horizon.md, horizon.json and horizon.png into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "horizon.md"
    md.write_text(f"# Horizon study: {study.scenario}\n\n![horizon study](horizon.png)\n\n{markdown_table(study)}")
    js = out / "horizon.json"
    js.write_text(json.dumps(jsonable(study_to_json(study)), indent=2, allow_nan=False) + "\n")
    from wipmpc.experiments.horizon_plot import plot_horizon_study

    return [md, js, plot_horizon_study(study, out / "horizon.png")]
