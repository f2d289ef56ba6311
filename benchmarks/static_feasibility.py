"""The least static load ℓ of each hand-task run of a campaign (wipmpc/experiments/feasibility.py).

For every run of a hand task (helix, hand-circle, ...) of a campaign's results.csv, the plant of
that run (its mass and inertia scales, CoM offset and payload) and the reference sampled over
``--period`` seconds from t = 0: ℓ = max over the samples of the least-loaded posture's largest
|g_j| / τ_M,j. ℓ > 1: some point of the path cannot be held at rest within the torque limits by
any posture, whatever the controller does.

    .venv/bin/python benchmarks/static_feasibility.py out/campaign [--failed] [--period 3] [--step 0.15]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from wipmpc.experiments.feasibility import least_loads
from wipmpc.problem import build_problem
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.scenarios.schema import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", type=Path, help="A campaign's output folder (its results.csv).")
    parser.add_argument("--failed", action="store_true", help="Only the runs that did not succeed.")
    parser.add_argument("--period", type=float, default=None, help="Seconds of reference [default: one turn].")
    parser.add_argument("--step", type=float, default=0.15, help="Sampling of the reference [s].")
    args = parser.parse_args()
    rows = list(csv.DictReader((args.campaign / "results.csv").open()))
    problems = {}
    print(f"{'run':>4} {'scenario':12} {'mass':>5} {'payload':>9} {'status':9} {'rms mm':>7} {'ℓ':>5}  joint, where")
    for r in rows:
        if args.failed and r["success"] == "True":
            continue
        name = r["scenario"]
        if name not in problems:
            problems[name] = build_problem(load_scenario(name))
        problem = problems[name]
        if problem.task.dim != 3:
            continue
        period = args.period or float(getattr(problem.reference, "period", 3.0))
        t = np.arange(0.0, period, args.step)
        targets, _ = problem.reference.evaluate(t)
        com = tuple(float(r[f"com_offset_{a}_m"]) for a in "xyz")
        payload = float(r["payload_kg"] or 0.0)
        run = json.loads((args.campaign / "runs" / f"run-{int(r['index']):05d}.json").read_text())
        frame = run["disturbances"]["payload"]["frame"]
        plant = perturb_robot(
            problem.robot,
            ModelPerturbation(
                mass_scale=float(r["mass_scale"]),
                inertia_scale=float(r["inertia_scale"]),
                com_offset=com,
                payload_mass=payload,
                payload_frame=frame,
            ),
        )
        loads = least_loads(plant, problem.task, targets)
        worst = max(range(len(loads)), key=lambda i: loads[i].load)
        w = loads[worst]
        print(
            f"{r['index']:>4} {name:12} {float(r['mass_scale']):5.2f} {payload:6.1f} kg {r['status']:9} "
            f"{1000 * float(r['tracking_rms_m'] or 'nan'):7.1f} {w.load:5.2f}  "
            f"{w.joint}, r_d z = {targets[worst][2]:.2f} m",
            flush=True,
        )


if __name__ == "__main__":
    main()
