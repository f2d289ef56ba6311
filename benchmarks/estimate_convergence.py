"""How fast the disturbance estimate converges on a constant injected disturbance (docs/ROBUSTNESS.md).

The robot holds its position (navigation-setpoint) with its torso CoM moved forward; the true
generalized force the model misses (its pitch entry: the CoM's gravity moment about the axle) is
computed from the plant's own model along the run (:func:`wipmpc.robustness.true_disturbance`,
reduced plant). Prints the time after which the pitch entry ŵ_φ stays within 10 % and 5 % of it,
and writes the figure of ŵ against the truth.

    .venv/bin/python benchmarks/estimate_convergence.py [--offset 0.03] [--figure docs/estimate.png]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from wipmpc.disturbances import with_overrides
from wipmpc.problem import build_problem
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robustness import true_disturbance
from wipmpc.scenarios.schema import load_scenario
from wipmpc.simulation import simulate


def entered(t: np.ndarray, est: np.ndarray, true: np.ndarray, rel: float) -> float:
    """First time after which |est − true| ≤ rel·|true| for good."""
    outside = np.flatnonzero(np.abs(est - true) > rel * np.abs(true))
    return float(t[0]) if outside.size == 0 else float(t[min(outside[-1] + 1, t.size - 1)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--offset", type=float, default=0.03, help="Torso CoM shift forward [m].")
    parser.add_argument("--scenario", default="navigation-setpoint")
    parser.add_argument("--figure", type=Path)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario).with_overrides(simulation={"duration": 4.0})
    scenario = dataclasses.replace(
        scenario, disturbances=with_overrides(scenario.disturbances, com_offset=(args.offset, 0.0, 0.0))
    )
    problem = build_problem(scenario)
    result = simulate(problem)
    log = result.log
    w = log.extra["disturbance"]
    true = true_disturbance(problem.robot, perturb_robot(problem.robot, scenario.disturbances.perturbation), log)
    t = log.t[: w.shape[0]]
    print(f"{args.scenario}, torso CoM +{1e3 * args.offset:.0f} mm forward, reduced plant, status {result.status}")
    print(f"  true pitch entry at 2 s: {true[int(2.0 / problem.config.dt), 2]:.3f} N·m; ŵ_φ final {w[-1, 2]:.3f} N·m")
    for rel in (0.10, 0.05):
        print(
            f"  ŵ_φ within {100 * rel:.0f} % of the truth from t = {entered(t, w[:, 2], true[: t.size, 2], rel):.2f} s"
        )
    if args.figure:
        from wipmpc.viz.estimate import plot_estimate

        plot_estimate(log, args.figure, f"{args.scenario}: torso CoM +{1e3 * args.offset:.0f} mm", true=true)
        print(f"  figure: {args.figure}")


if __name__ == "__main__":
    main()
