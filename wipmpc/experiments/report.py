"""The results report: every built-in scenario with IS-MPC and without the stability constraint.

For each scenario the report runs the scenario as shipped (IS-MPC, N from the file) and its
ablation (the same run without the stability constraint (13)), writes each run's outputs (see
:func:`wipmpc.outputs.write_outputs`) into a folder of its own, and gathers them into one Markdown
and one HTML page: a status/tracking table with the acceptance criterion of each scenario, a
torque table (max |τ| against τ_M and the share of the run at the limit, per actuator), the joint
limits reached, step times, and the figures.

The page is built once as a list of blocks (heading, paragraph, table, figure) and rendered twice,
so the Markdown and the HTML always say the same.
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wipmpc.criterion import JOINT_TOLERANCE_RAD
from wipmpc.summary import jsonable

if TYPE_CHECKING:
    from wipmpc.experiments.horizon import HorizonStudy

FIGURES = (
    ("tracking_torques.png", "tracking error and torques (Fig. 5/7 layout)"),
    ("strobe.png", "stroboscopic view (Fig. 4/6 layout)"),
    ("pitch.png", "pitch φ with φ*, and η_u with its target (13)"),
    ("joints.png", "arm joints with their limits"),
)


@dataclass(frozen=True)
class Entry:
    """One run of the report.

    Attributes:
        name: Scenario name.
        description: The scenario's description.
        task_kind: "navigation" or "hand_position".
        reference_type: The reference's type name.
        summary: Its summary.json content.
        folder: Its output folder, relative to the report folder.
        criterion: What it must show: the scenario's criterion (:mod:`wipmpc.criterion`) for an
            IS-MPC run, "falls" for an ablation.
    """

    name: str
    description: str
    task_kind: str
    reference_type: str
    summary: dict[str, Any]
    folder: str
    criterion: str

    @property
    def stability_constraint(self) -> bool:
        """Whether the run had the stability constraint (13)."""
        return bool(self.summary["stability_constraint"])

    @property
    def met(self) -> bool:
        """Whether it meets its criterion: status ok for IS-MPC (the run's verdict), fell for an ablation."""
        return self.summary["status"] == ("ok" if self.stability_constraint else "fell")


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def run_report(
    out: Path,
    duration_s: float | None = None,
    scenarios: Sequence[str] | None = None,
    video: bool = False,
    ablation: bool = True,
    results_md: Path | None = None,
    horizon_studies: Sequence[Path] = (),
    progress: Callable[[str], None] | None = None,
) -> list[Entry]:
    """Runs the scenarios (and their ablations) and writes report.md, report.html, report.json.

    Args:
        out: Report folder; each run writes into a sub-folder.
        duration_s: Simulated time per run [s] (default: each scenario's); one not longer than a
            scenario's transient measures its tracking error from t = 0.
        scenarios: Scenario names or files (default: every built-in scenario).
        video: Also write animation.mp4 for the IS-MPC runs.
        ablation: Also run each scenario without the stability constraint.
        results_md: Also write the tables, with the command that regenerates them, to this file.
        horizon_studies: horizon.json files of ``wipmpc study horizon`` runs to include (their
            table, conclusion and figure).
        progress: Called with a line of text after each run.

    Returns:
        The runs, IS-MPC then ablation for each scenario.
    """
    from wipmpc.run import run_scenario
    from wipmpc.scenarios.schema import builtin_scenarios, load_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(scenarios) if scenarios else builtin_scenarios()
    studies = [load_horizon_study(Path(p), out) for p in horizon_studies]  # fail early on a bad file
    entries: list[Entry] = []
    started = time.perf_counter()
    for name in names:
        scenario = load_scenario(name)
        for stable in (True, False) if ablation else (True,):
            folder = scenario.name if stable else f"{scenario.name}-no-stability"
            with warnings.catch_warnings():
                if not stable:  # a falling robot overflows the linearization on its way down
                    warnings.simplefilter("ignore", RuntimeWarning)
                run = run_scenario(
                    scenario,
                    out=out / folder,
                    stability_constraint=None if stable else False,
                    duration=duration_s,
                    video=video and stable,
                    # a preview shorter than the transient measures from t = 0 (summary: transient_s)
                    transient=0.0 if duration_s and duration_s <= scenario.simulation.transient else None,
                )
            summary = run.summary.to_dict()
            entry = Entry(
                name=scenario.name,
                description=scenario.description,
                task_kind=scenario.task.type,
                reference_type=scenario.reference.type,
                summary=summary,
                folder=folder,
                criterion=scenario.acceptance().describe() if stable else "falls",
            )
            entries.append(entry)
            if progress is not None:
                progress(f"{folder}: {_status(summary)}, {'meets' if entry.met else 'MISSES'} {entry.criterion}")
    command = command_line(duration_s, scenarios, video, ablation, out, results_md, horizon_studies)
    write_report(entries, out, command, wall_s=time.perf_counter() - started, studies=studies)
    if results_md is not None:
        write_results_md(entries, Path(results_md), command, studies=studies)
    return entries


def load_horizon_study(path: Path, out: Path) -> HorizonStudy:
    """Reads a horizon.json and copies its horizon.png (if any) into the report folder."""
    import shutil

    from wipmpc.errors import ConfigError
    from wipmpc.experiments.horizon import study_from_json

    try:
        study = study_from_json(json.loads(Path(path).read_text()))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(str(path), f"not a horizon study file ({type(e).__name__}: {e})") from e
    png = Path(path).with_name("horizon.png")
    if png.is_file():
        shutil.copyfile(png, out / f"horizon-{study.scenario}.png")
    return study


def command_line(
    duration_s: float | None,
    scenarios: Sequence[str] | None,
    video: bool,
    ablation: bool,
    out: Path,
    results_md: Path | None,
    horizon_studies: Sequence[Path] = (),
) -> str:
    """The ``wipmpc report`` command that regenerates a report."""
    parts = ["wipmpc report", f"--out {out}"]
    if duration_s is not None:
        parts.append(f"--duration {duration_s:g}")
    for name in scenarios or ():
        parts.append(f"--scenario {name}")
    if video:
        parts.append("--video")
    if not ablation:
        parts.append("--no-ablation")
    if results_md is not None:
        parts.append(f"--results-md {results_md}")
    for path in horizon_studies:
        parts.append(f"--horizon-json {path}")
    return " ".join(parts)


# --------------------------------------------------------------------------------------------
# Content
# --------------------------------------------------------------------------------------------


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


def _status(s: dict[str, Any]) -> str:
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
                _status(s),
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


def arm_static_loads(robot_name: str = "alter_ego") -> tuple[list[str], list[float], list[float]]:
    """(arm actuator names, largest static gravity torques, torque limits) of a robot [N·m]."""
    from wipmpc.robot.description import load_robot

    robot = load_robot(robot_name)
    return list(robot.actuated_names), static_gravity_torque(robot), robot.tau_limit[2:].tolist()


def static_gravity_torque(robot, samples: int = 41) -> list[float]:
    """Largest gravity torque each arm joint must hold at rest anywhere in its joint range [N·m].

    Gravity on the links beyond each joint, over a grid of arm postures (body upright, φ = 0):
    an arm actuator whose limit is above this value reaches its limit only through dynamic loads.
    """
    import itertools

    import numpy as np
    import pinocchio as pin

    grids = [np.linspace(lo, hi, samples) for lo, hi in zip(robot.q_a_lower, robot.q_a_upper, strict=True)]
    data = robot.model.createData()
    worst = np.zeros(robot.n_a)
    # the arms are independent chains: sweep joints pairwise (shoulder, elbow) per arm
    pairs: list[tuple[int, ...]] = [(j, j + 1) for j in range(0, robot.n_a - 1, 2)] or [(0,)]
    for pair in pairs:
        for values in itertools.product(*(grids[j] for j in pair)):
            q = np.zeros(robot.nq)
            q[[4 + j for j in pair]] = values
            g = pin.computeGeneralizedGravity(robot.model, data, robot.pin_configuration(q))
            worst[list(pair)] = np.maximum(worst[list(pair)], np.abs(g[robot.idx_v_a][list(pair)]))
    return worst.tolist()


def _blocks(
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
                    f"{_status(e.summary)}",
                )
            )
            if e.summary.get("message"):
                blocks.append(("p", e.summary["message"]))
            for file, what in FIGURES:
                if e.stability_constraint or file in ("tracking_torques.png", "pitch.png"):
                    blocks.append(("img", (f"{e.folder}/{file}", f"{name}: {what}")))
            blocks.append(("video", f"{e.folder}/animation.mp4"))
    return blocks


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_markdown(blocks: list[tuple[str, Any]], root: Path) -> str:
    """Markdown, figures referenced by relative path (missing files are left out)."""
    out: list[str] = []
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            out += ["#" * int(kind[1]) + " " + value, ""]
        elif kind == "p":
            out += [value, ""]
        elif kind == "table":
            header, rows = value
            out.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            out.append("|" + "|".join("---" for _ in header) + "|")
            out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            out.append("")
        elif kind == "img":
            path, alt = value
            if (root / path).is_file():
                out += [f"![{alt}]({path})", ""]
        elif kind == "video" and (root / value).is_file():
            out += [f"Animation: [{value}]({value})", ""]
    return "\n".join(out)


def _inline_md(text: str) -> str:
    """Escapes text for HTML and renders `code` and **bold**."""
    parts = html.escape(text).split("`")
    for i in range(1, len(parts), 2):
        parts[i] = f"<code>{parts[i]}</code>"
    joined = "".join(parts)
    bold = joined.split("**")
    for i in range(1, len(bold), 2):
        bold[i] = f"<strong>{bold[i]}</strong>"
    return "".join(bold)


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1250px; color: #222; line-height: 1.4; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }
th { background: #eee; } td:first-child, td:nth-child(2) { text-align: left; white-space: nowrap; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
figure { margin: 0.5em 0 1.2em 0; } figcaption { font-size: 0.85em; color: #555; }
code { background: #f3f3f3; padding: 0 0.2em; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.8em; }
"""


def render_html(blocks: list[tuple[str, Any]], root: Path, title: str = "wipmpc results") -> str:
    """A self-contained HTML page: figures embedded as data URIs, videos linked (relative)."""
    body: list[str] = []
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_md(value)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(value)}</p>")
        elif kind == "table":
            header, rows = value
            body.append("<table><thead><tr>" + "".join(f"<th>{_inline_md(h)}</th>" for h in header) + "</tr></thead>")
            body.append("<tbody>")
            body += ["<tr>" + "".join(f"<td>{_inline_md(c)}</td>" for c in row) + "</tr>" for row in rows]
            body.append("</tbody></table>")
        elif kind == "img":
            path, alt = value
            file = root / path
            if file.is_file():
                data = base64.b64encode(file.read_bytes()).decode("ascii")
                body.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'
                    f"<figcaption>{html.escape(alt)} ({html.escape(path)})</figcaption></figure>"
                )
        elif kind == "video" and (root / value).is_file():
            src = html.escape(value)
            body.append(
                f'<p><video controls preload="metadata" width="960" src="{src}"></video><br>'
                f'Animation: <a href="{src}">{src}</a></p>'
            )
    return (
        f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{html.escape(title)}</title>\n'
        f"<style>{_CSS}</style>\n</head>\n<body>\n" + "\n".join(body) + "\n</body>\n</html>\n"
    )


def write_report(
    entries: Sequence[Entry], out: Path, command: str, wall_s: float | None = None, studies: Sequence[HorizonStudy] = ()
) -> list[Path]:
    """Writes report.md, report.html and report.json into ``out``."""
    out = Path(out)
    blocks = _blocks(entries, command, wall_s, studies=studies, static_loads=arm_static_loads())
    md, page, js = out / "report.md", out / "report.html", out / "report.json"
    md.write_text(render_markdown(blocks, out))
    page.write_text(render_html(blocks, out))
    data = {
        "command": command,
        "runs": [
            {
                "scenario": e.name,
                "folder": e.folder,
                "criterion": e.criterion,
                "met": e.met,
                "summary": e.summary,
            }
            for e in entries
        ],
    }
    js.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
    return [md, page, js]


def write_results_md(entries: Sequence[Entry], path: Path, command: str, studies: Sequence[HorizonStudy] = ()) -> Path:
    """The report's tables (no figures), with the command that regenerates them."""
    blocks: list[tuple[str, Any]] = [
        ("h1", "Results"),
        (
            "p",
            f"Generated by `{command}` (simulated on the reduced-model plant, δ = 0.02 s). The full report "
            "with every figure is report.html / report.md in the --out folder. Step times depend on the "
            "machine and its load.",
        ),
    ]
    if studies:
        from wipmpc.experiments.horizon import DEFAULT_HORIZONS, DEFAULT_PITCH_WEIGHT

        def cmd(st: HorizonStudy) -> str:
            opts = "" if st.horizons == DEFAULT_HORIZONS else f" --horizons {','.join(map(str, st.horizons))}"
            if st.pitch_weight != DEFAULT_PITCH_WEIGHT:
                opts += f" --pitch-weight {st.pitch_weight:g}"
            return f"`wipmpc study horizon {st.scenario}{opts}`"

        names = ", ".join(cmd(st) for st in studies)
        blocks.append(("p", f"The horizon study files (horizon.json) come from {names} (default --out)."))
    blocks.append(("p", "What the numbers mean, and what they do not show: docs/SCENARIOS.md, section Findings."))
    blocks += _blocks(entries, command, None, figures=False, studies=studies, static_loads=arm_static_loads())[2:]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_markdown(blocks, path.parent))
    return path
