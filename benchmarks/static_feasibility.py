"""The least static load ℓ of each hand-task run of a campaign (wipmpc/experiments/feasibility.py).

For every run of a hand task (helix, hand-circle, ...) of a campaign's results.csv: run i's
scenario as the campaign ran it (its plant, mismatch and payload, drawn again from the campaign
file) and ℓ = :func:`~wipmpc.experiments.feasibility.path_load`, the least-loaded posture's largest
|g_j| / τ_M,j at the worst point of one period of the reference. ℓ > 1: some point of the path
cannot be held at rest within the torque limits by any posture, whatever the controller does.
A campaign records the same ℓ for its failed arm-task runs (``static_load``); this also gives it
for the successes.

    .venv/bin/python benchmarks/static_feasibility.py out/campaign [--failed] [--step 0.15]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from wipmpc.experiments.campaign import load_campaign, sample_run
from wipmpc.experiments.campaign.execute import _scenario_of
from wipmpc.experiments.feasibility import path_load
from wipmpc.problem import build_problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", type=Path, help="A campaign's output folder (its results.csv).")
    parser.add_argument("--failed", action="store_true", help="Only the runs that did not succeed.")
    parser.add_argument("--step", type=float, default=0.15, help="Sampling of the reference [s].")
    parser.add_argument("--file", type=Path, default=None, help="The campaign file [default: its recorded source].")
    args = parser.parse_args()
    source = args.file or Path(json.loads((args.campaign / "campaign.json").read_text())["source"])
    campaign = load_campaign(source)
    rows = list(csv.DictReader((args.campaign / "results.csv").open()))
    print(f"{'run':>4} {'scenario':12} {'mass':>5} {'payload':>9} {'status':9} {'rms mm':>7} {'ℓ':>5}")
    for r in rows:
        if args.failed and r["success"] == "True":
            continue
        problem = build_problem(_scenario_of(sample_run(campaign, int(r["index"]))))
        load = path_load(problem, args.step)
        if load is None:  # a ground task
            continue
        print(
            f"{r['index']:>4} {r['scenario']:12} {float(r['mass_scale']):5.2f} {float(r['payload_kg'] or 0):6.1f} kg "
            f"{r['status']:9} {1000 * float(r['tracking_rms_m'] or 'nan'):7.1f} {load.load:5.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
