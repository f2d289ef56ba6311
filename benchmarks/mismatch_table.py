"""Scenario x model mismatch x plant, with and without the disturbance estimator (docs/ROBUSTNESS.md).

Each run: the scenario's duration (10 s), RMS tracking error after its transient (5 s). A row
passes when the run stays up and its RMS is within 5 mm of the nominal run without the estimator
(today's figure) on the same plant. Prints a Markdown table; ``--json`` keeps the rows. ``--oracle``
adds a column: the controller on the plant's own model (``[mpc] controller_model = "plant"``, with the
estimator), which tells a cell the model error keeps off its bound from one no model would bring in.

    .venv/bin/python benchmarks/mismatch_table.py                       # everything (~15 min)
    .venv/bin/python benchmarks/mismatch_table.py --plants reduced --scenarios navigation-sine
    .venv/bin/python benchmarks/mismatch_table.py --oracle --scenarios helix --mismatches "payload 2 kg right"
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from wipmpc.robot.description import DATA_DIR
from wipmpc.robot.joint_dynamics import write_with_joint_dynamics
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario

WHEELS = ("right_wheel_joint", "left_wheel_joint")
ARMS = ("right_shoulder_pitch_joint", "right_elbow_joint", "left_shoulder_pitch_joint", "left_elbow_joint")

#: label -> (mismatch keyword arguments of with_overrides, URDF friction (wheel damping, wheel friction,
#: modelled by the controller) or None). Arm joints get a tenth of the wheels' values.
MISMATCHES: dict[str, tuple[dict, tuple[float, float, bool] | None]] = {
    "nominal": ({}, None),
    "CoM +5 cm x": ({"com_offset": (0.05, 0.0, 0.0)}, None),
    "CoM −5 cm x": ({"com_offset": (-0.05, 0.0, 0.0)}, None),
    "CoM +3 cm y": ({"com_offset": (0.0, 0.03, 0.0)}, None),
    "CoM +3 cm z": ({"com_offset": (0.0, 0.0, 0.03)}, None),
    "payload 1 kg right": ({"payload_kg": 1.0}, None),
    "payload 2 kg right": ({"payload_kg": 2.0}, None),
    "payload 2 kg left": ({"payload_kg": 2.0, "payload_frame": "left"}, None),
    "mass & inertia x1.3": ({"mass_scale": 1.3, "inertia_scale": 1.3}, None),
    "mass & inertia x0.7": ({"mass_scale": 0.7, "inertia_scale": 0.7}, None),
    "friction 0.5/0.5 not modelled": ({}, (0.5, 0.5, False)),
    "friction 2/1 modelled": ({}, (2.0, 1.0, True)),
    "friction 2/1 not modelled": ({}, (2.0, 1.0, False)),
}


def run_one(
    scenario_name: str, plant: str, estimator: bool, mismatch: dict, robot_file: Path | None, oracle: bool = False
) -> dict:
    """One closed-loop run; returns status, RMS after the transient and the final estimate.

    ``oracle``: the controller on the plant's own model (``controller_model = "plant"``).
    """
    scenario = load_scenario(scenario_name)
    if robot_file is not None:
        scenario = dataclasses.replace(scenario, robot=str(robot_file))
    model = "plant" if oracle else None
    s = run_scenario(scenario, plant=plant, estimator=estimator, controller_model=model, **mismatch).summary.to_dict()
    est = s.get("disturbance_estimate") or {}
    return {
        "status": s["status"],
        "rms_m": s["tracking_error_m"]["rms_after_transient"],
        "settled_s": est.get("settled_s"),
        "w_final": est.get("final"),
        "step_median_ms": s["mpc_ms"]["median"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", default="navigation-sine,helix,hand-circle")
    parser.add_argument("--plants", default="reduced,mujoco")
    parser.add_argument("--mismatches", default=",".join(MISMATCHES), help="Comma-separated labels.")
    parser.add_argument("--json", type=Path, help="Write the rows here.")
    parser.add_argument("--oracle", action="store_true", help="Also run each cell on the plant's own model.")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="wipmpc-friction-"))
    robots: dict[tuple, Path] = {}
    rows = []
    for plant in args.plants.split(","):
        for scen in args.scenarios.split(","):
            nominal = None
            for label in args.mismatches.split(","):
                mismatch, friction = MISMATCHES[label]
                robot_file = None
                if friction is not None:
                    if friction not in robots:
                        d, f, modeled = friction
                        values = {j: (d, f) for j in WHEELS} | {j: (0.1 * d, 0.1 * f) for j in ARMS}
                        robots[friction] = write_with_joint_dynamics(
                            DATA_DIR / "alter_ego.toml", tmp / f"r{len(robots)}", values, modeled
                        )
                    robot_file = robots[friction]
                row = {"plant": plant, "scenario": scen, "mismatch": label}
                start = time.perf_counter()
                for on in (False, True):
                    row["on" if on else "off"] = run_one(scen, plant, on, mismatch, robot_file)
                if args.oracle:
                    row["oracle"] = run_one(scen, plant, True, mismatch, robot_file, oracle=True)
                row["wall_s"] = time.perf_counter() - start
                if label == "nominal":
                    nominal = row["off"]["rms_m"]
                row["bound_m"] = None if nominal is None else nominal + 0.005
                rows.append(row)
                print(_line(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float) + "\n")
    print()
    oracle = " RMS on the plant's model |" if args.oracle else ""
    head = "| plant | scenario | mismatch | RMS without estimator | RMS with estimator |"
    print(f"{head}{oracle} bound (nominal + 5 mm) |")
    print("|---|---|---|---|---|---|" + ("---|" if args.oracle else ""))
    for row in rows:
        print(_line(row))


def _cell(r: dict, bound: float | None) -> str:
    if r["status"] not in ("ok", "off-track"):  # the bound here is nominal + 5 mm, not the scenario's criterion
        return f"**{r['status']}**"
    mm = 1e3 * r["rms_m"]
    ok = bound is not None and r["rms_m"] <= bound
    return f"{mm:.1f} mm" + ("" if ok else " ✗")


def _line(row: dict) -> str:
    bound = row["bound_m"]
    oracle = f" {_cell(row['oracle'], bound)} |" if "oracle" in row else ""
    return (
        f"| {row['plant']} | {row['scenario']} | {row['mismatch']} | {_cell(row['off'], bound)} | "
        f"{_cell(row['on'], bound)} |{oracle} {'' if bound is None else f'{1e3 * bound:.1f} mm'} |"
    )


if __name__ == "__main__":
    main()
