"""Scenario x model mismatch x plant, the estimator without and with the inertial adaptation (docs/ROBUSTNESS.md).

Each run: the scenario's duration (10 s), RMS tracking error after its transient (5 s). The bound
is the nominal run's figure (estimator on, no adaptation, same plant) + 5 mm. Prints a Markdown
table; ``--json`` keeps the rows (with the final inertial estimate).

    .venv/bin/python benchmarks/adaptation_table.py --workers 2             # everything (~10 min)
    .venv/bin/python benchmarks/adaptation_table.py --plants reduced --scenarios navigation-sine
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from pathlib import Path

from wipmpc.cli.disturbance_options import parse_noise_option
from wipmpc.run import run_scenario

#: label -> overrides of run_scenario (mismatch and sensing).
CASES: dict[str, dict] = {
    "nominal": {},
    "payload 2 kg left": {"payload_kg": 2.0, "payload_frame": "left"},
    "CoM +5 cm x": {"com_offset": (0.05, 0.0, 0.0)},
    "CoM −5 cm x": {"com_offset": (-0.05, 0.0, 0.0)},
    "CoM +3 cm y +3 cm z": {"com_offset": (0.0, 0.03, 0.03)},
    "mass & inertia x1.3": {"mass_scale": 1.3, "inertia_scale": 1.3},
    "mass & inertia x0.7": {"mass_scale": 0.7, "inertia_scale": 0.7},
    "nominal + noise 1 delay 1": {"noise": 1.0, "delay_steps": 1},
    "payload 2 kg left + noise 1 delay 1": {"payload_kg": 2.0, "payload_frame": "left", "noise": 1.0, "delay_steps": 1},
    "CoM +5 cm x + noise 1 delay 1": {"com_offset": (0.05, 0.0, 0.0), "noise": 1.0, "delay_steps": 1},
}


def run_one(job: tuple[str, str, str, bool]) -> dict:
    """One closed-loop run: status, RMS after the transient, the final inertial estimate, step times."""
    plant, scenario, label, adaptation = job
    overrides = dict(CASES[label])
    if "noise" in overrides:
        overrides["noise"] = parse_noise_option(str(overrides["noise"]))
    s = run_scenario(scenario, plant=plant, adaptation=adaptation, plots=False, **overrides).summary.to_dict()
    est = s.get("disturbance_estimate") or {}
    inertial = est.get("inertial") or {}
    return {
        "plant": plant,
        "scenario": scenario,
        "case": label,
        "adaptation": adaptation,
        "status": s["status"],
        "rms_m": s["tracking_error_m"]["rms_after_transient"],
        "inertial_final": inertial.get("final"),
        "inertial_settled_s": inertial.get("settled_s"),
        "step_median_ms": s["mpc_ms"]["median"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", default="navigation-sine,helix,hand-circle")
    parser.add_argument("--plants", default="reduced,mujoco")
    parser.add_argument("--cases", default=",".join(CASES), help="Comma-separated labels.")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", type=Path, help="Write the rows here.")
    args = parser.parse_args()
    jobs = [
        (plant, scen, label, on)
        for plant in args.plants.split(",")
        for scen in args.scenarios.split(",")
        for label in args.cases.split(",")
        for on in (False, True)
    ]
    with multiprocessing.Pool(args.workers) as pool:
        rows = []
        for row in pool.imap(run_one, jobs):
            rows.append(row)
            print(json.dumps(row, default=float), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float) + "\n")
    print(table(rows))


def table(rows: list[dict]) -> str:
    """Markdown: one line per case, one column per (scenario, plant), "without → **with**" adaptation."""
    cols = list(dict.fromkeys((r["scenario"], r["plant"]) for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows))
    by = {(r["scenario"], r["plant"], r["case"], r["adaptation"]): r for r in rows}
    bound = {c: by.get((*c, "nominal", False)) for c in cols}
    lines = [
        "| case | " + " | ".join(f"{s} ({p})" for s, p in cols) + " |",
        "|---|" + "---|" * len(cols),
        "| bound = nominal + 5 mm | "
        + " | ".join("" if bound[c] is None else f"{1e3 * bound[c]['rms_m'] + 5:.1f}" for c in cols)
        + " |",
    ]
    for case in cases:
        cells = []
        for c in cols:
            b = None if bound[c] is None or bound[c]["rms_m"] is None else bound[c]["rms_m"] + 0.005
            off, on = by.get((*c, case, False)), by.get((*c, case, True))
            cells.append(f"{_cell(off, b)} → **{_cell(on, b)}**")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cell(r: dict | None, bound: float | None) -> str:
    if r is None:
        return "–"
    if r["status"] not in ("ok", "off-track") or r["rms_m"] is None:
        return r["status"]
    ok = bound is not None and r["rms_m"] <= bound
    return f"{1e3 * r['rms_m']:.1f}" + ("" if ok else "✗")


if __name__ == "__main__":
    main()
