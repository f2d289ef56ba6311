"""What each piece of the controller buys: the per-stage route (tests/oracles.py) and the batched route.

Runs a scenario's closed loop for a few steps, then times, on that state and auxiliary trajectory,
each piece both ways (best of several repeats, one BLAS thread):

* eq. (9) at the N + 1 samples: per-sample ``PitchDynamics.linearize`` vs ``linearize_many``;
* the zero-order hold of the 2×2 pitch model: scipy's expm (Van Loan) vs the closed form;
* the cost: ``input_cost + task_cost + arm_cost`` vs ``CondensedCost.update``;
* the solve: qpsolvers (every row) vs the direct workspaces, with and without constraint generation;
* the plant's eq. (2): ``dynamics_terms`` + ``np.linalg.solve`` vs the preallocated route.

Usage: ``python benchmarks/fast_path_pieces.py [SCENARIO] [N]``.
"""

from __future__ import annotations

import dataclasses
import sys
import timeit
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from wipmpc.ismpc.condensed import StageData
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.cost import CondensedCost, arm_cost, input_cost
from wipmpc.ismpc.prediction import Trajectory, auxiliary_trajectory, horizon_model, zoh_closed_form, zoh_discretize
from wipmpc.ismpc.stability import terminal_pitch_closed_form
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.solvers.registry import solve_qp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from oracles import task_cost


def best_us(fn, number: int = 20, repeat: int = 7) -> float:
    """Best time of one call [µs]."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "helix"
    N = int(sys.argv[2]) if len(sys.argv) > 2 else 25
    scenario = load_scenario(name).with_overrides(mpc={"horizon": N})
    problem = build_problem(scenario)
    cfg = problem.config
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    plant = ReducedModelPlant(problem.robot)
    plant.reset(problem.initial_state)
    state = plant.state
    with threadpool_limits(limits=1, user_api="blas"):
        for k in range(40):
            state = plant.step(ctrl.step(k * cfg.dt, state), cfg.dt)
        aux: Trajectory = auxiliary_trajectory(state.q, state.nu, ctrl.previous)
        pitch = ctrl.pitch
        rows = []
        Q = np.vstack([aux.q[:N], aux.q[N]])
        NU = np.vstack([aux.nu[:N], np.zeros(problem.robot.nv)])
        U = np.vstack([aux.u, np.zeros(problem.robot.n_u)])
        rows.append(
            (
                "eq. (9) at N+1 samples",
                best_us(lambda: [pitch.linearize(Q[i], NU[i], U[i]) for i in range(N + 1)], 5),
                best_us(lambda: pitch.linearize_many(Q, NU, U)),
            )
        )
        A = pitch.linearize_many(Q, NU, U).A[:N]
        rows.append(
            (
                "zero-order hold (N stages)",
                best_us(lambda: zoh_discretize(A, cfg.dt)),
                best_us(lambda: zoh_closed_form(A, cfg.dt)),
            )
        )
        robot = problem.robot
        h, J = problem.task.values_and_jacobians(aux.q[1:])
        r_d, r_d_dot = problem.reference.evaluate(0.8 + cfg.dt * np.arange(1, N + 1))
        nu_lin0 = np.r_[state.nu[:2], state.nu[3:]]
        cost = CondensedCost(N, robot.n_u, cfg)

        def cost_reference():
            H_r, g_r = task_cost(J, h, aux.nu[1:, 2], r_d, r_d_dot, nu_lin0, cfg)
            H_a, g_a = arm_cost(state.q[4:], state.nu[3:], N, robot.n_u, cfg)
            return input_cost(N, cfg) + H_r + H_a, g_r + g_a

        rows.append(
            (
                "cost L_r + L_u + L_a",
                best_us(cost_reference),
                best_us(lambda: cost.update(J, h, aux.nu[1:, 2], r_d, r_d_dot, nu_lin0, state.q[4:], state.nu[3:])),
            )
        )
        # the step's QP: as the reference path solves it (slacks and every row, through qpsolvers),
        # and as the fast path does (slacks fixed at zero first, the builder's QP, a direct workspace)
        lin = pitch.linearize_many(Q, NU, U)
        q_star = aux.q[N].copy()
        q_star[3] = pitch.equilibrium_pitch_fast(q_star)
        lin = pitch.linearize_many(np.vstack([aux.q[:N], q_star]), NU, U)
        model = horizon_model(lin, cfg.dt, N)
        tail = terminal_pitch_closed_form(pitch, float(q_star[3]), lin.A[N], lin.f_value[N], q_star)
        data = StageData(model, tail, J, h, aux.nu[1:, 2], r_d, r_d_dot, state.q, state.nu)
        for solver in ("quadprog", "daqp"):
            for lazy in (False, True):
                c = ISMPC(
                    robot, problem.task, problem.reference, dataclasses.replace(cfg, solver=solver, lazy_rows=lazy)
                )
                qp_problem = c._builder.build(data)
                reference_qp = qp_problem.full_qp()
                if not lazy:
                    rows.append(
                        (
                            f"solve, {solver}: qpsolvers, slacks + every row",
                            best_us(lambda q=reference_qp, s=solver: solve_qp(q, s), 5),
                            None,
                        )
                    )
                label = "lazy rows" if lazy else "every row" + (" (w-variables)" if c._builder.bounds else "")
                ws = c._workspace
                rows.append(
                    (f"solve, {solver}: workspace, {label}", None, best_us(lambda p=qp_problem, w=ws: p.solve(w), 5))
                )
        q, nu, tau = state.q, state.nu, ctrl.last_plan.tau
        rows.append(
            (
                "plant: eq. (2) once",
                best_us(lambda: plant._deriv_reference(q, nu, tau), 200),
                best_us(lambda: plant._deriv(q, nu, tau), 200),
            )
        )
    print(f"{name}, N = {N}: best of 7 [µs]")
    print(f"{'piece':50s} {'reference':>10s} {'fast':>10s}")
    for label, ref, fast in rows:
        print(
            f"{label:50s} {'' if ref is None else f'{ref:10.1f}':>10s} {'' if fast is None else f'{fast:10.1f}':>10s}"
        )


if __name__ == "__main__":
    main()
