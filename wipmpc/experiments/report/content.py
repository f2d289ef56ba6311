"""The report's content, as a list of blocks (heading, paragraph, table, figure).

Tables (tracking, torques, joints), saturation lines and static arm loads; :mod:`.render` turns the
blocks into Markdown and HTML.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from wipmpc.criterion import JOINT_TOLERANCE_RAD
from wipmpc.experiments.report.entry import FIGURES, Entry

if TYPE_CHECKING:
    from wipmpc.experiments.horizon import HorizonStudy


def short_actuator(name: str) -> str:
    """A short actuator label: "right_shoulder_pitch_joint" -> "R shoulder"."""
    words = [w for w in name.split("_") if w not in ("joint", "pitch")]
    side = {"right": "R", "left": "L"}
    if words and words[0] in side:
        return " ".join([side[words[0]], *words[1:]]) if len(words) > 1 else side[words[0]]
    return " ".join(words) or name


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _mm(x: Any) -> str:
    return f"{1e3 * x:.1f}" if _finite(x) else "—"


def status_text(s: dict[str, Any]) -> str:
    """The status of a run for the tables: ok / off-track, or where it fell or failed."""
    if s["status"] in ("ok", "off-track"):
        return s["status"]
    return f"{s['status']} at {s['sim_time_s']:.2f} s"


def _constraint(entry: Entry) -> str:
    return "IS-MPC" if entry.stability_constraint else "no (13)"


def tracking_table(entries: Sequence[Entry]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: status, errors, criterion, joint limits, QP failures, step time."""
    header = [
        "scenario",
        "controller",
        "N",
        "status",
        "RMS after transient [mm]",
        "max after transient [mm]",
        "final [mm]",
        "criterion",
        "met",
        "torque-limit violations",
        "joint limits: largest excursion [rad]",
        "QP failures",
        "step median / p99 [ms]",
    ]
    rows = []
    for e in entries:
        s = e.summary
        err = s["tracking_error_m"]
        jl = s.get("joint_limits", {})
        exc = max(jl.get("max_excursion_rad", [0.0]) or [0.0])
        worst = ""
        if jl.get("joints") and exc > 0:
            worst = f" ({short_actuator(jl['joints'][jl['max_excursion_rad'].index(exc)])})"
        m = s["mpc_ms"]
        rows.append(
            [
                e.name,
                _constraint(e),
                str(s.get("horizon", "")),
                status_text(s),
                _mm(err["rms_after_transient"]),
                _mm(err["max_after_transient"]),
                _mm(err["final"]),
                e.criterion,
                "yes" if e.met else "**no**",
                str(s["torque_limit_violations"]),
                f"{exc:.4f}{worst}",
                str(s["qp_failures"]),
                f"{m['median']:.1f} / {m['p99']:.1f}",
            ]
        )
    return header, rows


def torque_table(entries: Sequence[Entry]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: per actuator, max |τ| / τ_M [N·m] and the share of the run at the limit."""
    actuators = entries[0].summary["torque_nm"]["actuators"] if entries else []
    header = ["scenario", "controller", *[f"{short_actuator(a)}: max / limit [N·m] (at limit)" for a in actuators]]
    rows = []
    for e in entries:
        tq = e.summary["torque_nm"]
        cells = [
            f"{mx:.2f} / {lim:g} ({100 * fr:.1f} %)"
            for mx, lim, fr in zip(tq["max_abs"], tq["limit"], tq["fraction_at_limit"], strict=True)
        ]
        rows.append([e.name, _constraint(e), *cells])
    return header, rows


def joints_table(entries: Sequence[Entry]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: per arm joint, the range reached against the limits (IS-MPC runs)."""
    first = next((e for e in entries if e.summary.get("joint_limits", {}).get("joints")), None)
    if first is None:
        return [], []
    joints = first.summary["joint_limits"]["joints"]
    header = ["scenario", "controller", *[f"{short_actuator(j)}: range [rad] (limits)" for j in joints]]
    rows = []
    for e in entries:
        jl = e.summary.get("joint_limits")
        if not jl or not jl["joints"]:
            continue
        cells = []
        for k in range(len(jl["joints"])):
            lo, hi = jl["lower"][k], jl["upper"][k]
            lim = f"{lo:g}…{hi:g}" if lo is not None and hi is not None else "none"
            cells.append(f"{jl['min'][k]:.3f}…{jl['max'][k]:.3f} ({lim})")
        rows.append([e.name, _constraint(e), *cells])
    return header, rows


def saturation_lines(entries: Sequence[Entry], threshold: float = 0.01) -> list[str]:
    """Sentences on arm actuators at their torque limit while the robot stayed balanced."""
    lines = []
    for e in entries:
        s = e.summary
        if not e.stability_constraint or s["status"] != "ok":
            continue
        tq = s["torque_nm"]
        for name, frac, lim in zip(tq["actuators"][2:], tq["fraction_at_limit"][2:], tq["limit"][2:], strict=True):
            if frac >= threshold:
                lines.append(
                    f"`{e.name}`: the {short_actuator(name)} ({name}) is at its torque limit ±{lim:g} N·m for "
                    f"{100 * frac:.1f} % of the run ({frac * s['sim_time_s']:.2f} s of {s['sim_time_s']:.1f} s), "
                    f"status {s['status']}, RMS error after the transient "
                    f"{_mm(s['tracking_error_m']['rms_after_transient'])} mm."
                )
    return lines


def page_blocks(
    entries: Sequence[Entry],
    command: str,
    wall_s: float | None,
    figures: bool = True,
    studies: Sequence[HorizonStudy] = (),
    static_loads: tuple[list[str], list[float], list[float]] | None = None,
) -> list[tuple[str, Any]]:
    """The report as blocks, to be rendered as Markdown or HTML.

    Blocks are ("h1"/"h2"/"h3", text), ("p", text), ("table", (header, rows)), ("img", (path, alt)),
    ("video", path); without the per-scenario figure sections if not ``figures``.
    """
    n_met = sum(e.met for e in entries)
    blocks: list[tuple[str, Any]] = [
        ("h1", "wipmpc results: IS-MPC on ALTER-EGO"),
        (
            "p",
            f"{len(entries)} runs, {n_met} meet their criterion. Regenerate with `{command}`"
            + (f" ({wall_s:.0f} s wall time)." if wall_s is not None else "."),
        ),
        (
            "p",
            'IS-MPC rows run each scenario as shipped; "no (13)" rows are the ablation, the same run without '
            "the stability constraint (13). Errors are ‖r_d − r‖ after each scenario's transient; a torque is "
            "at its limit when |τ| ≥ τ_M; joint excursions are measured in the plant against the scenario's "
            f"limits (URDF unless overridden), tolerance {JOINT_TOLERANCE_RAD} rad.",
        ),
        ("h2", "Status and tracking"),
        ("table", tracking_table(entries)),
        ("h2", "Torques: max |τ| against the limit τ_M, and share of the run at the limit"),
        ("table", torque_table(entries)),
    ]
    sat = saturation_lines(entries)
    blocks.append(("h2", "Arm actuators at their torque limit (balanced runs)"))
    blocks += [("p", line) for line in sat] or [("p", "No arm actuator reaches its torque limit in a balanced run.")]
    if static_loads:
        names, loads, limits = static_loads
        cells = ", ".join(
            f"{short_actuator(n)} {load:.2f} / {lim:g} N·m" for n, load, lim in zip(names, loads, limits, strict=True)
        )
        blocks.append(
            (
                "p",
                "Largest gravity torque each arm actuator must hold at rest anywhere in its joint range (body "
                f"upright), against its limit: {cells}. Where this is below the limit, the actuator reaches its "
                "limit only through dynamic loads (fast motion).",
            )
        )
    jt = joints_table([e for e in entries if e.stability_constraint])
    if jt[0]:
        blocks += [("h2", "Arm joint ranges (IS-MPC runs)"), ("table", jt)]
    for study in studies:
        from wipmpc.experiments import horizon

        blocks += [
            ("h2", f"Horizon study: `{study.scenario}`"),
            ("p", horizon.caption(study)),
            ("table", horizon.table_rows(study)),
            ("p", horizon.conclusion(study)),
        ]
        if figures:
            blocks.append(("img", (f"horizon-{study.scenario}.png", f"horizon study on {study.scenario}")))
    if not figures:
        return blocks
    by_name: dict[str, list[Entry]] = {}
    for e in entries:
        by_name.setdefault(e.name, []).append(e)
    for name, runs in by_name.items():
        blocks.append(("h2", f"Scenario `{name}`"))
        blocks.append(("p", runs[0].description))
        for e in runs:
            blocks.append(
                (
                    "h3",
                    f"{'IS-MPC' if e.stability_constraint else 'without the stability constraint'}: "
                    f"{status_text(e.summary)}",
                )
            )
            if e.summary.get("message"):
                blocks.append(("p", e.summary["message"]))
            for file, what in FIGURES:
                if e.stability_constraint or file in ("tracking_torques.png", "pitch.png"):
                    blocks.append(("img", (f"{e.folder}/{file}", f"{name}: {what}")))
            blocks.append(("video", f"{e.folder}/animation.mp4"))
    return blocks
