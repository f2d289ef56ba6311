"""Large motions: far set-points in every heading, fast sines from rest, a hand target behind.

Prints, per case and per controller option: final error / RMS after 5 s [mm], the alternating
share of the commanded wheel torques (:func:`wipmpc.chatter.alternating_share`), torque-limit
violations, and the step time (median / p99 / max) [ms]. See docs/LARGE_MOTIONS.md.

    .venv/bin/python benchmarks/large_motions.py                    # default options, every case
    .venv/bin/python benchmarks/large_motions.py --options baseline default --cases setpoint
    .venv/bin/python benchmarks/large_motions.py --duration 10 --quick
    .venv/bin/python benchmarks/large_motions.py --options default --plant mujoco --cases setpoint
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from dataclasses import dataclass

import numpy as np

from wipmpc.chatter import alternating_share
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import resolve_scenario, scenario_from_dict
from wipmpc.simulation import simulate

# controller options: [mpc] keys layered on the scenario (``baseline`` = the paper's IS-MPC)
OPTIONS: dict[str, dict] = {
    "baseline": {
        "reference_speed": 0,
        "reference_accel": 0,
        "trust_region": 0,
        "heading_weight": 0,
        "stage_dt": 0.02,
        "K": 1.0,
        "reference_feedforward": False,
    },
    "ref-limits": {"trust_region": 0, "heading_weight": 0},
    "trust-fixed": {
        "reference_speed": 0,
        "reference_accel": 0,
        "heading_weight": 0,
        "trust_region": 1,
        "trust_region_adaptive": False,
    },
    "limits+fixed": {"heading_weight": 0, "trust_region": 1, "trust_region_adaptive": False},
    "limits+adapt": {"heading_weight": 0},
    "trust-adapt": {"reference_speed": 0, "reference_accel": 0, "heading_weight": 0},
    "paper-grid": {"stage_dt": 0.02},  # the defaults on the paper's grid, δ_p = δ (T_c = 0.5 s at N = 25)
    "no-feedforward": {"reference_feedforward": False},  # L_u about zero, the paper's (wipmpc.ismpc.feedforward)
    "default": {},
}


@dataclass(frozen=True)
class Case:
    name: str
    base: str
    reference: dict
    criterion: str  # "final" or "rms"
    duration: float = 20.0


def cases(quick: bool) -> list[Case]:
    out = []
    headings = [0, 45, -45, 90, -90, 135, -135, 180]
    distances = [3.0] if quick else [2.0, 5.0]
    for dist in distances:
        for hd in headings:
            a = math.radians(hd)
            # P starts at (0.2, 0): the target is `dist` from P in direction `hd`
            target = [round(0.2 + dist * math.cos(a), 4), round(dist * math.sin(a), 4)]
            out.append(
                Case(
                    f"setpoint {dist:.0f}m {hd:+d}°",
                    "navigation-setpoint",
                    {"type": "setpoint", "target": target},
                    "final",
                )
            )
    sines = [(1.0, 0.2, 2.0), (1.2, 0.3, 3.0), (1.2, 0.2, 2.0), (1.0, 0.3, 2.0), (0.8, 0.3, 1.6), (0.8, 0.3, 1.5)]
    sines += [(1.2, 0.1, 1.38), (0.6, 0.3, 1.19)]  # the corners of the range at 3 m/s²: fastest, tightest
    # slow and tight at 3 m/s²: crests of 3-7 cm path radius with P 0.2 m ahead of the axle (ω̇ ≈ 12 rad/s²)
    sines += [(0.3, 0.3, 0.596), (0.45, 0.3, 0.894), (0.3, 0.1, 0.344), (0.6, 0.1, 0.688)]
    sines = sines if not quick else [(1.2, 0.3, 3.0)]
    for v, A, lam in sines:
        acc = A * (2 * math.pi * v / lam) ** 2
        ref = {"type": "sine", "speed": v, "amplitude": A, "wavelength": lam, "start": [0.1, 0.0]}
        out.append(Case(f"sine {v} m/s A={A} λ={lam} ({acc:.1f} m/s²)", "navigation-sine", ref, "rms", 10.0))
    for target in (
        [-0.45, -0.2, 0.9],
        [-0.6, 0.0, 0.9],
        [-0.5, 0.4, 0.9],
        [0.0, 0.6, 0.9],
        [-1.0, -0.5, 0.85],
        [-0.3, 0.3, 0.8],
    ):
        ref = {"type": "setpoint", "target": target}
        out.append(Case(f"hand behind {target}", "hand-posture", ref, "final", 10.0))
    return out


def run(case: Case, option: dict, duration: float | None, plant: str = "reduced") -> dict:
    path = resolve_scenario(case.base)
    raw = tomllib.loads(path.read_text())
    raw["reference"] = dict(case.reference)
    raw["mpc"] = {**raw.get("mpc", {}), **option}
    raw["simulation"] = {**raw.get("simulation", {}), "plant": plant}
    scenario = scenario_from_dict(raw, path)
    problem = build_problem(scenario)
    t0 = time.perf_counter()
    result = simulate(problem, duration_s=duration or case.duration)
    wall = time.perf_counter() - t0
    log = result.log
    err = log.tracking_error
    after = err[log.t >= 5.0]
    over = np.abs(log.tau_commanded) > log.tau_limit + 1e-6
    ms = log.mpc_ms[1:]
    return {
        "status": result.status,
        "final_mm": 1e3 * float(err[-1]),
        "rms_mm": 1e3 * float(np.sqrt(np.mean(after**2))) if after.size else float("nan"),
        "alt_pct": 100 * alternating_share(log.tau_commanded),
        "viol": int(np.count_nonzero(over)),
        "med": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
        "wall": wall,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--options", nargs="+", default=list(OPTIONS), help=f"of: {', '.join(OPTIONS)}")
    parser.add_argument("--cases", default="", help="substring filter on the case names")
    parser.add_argument("--duration", type=float, default=None, help="override every run's duration [s]")
    parser.add_argument("--quick", action="store_true", help="one distance (3 m), one sine")
    parser.add_argument("--set", nargs="*", default=[], help="extra [mpc] key=value for every option")
    parser.add_argument("--plant", default="reduced", help="reduced or mujoco")
    args = parser.parse_args(argv)
    extra = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        extra[k] = tomllib.loads(f"x = {v}")["x"]
    print(
        f"{'case':44s} {'option':10s} {'status':6s} {'error mm':>9s} {'alt %':>6s} {'viol':>5s} "
        f"{'med ms':>7s} {'p99 ms':>7s} {'max ms':>7s}"
    )
    for case in cases(args.quick):
        if args.cases not in case.name:
            continue
        for name in args.options:
            r = run(case, {**OPTIONS[name], **extra}, args.duration, args.plant)
            e = r["final_mm"] if case.criterion == "final" else r["rms_mm"]
            kind = "final" if case.criterion == "final" else "rms"
            print(
                f"{case.name:44s} {name:10s} {r['status']:6s} {e:7.1f}{kind[0]:>2s} {r['alt_pct']:6.1f} {r['viol']:5d} "
                f"{r['med']:7.2f} {r['p99']:7.2f} {r['max']:7.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
