"""``wipmpc report``: every scenario with and without the stability constraint, one page."""

from __future__ import annotations

import math
from pathlib import Path

import click

from wipmpc.errors import ConfigError


@click.command()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("out/report"),
    show_default=True,
    help="Report folder.",
)
@click.option(
    "--duration",
    type=float,
    help="Simulated time per run [s] [default: each scenario's]; "
    "one not longer than a scenario's transient measures from t = 0.",
)
@click.option("--scenario", "scenarios", multiple=True, help="Only this scenario (repeatable) [default: all built-in].")
@click.option("--video", is_flag=True, help="Also write an animation of each IS-MPC run.")
@click.option("--no-ablation", is_flag=True, help="Skip the runs without the stability constraint.")
@click.option(
    "--results-md",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the tables to this Markdown file (e.g. docs/RESULTS.md).",
)
@click.option(
    "--horizon-json",
    "horizon_json",
    multiple=True,
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    help="Include a `wipmpc study horizon` result (its horizon.json; repeatable).",
)
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
def report(
    out: Path,
    duration: float | None,
    scenarios: tuple[str, ...],
    video: bool,
    no_ablation: bool,
    results_md: Path | None,
    horizon_json: tuple[Path, ...],
    quiet: bool,
) -> None:
    """Run the scenarios (and their ablation) and write report.md, report.html and report.json."""
    from wipmpc.experiments.report import run_report

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    from wipmpc.run import check_output_file, prepare_out

    prepare_out(Path(out), "--out")
    if results_md is not None:
        check_output_file(results_md, "--results-md")
    entries = run_report(
        out,
        duration_s=duration,
        scenarios=list(scenarios) or None,
        video=video,
        ablation=not no_ablation,
        results_md=results_md,
        horizon_studies=horizon_json,
        progress=None if quiet else click.echo,
    )
    if not quiet:
        met = sum(e.met for e in entries)
        click.echo(f"{met}/{len(entries)} runs meet their criterion; report in {out}/report.html and report.md")
