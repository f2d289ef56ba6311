"""``wipmpc bench``: controller step time per solver, formulation and horizon, against a baseline."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import click

from wipmpc.errors import ConfigError


def _csv(value: str | None) -> list[str] | None:
    return None if value is None else [v.strip() for v in value.split(",") if v.strip()]


@click.command()
@click.argument("scenario", required=False)
@click.option(
    "--solver", help="Comma-separated QP backends [default: the default solver (daqp) condensed, piqp sparse]."
)
@click.option("--formulation", default="condensed,sparse", show_default=True, help="condensed, sparse or both.")
@click.option("--horizon", default="25", show_default=True, help="Comma-separated horizons N, e.g. 25,50,100.")
@click.option("--steps", type=int, help="Closed-loop steps per case [default: the scenario's duration].")
@click.option("--check-every", type=int, default=10, show_default=True, help="Steps between accuracy checks.")
@click.option("--all-rows", is_flag=True, help="Also time the condensed solvers without constraint generation.")
@click.option("--conditioning", is_flag=True, help="Also report condition numbers per horizon.")
@click.option("--json", "json_file", type=click.Path(dir_okay=False, path_type=Path), help="Save the rows here.")
def bench(
    scenario: str | None,
    solver: str | None,
    formulation: str,
    horizon: str,
    steps: int | None,
    check_every: int,
    all_rows: bool,
    conditioning: bool,
    json_file: Path | None,
) -> None:
    """Time the closed-loop controller step (both paper scenarios unless SCENARIO is given).

    Per solver and horizon: linearization / QP build / solve / total (median, p99, max) and the
    total's ratio to the baseline measured in the same run (the reference path with quadprog on
    the condensed QP, torque limits as general rows); each solver also with the loop calling
    prepare() between steps, as a real-time loop does (its total is then the step's feedback, with
    the preparation and the cycle beside it). BLAS runs on one thread; garbage collection stays out
    of the timed steps.
    """
    from wipmpc.experiments import bench as b
    from wipmpc.solvers.registry import check_solver

    formulations = _csv(formulation) or []
    for f in formulations:
        if f not in ("condensed", "sparse"):
            raise ConfigError("--formulation", f"'{f}' is not one of: condensed, sparse")
    try:
        horizons = [int(h) for h in _csv(horizon) or []]
    except ValueError as e:
        raise ConfigError("--horizon", f"needs whole numbers, got {horizon!r}") from e
    if not horizons or min(horizons) < 1:
        raise ConfigError("--horizon", f"needs horizons ≥ 1, got {horizon!r}")
    if check_every < 1:
        raise ConfigError("--check-every", f"must be ≥ 1, got {check_every}")
    if steps is not None and steps < 2:
        raise ConfigError("--steps", f"must be ≥ 2, got {steps}")
    if not formulations:
        raise ConfigError("--formulation", f"names no formulation: {formulation!r}")
    solvers = _csv(solver)
    for name in solvers or []:
        check_solver(name, "--solver")
    if solvers and formulations == ["sparse"]:
        from wipmpc.solvers import sparse_solvers

        if not set(solvers) & set(sparse_solvers()):
            raise ConfigError(
                "--solver",
                f"{', '.join(solvers)} take dense matrices only; --formulation sparse needs one of: "
                + ", ".join(sparse_solvers()),
            )
    if json_file is not None:  # before the runs: a path that cannot be written would lose them
        from wipmpc.run import check_output_file

        check_output_file(json_file, "--json")
    scenarios = [scenario] if scenario else ["navigation-sine", "helix"]
    cases = b.default_cases(scenarios, solvers, formulations, horizons, all_rows=all_rows)
    rows = b.run_bench(
        cases,
        steps=steps,
        check_every=check_every,
        progress=lambda c: click.echo(
            f"  {c.scenario} N={c.horizon} {c.formulation} {c.solver}"
            + (" (baseline)" if c.baseline else "")
            + ("" if c.lazy_rows else " (all rows)"),
            err=True,
        ),
    )
    click.echo(b.format_table(rows))
    cond_rows = None
    if conditioning:
        cond_rows = [r for s in scenarios for r in b.conditioning(s, horizons)]
        click.echo("")
        click.echo(b.format_conditioning(cond_rows))
    m = b.machine()
    click.echo(f"\nmachine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, load average {m['load_average']}")
    if json_file is not None:
        b.save_json(rows, json_file, "wipmpc " + " ".join(shlex.quote(a) for a in sys.argv[1:]), cond_rows)
        click.echo(f"rows saved to {json_file}")
