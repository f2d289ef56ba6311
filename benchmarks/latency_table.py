"""Known latency: scenario x plant x delay x noise x estimator Q, without and with ``--latency`` (docs/ROBUSTNESS.md).

Each run: the scenario's duration (10 s), RMS tracking error after its transient (5 s), status.
The delay is the simulator's (``--delay d``, whole control steps); "known" runs tell the
controller the same d (``latency_steps = d``). Q is the estimator's process noise
(``[estimator] process_noise``; 0.01 is the default). Prints a Markdown table; ``--json`` keeps
the rows.

    .venv/bin/python benchmarks/latency_table.py                       # everything (~15 min)
    .venv/bin/python benchmarks/latency_table.py --plants reduced --scenarios navigation-sine
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path

from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario


def run_one(scenario_name: str, plant: str, delay: int, noise: float, q: float, known: bool) -> dict:
    """One closed-loop run; returns status, RMS after the transient and the step times."""
    scenario = load_scenario(scenario_name)
    scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, process_noise=q))
    noise_option = None
    if noise:
        from wipmpc.disturbances import SensorNoise

        noise_option = SensorNoise(scale=noise)
    s = run_scenario(
        scenario, plant=plant, delay_steps=delay, noise=noise_option, latency_steps=delay if known else None
    ).summary.to_dict()
    return {
        "status": s["status"],
        "rms_m": s["tracking_error_m"]["rms_after_transient"],
        "step_median_ms": s["mpc_ms"]["median"],
    }


def cell(row: dict) -> str:
    """'12.3' [mm], or the status when the run did not end ok."""
    if row["status"] in ("fell", "failed"):
        return row["status"]
    rms = row["rms_m"]
    return "n/a" if rms is None else f"{1e3 * rms:.1f}"


def main() -> None:
    """Runs the grid and prints the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="navigation-sine,helix,hand-circle")
    p.add_argument("--plants", default="reduced,mujoco")
    p.add_argument("--delays", default="1,2")
    p.add_argument("--noises", default="0,1")
    p.add_argument("--process-noise", default="0.01,1", help="estimator Q values")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    rows = []
    grid = itertools.product(
        args.plants.split(","),
        args.scenarios.split(","),
        [float(v) for v in args.process_noise.split(",")],
        [float(v) for v in args.noises.split(",")],
        [int(v) for v in args.delays.split(",")],
    )
    for plant, scenario, q, noise, delay in grid:
        row = {"plant": plant, "scenario": scenario, "Q": q, "noise": noise, "delay": delay}
        for known in (False, True):
            start = time.perf_counter()
            row["known" if known else "unknown"] = run_one(scenario, plant, delay, noise, q, known)
            row["wall_s"] = time.perf_counter() - start
        rows.append(row)
        print(
            f"{plant:8s} {scenario:16s} Q={q:<5g} noise={noise:g} delay={delay}: "
            f"{cell(row['unknown'])} -> {cell(row['known'])}",
            flush=True,
        )
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))
    print()
    print("| plant | scenario | Q | noise | delay | not told | **told (`--latency d`)** |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['plant']} | {r['scenario']} | {r['Q']:g} | {r['noise']:g} | {r['delay']} | "
            f"{cell(r['unknown'])} | **{cell(r['known'])}** |"
        )


if __name__ == "__main__":
    main()
