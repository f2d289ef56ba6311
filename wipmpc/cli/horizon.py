"""``wipmpc study horizon``: plain and pitch-regulated MPC against IS-MPC as the horizon N grows."""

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
    "--pitch-weight",
    type=float,
    default=1.0,  # wipmpc.experiments.horizon.DEFAULT_PITCH_WEIGHT (not imported: keeps the CLI start light)
    show_default=True,
    help="W_pitch of the third column, MPC with pitch regulation and no (13), the same at every N (0: leave it out).",
)
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path), help="Output folder [default: out/horizon-SCENARIO]."
)
@click.option("-q", "--quiet", is_flag=True, help="No progress lines or table.")
def horizon(
    scenario: str, horizons: str, duration: float | None, pitch_weight: float, out: Path | None, quiet: bool
) -> None:
    """Run SCENARIO at each horizon N, with and without the stability constraint (13).

    Three controllers: IS-MPC, MPC without the stability constraint (13), and MPC with pitch
    regulation (W_pitch Σ ‖η^{k+i} − η*‖² in the cost) without (13).

    Writes horizon.md (table), horizon.json and horizon.png: whether each run fell, its tracking
    error after the transient and the controller's step time.
    """
    from wipmpc.experiments.horizon import markdown_table, parse_horizons, run_horizon_study, write_horizon_study

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    if not (math.isfinite(pitch_weight) and pitch_weight >= 0):
        raise ConfigError("--pitch-weight", f"must be ≥ 0, got {pitch_weight}")
    values = parse_horizons(horizons)

    def report(run) -> None:
        if not quiet:
            what = "IS-MPC" if run.stability_constraint else "no stability constraint"
            if run.pitch_weight > 0:
                what = "pitch regulation, no (13)"
            end = "balanced" if run.status == "ok" else f"{run.status} at {run.time_survived_s:.2f} s"
            click.echo(f"  N = {run.horizon:3d}, {what:24s}: {end}, step median {run.step_ms_median:.1f} ms")

    study = run_horizon_study(scenario, values, duration, progress=report, pitch_weight=pitch_weight)
    out = out or Path("out") / f"horizon-{study.scenario}"
    write_horizon_study(study, out)
    if not quiet:
        click.echo(markdown_table(study))
        click.echo(f"results in {out}/")
