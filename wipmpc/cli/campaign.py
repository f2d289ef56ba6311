"""``wipmpc campaign FILE.toml``: a seeded randomized set of runs, in parallel, resumable."""

from __future__ import annotations

import math
from pathlib import Path

import click

from wipmpc.cli.choices import plant_choice
from wipmpc.errors import ConfigError


@click.command()
@click.argument("campaign_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="Results folder [default: out/campaign-NAME]; runs already there are skipped.",
)
@click.option(
    "--cluster", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786) instead of local processes."
)
@click.option("--workers", type=int, help="Local worker processes [default: CPU count].")
@click.option("--runs", type=int, help="Override the number of runs (run i keeps its parameters).")
@click.option("--plant", type=plant_choice(), help="Override the campaign's plant.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or table.")
def campaign(
    campaign_file: Path,
    out: Path | None,
    cluster: str | None,
    workers: int | None,
    runs: int | None,
    plant: str | None,
    quiet: bool,
) -> None:
    """Run the randomized robustness campaign of CAMPAIGN_FILE and write its table."""
    import dataclasses

    from wipmpc.experiments.campaign import format_table, load_campaign, run_campaign

    if workers is not None and workers < 1:
        raise ConfigError("--workers", f"must be ≥ 1, got {workers}")
    if runs is not None and runs < 1:
        raise ConfigError("--runs", f"must be ≥ 1, got {runs}")
    spec = load_campaign(campaign_file)
    if runs is not None:
        spec = dataclasses.replace(spec, runs=runs)
    if plant is not None and plant != spec.plant:
        from wipmpc.experiments.campaign import fingerprint

        spec = dataclasses.replace(spec, plant=plant)
        spec = dataclasses.replace(spec, fingerprint=fingerprint(spec))
    out = out or Path("out") / f"campaign-{spec.name}"
    result = run_campaign(spec, out, cluster=cluster, workers=workers, progress=not quiet)
    if not quiet:
        click.echo(format_table(result.aggregate))
        click.echo(
            f"  ran {len(result.executed)}, kept {len(result.skipped)} done before; "
            f"results in {out}/ (results.csv, summary.json, results.md)"
        )
    rate = result.aggregate["success_rate"]
    if rate is None or math.isnan(rate):
        raise SystemExit(1)


@click.command()
@click.argument("a", type=click.Path(file_okay=False, path_type=Path))
@click.argument("b", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--json", "json_file", type=click.Path(dir_okay=False, path_type=Path), help="Also save the comparison here."
)
def compare(a: Path, b: Path, json_file: Path | None) -> None:
    """Compare two campaigns' results folders A and B run by run (the same draws).

    Prints the runs both pass, only one passes, neither passes, per scenario, and the runs whose
    verdicts differ. With B the oracle of A (the same campaign with controller_model = "plant"),
    "fail/ok" are the failures A's model error makes and "fail/fail" the ones it does not.
    """
    from wipmpc.experiments.campaign.compare import compare_campaigns, format_comparison
    from wipmpc.experiments.files import write_json_atomic

    result = compare_campaigns(a, b)
    click.echo(format_comparison(result))
    if json_file is not None:
        try:
            write_json_atomic(json_file, result.to_dict())
        except OSError as e:
            raise ConfigError("--json", f"cannot write '{json_file}' ({e.strerror or type(e).__name__})") from e
