"""``wipmpc study``: families of runs that measure one claim.

``study horizon SCENARIO``: IS-MPC against MPC without the stability constraint, over the horizon N.
``study push SCENARIO``: the largest push survived, forward and backward, by bisection.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from wipmpc.cli.choices import plant_choice
from wipmpc.cli.horizon import horizon


@click.group()
def study() -> None:
    """Studies: families of runs that measure one claim (horizon, push)."""


study.add_command(horizon)


@study.command("push")
@click.argument("scenario")
@click.option("--plant", type=plant_choice(), default="reduced", show_default=True)
@click.option("--duration-s", type=float, default=0.1, show_default=True, help="Push duration [s].")
@click.option("--at", "at_s", type=float, default=3.0, show_default=True, help="Push start [s].")
@click.option("--body", default="body", show_default=True, help="Frame or link pushed, hand label, or body (root).")
@click.option("--settle-s", type=float, default=3.0, show_default=True, help="Simulated time after the push [s].")
@click.option(
    "--tolerance", "tolerance_ns", type=float, default=0.1, show_default=True, help="Final bracket width [N·s]."
)
@click.option("--directions", default="forward,backward", show_default=True, help="Comma-separated directions.")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder [default: out/study-push-SCENARIO-PLANT].",
)
def push(
    scenario: str,
    plant: str,
    duration_s: float,
    at_s: float,
    body: str,
    settle_s: float,
    tolerance_ns: float,
    directions: str,
    out: Path | None,
) -> None:
    """Largest push impulse SCENARIO survives in each direction (one process per direction)."""
    from wipmpc.experiments.files import write_json_atomic, write_text_atomic
    from wipmpc.experiments.push import PushStudy, format_markdown, largest_push, study_scenario
    from wipmpc.pool import process_pool
    from wipmpc.problem import build_problem
    from wipmpc.run import prepare_out
    from wipmpc.scenarios.schema import load_scenario

    problem = build_problem(load_scenario(scenario))  # bad names fail here, in one line
    problem.robot.frame_id(problem.robot.point_frame(body), "--body")
    if plant == "mujoco":
        from wipmpc.simulation import make_plant

        make_plant(problem, "mujoco").close()
    studies = [
        PushStudy(scenario, plant, d.strip(), at_s, duration_s, body, settle_s, tolerance_ns)
        for d in directions.split(",")
    ]
    build_problem(study_scenario(studies[0], studies[0].first_force_n))  # ranges (run length), before the pool
    out = prepare_out(out or Path("out") / f"study-push-{problem.scenario.name}-{plant}", "--out")
    with process_pool(len(studies)) as pool, _forwarded_signals(pool) as received:
        limits = list(pool.map(largest_push, studies))
    data = {
        "scenario": problem.scenario.name,
        "plant": plant,
        "body": body,
        "at_s": at_s,
        "duration_s": duration_s,
        "settle_s": settle_s,
        "tolerance_ns": tolerance_ns,
        "results": [lim.as_dict() for lim in limits],
    }
    write_json_atomic(out / "push_study.json", data)
    text = format_markdown(limits)
    write_text_atomic(out / "push_study.md", text)
    click.echo(text + f"\nresults in {out}/ (push_study.json, push_study.md)")
    if received or any(lim.interrupted for lim in limits):
        click.echo(f"wipmpc: interrupted: the brackets reached so far are in {out}/", err=True)
        raise SystemExit(143 if signal.SIGTERM in received else 130)


@contextlib.contextmanager
def _forwarded_signals(pool: Any) -> Iterator[list[int]]:
    """SIGINT/SIGTERM to this process reach the pool's workers once, as SIGINT, instead of ending it.

    Each worker's run then ends as interrupted and its search returns the bracket reached
    (:func:`wipmpc.experiments.push.largest_push`), so the study writes what it has.
    """
    received: list[int] = []

    def handler(signum: int, frame: object) -> None:
        first = not received
        received.append(signum)
        if first:
            for process in multiprocessing.active_children():  # the pool's workers (public API)
                with contextlib.suppress(OSError):
                    os.kill(process.pid, signal.SIGINT)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
