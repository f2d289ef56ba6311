"""Which QP backend by default? Runs the first seconds of a scenario with each installed solver.

Prints the controller step time (median, p99), the QP solve time and the largest difference of
the applied torques from the daqp run. Usage: ``python benchmarks/solver_choice.py [SCENARIO] [STEPS]``.
"""

from __future__ import annotations

import sys

import numpy as np

from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.simulation import simulate
from wipmpc.solvers.registry import available_solvers


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "navigation-sine"
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 150
    reference = None
    print(f"{name}, {steps} steps; step time [ms] median / p99; max |Δτ| vs daqp [N·m]")
    for solver in ["daqp"] + [s for s in available_solvers() if s != "daqp"]:
        scenario = load_scenario(name).with_overrides(mpc={"solver": solver})
        problem = build_problem(scenario)
        result = simulate(problem, duration_s=steps * problem.config.dt)
        ms = result.log.mpc_ms[1:]
        tau = result.log.tau
        if reference is None:
            reference = tau
        n = min(len(tau), len(reference))
        diff = float(np.max(np.abs(tau[:n] - reference[:n])))
        print(f"  {solver:10s} {np.median(ms):7.2f} / {np.percentile(ms, 99):7.2f}   Δτ {diff:.2e}   {result.status}")


if __name__ == "__main__":
    main()
