"""Tracking under lost measurements: one loss every n steps, with sensor noise, on the reduced plant.

Prints the RMS tracking error after the transient per loss rate (docs/ROBUSTNESS.md, 2026-12-20):

    .venv/bin/python benchmarks/dropout_table.py [SCENARIO] [--every 0,20,10,5] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from wipmpc.disturbances import DEFAULT_NOISE_NU, DEFAULT_NOISE_Q
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario


def rms_with_losses(scenario: str, every: int, seed: int) -> float:
    """RMS after the transient [m] with the measurement lost at steps 60, 60 + every, ... (0: none)."""
    problem = build_problem(load_scenario(scenario))
    robot, config = problem.robot, problem.config
    controller = ISMPC(robot, problem.task, problem.reference, config)
    plant = ReducedModelPlant(robot)
    q0 = np.zeros(robot.nq)
    q0[3] = controller.pitch.equilibrium_pitch(q0)
    plant.reset(RobotState(q=q0, nu=np.zeros(robot.nv)))
    dq, dv = DEFAULT_NOISE_Q, DEFAULT_NOISE_NU
    q_std = np.r_[dq["x"], dq["y"], dq["theta"], dq["phi"], np.full(robot.n_a, dq["q_a"])]
    nu_std = np.r_[dv["v"], dv["omega"], dv["v_phi"], np.full(robot.n_a, dv["v_a"])]
    rng = np.random.default_rng(seed)
    dt, sim = config.dt, problem.scenario.simulation
    errors = []
    for k in range(int(round(sim.duration / dt))):
        x = plant.state
        seen = RobotState(
            q=x.q + q_std * rng.standard_normal(x.q.size), nu=x.nu + nu_std * rng.standard_normal(x.nu.size)
        )
        if every and k >= 60 and (k - 60) % every == 0:
            seen = RobotState(q=np.full(x.q.size, np.nan), nu=np.full(x.nu.size, np.nan))
        plant.step(controller.step(k * dt, seen), dt)
        t = (k + 1) * dt
        if abs(plant.state.q[3]) > sim.fall_pitch:
            return float("inf")
        if t > sim.transient:
            r_d = problem.reference.evaluate(np.array([t]))[0][0]
            errors.append(np.linalg.norm(problem.task.value(plant.state.q) - r_d))
    return float(np.sqrt(np.mean(np.square(errors))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="navigation-sine")
    parser.add_argument("--every", default="0,20,10,5", help="Steps between losses (0: none).")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{args.scenario}: sensor noise 1, reduced plant, exact model")
    for every in (int(v) for v in args.every.split(",")):
        share = 0.0 if every == 0 else 100.0 / every
        rms = rms_with_losses(args.scenario, every, args.seed)
        print(
            f"  {share:5.1f} % lost: RMS after the transient {1e3 * rms:6.1f} mm"
            if np.isfinite(rms)
            else f"  {share:5.1f} % lost: fell"
        )


if __name__ == "__main__":
    main()
