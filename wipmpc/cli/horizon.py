"""``wipmpc study horizon``: plain MPC against IS-MPC as the horizon N grows."""

from __future__ import annotations

import math
from pathlib import Path

import click

from wipmpc.errors import ConfigError


@click.command()
@click.argument("scenario")
@click.option(
    "--horizons",
    default="5,10,15,25,50,75,100",
    show_default=True,
    help="Comma-separated horizons N to test.",
)
@click.option("--duration", type=float, help="Simulated time per run [s] [default: the scenario's].")
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), help="Output folder [default: out/horizon-SCENARIO]."
)
@click.option("-q", "--quiet", is_flag=True, help="No progress lines or table.")
def horizon(scenario: str, horizons: str, duration: float | None, out: Path | None, quiet: bool) -> None:
    """Run SCENARIO at each horizon N with and without the stability constraint (13).

    Writes horizon.md (table), horizon.json and horizon.png: whether each run fell, its tracking
    error after the transient and the controller's step time.
    """
    from wipmpc.studies.horizon import markdown_table, parse_horizons, run_horizon_study, write_horizon_study

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    values = parse_horizons(horizons)

    def report(run) -> None:
        if not quiet:
            what = "IS-MPC" if run.stability_constraint else "no stability constraint"
            end = "balanced" if run.status == "ok" else f"{run.status} at {run.time_survived_s:.2f} s"
            click.echo(f"  N = {run.horizon:3d}, {what:24s}: {end}, step median {run.step_ms_median:.1f} ms")

    study = run_horizon_study(scenario, values, duration, progress=report)
    out = out or Path("out") / f"horizon-{study.scenario}"
    write_horizon_study(study, out)
    if not quiet:
        click.echo(markdown_table(study))
        click.echo(f"results in {out}/")
