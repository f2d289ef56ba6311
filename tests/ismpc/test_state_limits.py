"""Soft state limits in closed loop: joint and speed limits hold in the plant, and the QP stays
feasible (through the slack) when the hard limits could not hold; a failed QP falls back on the
shifted previous solution and is counted.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.budget import stability_projection
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.prediction import auxiliary_trajectory
from wipmpc.ismpc.qp import QP
from wipmpc.ismpc.stability import stability_row
from wipmpc.problem import Problem, build_problem
from wipmpc.scenarios.schema import Scenario, load_scenario
from wipmpc.simulation import simulate
from wipmpc.solvers import registry

POSITION_TOLERANCE = 0.01  # [rad] largest excursion beyond a joint limit that counts as holding
SPEED_TOLERANCE = 0.05  # [rad/s]
SHOULDER = 0  # index of the right shoulder in q_a


def with_limits(scenario: Scenario, **changes: object) -> Scenario:
    """The scenario with fields of its [state_limits] section replaced."""
    return dataclasses.replace(scenario, state_limits=dataclasses.replace(scenario.state_limits, **changes))


@pytest.fixture(scope="module")
def arm_limit_runs() -> dict[bool, tuple[Problem, object]]:
    """arm-limit for 4 s (the shoulder reaches its limit after ~3 s), with and without the limits."""
    base = load_scenario("arm-limit")
    runs = {}
    for enabled in (True, False):
        problem = build_problem(with_limits(base, enabled=enabled))
        runs[enabled] = (problem, simulate(problem, duration_s=4.0))
    return runs


def test_joint_limit_holds_in_the_plant_when_the_target_is_beyond_reach(arm_limit_runs) -> None:
    problem, result = arm_limit_runs[True]
    assert result.status == "ok", result.message
    assert result.qp_failures == 0
    q_a = result.log.q[:, 4:]
    upper, lower = problem.robot.q_a_upper, problem.robot.q_a_lower
    assert np.max(q_a - upper) <= POSITION_TOLERANCE
    assert np.max(lower - q_a) <= POSITION_TOLERANCE
    # ... and the limit is what stops it: the shoulder sits at it for the last 0.5 s.
    last = result.log.t >= 3.5
    assert np.all(q_a[last, SHOULDER] >= upper[SHOULDER] - 0.02)
    assert np.all(np.abs(result.log.tau_commanded) <= problem.robot.tau_limit + 1e-6)


def test_without_the_limits_the_same_run_goes_past_the_joint_limit(arm_limit_runs) -> None:
    problem, result = arm_limit_runs[False]
    assert problem.config.state_limits is None
    assert result.log.q[:, 4 + SHOULDER].max() > problem.robot.q_a_upper[SHOULDER] + 0.05


def test_speed_limit_holds_where_the_unconstrained_run_exceeds_it() -> None:
    # hand-posture raises the shoulder at up to ~1.1 rad/s; a 0.6 rad/s limit must hold.
    base = load_scenario("hand-posture")
    v_limit = (0.6, 8.0, 6.0, 8.0)
    peaks = {}
    for enabled in (True, False):
        problem = build_problem(with_limits(base, enabled=enabled, v_a_max=v_limit))
        result = simulate(problem, duration_s=1.6)
        assert result.status == "ok", result.message
        peaks[enabled] = np.abs(result.log.nu[:, 3:]).max(axis=0)
    assert peaks[False][SHOULDER] > v_limit[SHOULDER] + 0.2
    assert np.all(peaks[True] <= np.array(v_limit) + SPEED_TOLERANCE)


def start_beyond_the_limit(problem: Problem) -> RobotState:
    """The shoulder 0.1 rad past its upper limit and still rising at 3 rad/s: hard limits cannot hold."""
    q = problem.initial_state.q.copy()
    nu = problem.initial_state.nu.copy()
    q[4 + SHOULDER] = problem.robot.q_a_upper[SHOULDER] + 0.1
    nu[3 + SHOULDER] = 3.0
    q[3] = PitchDynamics(problem.robot).equilibrium_pitch(q)  # balanced for that arm posture
    return RobotState(q=q, nu=nu)


def test_infeasible_hard_limits_keep_the_qp_feasible_through_the_slack() -> None:
    problem = build_problem(load_scenario("arm-limit"))
    state = start_beyond_the_limit(problem)
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plan = controller.plan(0.0, state)
    assert plan.qp_ok, plan.qp_status
    # The same QP with the state limits hard (every slack fixed at 0) has no solution ...
    n = plan.U.size
    qp = plan.qp
    hard = QP(H=qp.H[:n, :n], g=qp.g[:n], G=qp.G[:, :n], h=qp.h, A=qp.A[:, :n], b=qp.b)
    assert not registry.solve_qp(hard, "daqp").ok
    assert qp.max_violation(np.r_[plan.U.reshape(-1), plan.slack]) < 1e-6  # ... the soft one is solved
    assert plan.slack.max() > 1e-3  # the position slack of the shoulder absorbs the violation
    assert np.all(plan.slack >= -1e-9)
    # Torque limits (15) are never softened: on the first sample they are exactly eq. (14).
    assert np.all(np.abs(plan.tau_commanded) <= problem.robot.tau_limit + 1e-6)
    np.testing.assert_allclose(plan.tau, plan.tau_commanded, atol=1e-6)
    # The stability constraint (13) holds on the solution.
    row, rhs = stability_row(plan.model, np.array([state.q[3], state.nu[2]]), plan.tail)
    assert row @ plan.U.reshape(-1) == pytest.approx(rhs, abs=1e-6)


def test_closed_loop_recovers_from_a_start_beyond_the_limit() -> None:
    scenario = load_scenario("arm-limit")
    problem = build_problem(scenario)
    problem = dataclasses.replace(problem, initial_state=start_beyond_the_limit(problem))
    result = simulate(problem, duration_s=1.0)
    assert result.status == "ok", result.message
    assert result.qp_failures == 0
    assert np.all(np.abs(result.log.tau_commanded) <= problem.robot.tau_limit + 1e-6)
    shoulder = result.log.q[:, 4 + SHOULDER]
    upper = problem.robot.q_a_upper[SHOULDER]
    assert shoulder[0] > upper + 0.09
    assert shoulder[-1] <= upper + POSITION_TOLERANCE  # back within the limit


def test_failed_qp_falls_back_on_the_shifted_previous_solution(monkeypatch) -> None:
    calls = {"n": 0}
    daqp = registry._qpsolvers_backend("daqp")

    def flaky(qp, warm_start):
        calls["n"] += 1
        if calls["n"] % 4 == 0:  # every 4th QP fails
            return registry.QPResult(None, "failed on purpose")
        return daqp(qp, warm_start)

    monkeypatch.setitem(registry._DIRECT, "flaky", flaky)
    scenario = load_scenario("navigation-sine")
    problem = build_problem(scenario.with_overrides(mpc={"solver": "flaky"}))
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    previous = None
    for k in range(8):
        plan = controller.plan(k * problem.config.dt, problem.initial_state)
        if (k + 1) % 4 == 0:
            assert not plan.qp_ok and plan.qp_status == "failed on purpose"
            # the shifted previous solution (eq. (8) on the δ_p grid) projected on the stability row (13)
            cfg = problem.config
            shifted = auxiliary_trajectory(
                problem.initial_state.q, problem.initial_state.nu, previous.prediction, cfg.dt / cfg.delta_p
            ).u
            A, b = plan.qp.A[:, : plan.U.size], plan.qp.b
            np.testing.assert_allclose(A @ plan.U.reshape(-1), b, atol=1e-8)
            plain = stability_projection(shifted, A[0], float(b[0]), cfg.W_u)
            P, Pa, limit = plan.model.Psi_inv[0], plan.model.Psi_inv_alpha[0], problem.robot.tau_limit
            tau0 = P @ plain[0] - Pa
            if np.all(np.abs(tau0) <= limit):  # the plain projection: a step along W⁻¹a
                step = (plan.U - shifted).reshape(-1) * np.tile(cfg.W_u, plan.U.shape[0])
                np.testing.assert_allclose(step, (step @ A[0]) / (A[0] @ A[0]) * A[0], atol=1e-9)
            else:  # its first torque past a limit: the saturated torque's input, the rest on the row with it
                np.testing.assert_allclose(P @ plan.U[0] - Pa, np.clip(tau0, -limit, limit), atol=1e-9)
                n_u = plan.U.shape[1]
                rest = stability_projection(shifted[1:], A[0, n_u:], float(b[0] - A[0, :n_u] @ plan.U[0]), cfg.W_u)
                np.testing.assert_allclose(plan.U[1:], rest, atol=1e-9)
            assert np.all(np.abs(plan.tau) <= problem.robot.tau_limit + 1e-12)
        else:
            assert plan.qp_ok
        previous = plan
    assert controller.qp_failures == 2

    controller.reset()
    result = simulate(problem, controller=controller, duration_s=0.3)
    assert result.status == "ok", result.message
    n_steps = len(result.log.t)
    assert result.qp_failures == np.count_nonzero(~result.log.qp_ok) > 0
    assert result.qp_failures == sum(1 for k in range(9, 9 + n_steps) if k % 4 == 0)
