"""Joint friction the model does not know: scenario x plant x wheel friction x estimator (docs/ROBUSTNESS.md).

Each run: the scenario's duration (10 s), RMS tracking error after its transient (5 s), status, and
the largest wheel torque. The plant adds a viscous damping b [N·m·s/rad] and a Coulomb friction
τ_c [N·m] on each wheel and a tenth of both on each arm joint (``--joint-friction``); the
controller's model has none. Estimator modes: ``off`` (``--no-estimator``), ``w`` (the default
constant generalized disturbance) and ``w+f`` (``--friction-estimate``: also a damping and a
Coulomb correction per actuated joint). Prints a Markdown table; ``--json`` keeps the rows.

    .venv/bin/python benchmarks/friction_table.py                  # everything (~10 min on 2 cores)
    .venv/bin/python benchmarks/friction_table.py --plants reduced --scenarios navigation-sine
"""

from __future__ import annotations

import argparse
import itertools
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from wipmpc.run import run_scenario

MODES = {"off": {"estimator": False}, "w": {}, "w+f": {"friction_estimate": True}}


def run_one(scenario: str, plant: str, damping: float, coulomb: float, mode: str) -> dict:
    """One closed-loop run; returns status, RMS after the transient and the peak wheel torque."""
    friction = {"wheel_damping": damping, "wheel_friction": coulomb, "arm_damping": damping / 10}
    s = run_scenario(scenario, plant=plant, arm_friction=coulomb / 10, **friction, **MODES[mode]).summary.to_dict()
    return {
        "scenario": scenario,
        "plant": plant,
        "damping": damping,
        "coulomb": coulomb,
        "mode": mode,
        "status": s["status"],
        "sim_time_s": s["sim_time_s"],
        "rms_m": s["tracking_error_m"]["rms_after_transient"],
        "wheel_torque_max_nm": max(s["torque_nm"]["max_abs"][:2]),
        "wheel_at_limit": max(s["torque_nm"]["fraction_at_limit"][:2]),
    }


def cell(row: dict) -> str:
    """'12.3' [mm], or the status (and when) when the run did not end ok."""
    if row["status"] == "fell":
        return f"fell {row['sim_time_s']:.1f} s"
    rms = row["rms_m"]
    text = "n/a" if rms is None else f"{1e3 * rms:.1f}"
    return text if row["status"] == "ok" else f"{text} ({row['status']})"


def main() -> None:
    """Runs the grid and prints the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="navigation-sine,helix,hand-circle")
    p.add_argument("--plants", default="reduced,mujoco")
    p.add_argument("--levels", default="0,0;0.5,0.25;1,0.5;2,1", help="wheel DAMPING,COULOMB pairs, ';'-separated")
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path)
    a = p.parse_args()
    levels = [tuple(float(v) for v in pair.split(",")) for pair in a.levels.split(";")]
    grid = list(itertools.product(a.scenarios.split(","), a.plants.split(","), levels, a.modes.split(",")))
    with ProcessPoolExecutor(a.workers) as pool:
        futures = [pool.submit(run_one, s, pl, b, tc, m) for s, pl, (b, tc), m in grid]
        rows = [f.result() for f in futures]
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    modes = a.modes.split(",")
    print("| scenario | plant | wheel b [N·m·s/rad] / τ_c [N·m] | " + " | ".join(modes) + " | peak wheel τ (w+f) |")
    print("|---|---|---|" + "---|" * (len(modes) + 1))
    for (s, pl, (b, tc)), group in itertools.groupby(
        rows, key=lambda r: (r["scenario"], r["plant"], (r["damping"], r["coulomb"]))
    ):
        by_mode = {r["mode"]: r for r in group}
        last = by_mode.get("w+f") or next(iter(by_mode.values()))
        peak = f"{last['wheel_torque_max_nm']:.1f} N·m ({100 * last['wheel_at_limit']:.0f} % at limit)"
        print(f"| {s} | {pl} | {b:g} / {tc:g} | " + " | ".join(cell(by_mode[m]) for m in modes) + f" | {peak} |")


if __name__ == "__main__":
    main()
