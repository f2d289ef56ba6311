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

import json
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from wipmpc.experiments.report.content import short_actuator, status_text
from wipmpc.experiments.report.entry import FIGURES, Entry
from wipmpc.experiments.report.render import write_report, write_results_md

if TYPE_CHECKING:
    from wipmpc.experiments.horizon import HorizonStudy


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
    interrupted = False
    for name in names:
        if interrupted:
            break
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
                progress(f"{folder}: {status_text(summary)}, {'meets' if entry.met else 'MISSES'} {entry.criterion}")
            if summary["status"] == "interrupted":  # Ctrl-C inside a run: the report of what ran, then stop
                interrupted = True
                break
    command = command_line(duration_s, scenarios, video, ablation, out, results_md, horizon_studies)
    write_report(entries, out, command, wall_s=time.perf_counter() - started, studies=studies)
    if results_md is not None and not interrupted:  # the results table of a whole report only
        write_results_md(entries, Path(results_md), command, studies=studies)
    if interrupted:
        raise KeyboardInterrupt  # the command line's exit 130, the report so far written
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


__all__ = [
    "FIGURES",
    "Entry",
    "command_line",
    "load_horizon_study",
    "run_report",
    "short_actuator",
    "write_report",
    "write_results_md",
]
