"""IS-MPC pieces (Sect. IV): discretization, stability row, cost, constraints, fallback."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
from oracles import task_cost

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.cost import arm_cost
from wipmpc.ismpc.pitch_cost import pitch_cost
from wipmpc.ismpc.prediction import auxiliary_trajectory, rollout, zoh_discretize
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.solvers import registry
from wipmpc.solvers.registry import QPResult, available_solvers


def test_zoh_matches_fine_integration():
    rng = np.random.default_rng(0)
    A = np.array([[0.0, 1.0], [21.0, 0.3]])
    c = rng.normal(size=2)
    eta0 = rng.normal(size=2)
    dt = 0.02
    Phi, Gamma = zoh_discretize(A[None], dt)
    sol = scipy.integrate.solve_ivp(lambda t, y: A @ y + c, (0, dt), eta0, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Phi[0] @ eta0 + Gamma[0] @ c, sol.y[:, -1], rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def nav_problem():
    return build_problem(load_scenario("navigation-sine"))


@pytest.fixture(scope="module")
def helix_problem():
    return build_problem(load_scenario("helix"))


def _advance(problem, steps: int) -> tuple[ISMPC, RobotState]:
    """A controller that has run a few closed-loop steps (so the auxiliary trajectory is a real one)."""
    from wipmpc.plants.reduced import ReducedModelPlant

    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant = ReducedModelPlant(problem.robot)
    plant.reset(problem.initial_state)
    state = plant.state
    for k in range(steps):
        state = plant.step(ctrl.step(k * problem.config.dt, state), problem.config.dt)
    return ctrl, state


@pytest.fixture(scope="module")
def advanced(nav_problem, helix_problem):
    """Both problems after 30 closed-loop steps."""
    return [(p, *_advance(p, 30)) for p in (nav_problem, helix_problem)]


@pytest.mark.parametrize("solver", [s for s in ("daqp", "quadprog", "proxqp", "piqp") if s in available_solvers()])
def test_qp_solution_satisfies_stability_and_torque_limits(advanced, solver):
    import dataclasses

    for problem, ctrl, state in advanced:
        ctrl2 = ISMPC(
            problem.robot, problem.task, problem.reference, dataclasses.replace(problem.config, solver=solver)
        )
        ctrl2._previous = ctrl._previous  # same auxiliary trajectory
        plan = ctrl2.plan(30 * problem.config.dt, state)
        assert plan.qp_ok
        N = plan.U.shape[0]
        x = np.r_[plan.U.reshape(-1), plan.slack]
        assert plan.qp.max_violation(x) < 1e-6
        # eq. (13) on the prediction: η_u at the end of the horizon hits −f_u*/λ_u*
        eta_N = np.array([plan.prediction.q[N, 3], plan.prediction.nu[N, 2]])
        assert plan.tail.eta_u(eta_N) == pytest.approx(plan.tail.eta_u_target, abs=1e-6)
        # eq. (15) at every stage, in torque terms
        tau = np.einsum("ijk,ik->ij", plan.model.Psi_inv, plan.U) - plan.model.Psi_inv_alpha
        assert np.all(np.abs(tau) <= problem.robot.tau_limit + 1e-6)
        np.testing.assert_allclose(plan.tau_commanded, tau[0])


def test_solvers_agree(nav_problem):
    """Different backends, same QP: the same first input (so the same torques)."""
    ctrl, state = _advance(nav_problem, 20)
    import dataclasses

    taus = {}
    for solver in [s for s in ("daqp", "quadprog", "proxqp", "piqp") if s in available_solvers()]:
        c = ISMPC(
            nav_problem.robot,
            nav_problem.task,
            nav_problem.reference,
            dataclasses.replace(nav_problem.config, solver=solver),
        )
        c._previous = ctrl._previous
        taus[solver] = c.plan(0.4, state).tau
    ref = taus.pop("daqp")
    for solver, tau in taus.items():
        np.testing.assert_allclose(tau, ref, atol=1e-4, err_msg=solver)


def test_condensed_cost_equals_direct_sum(helix_problem):
    """½UᵀHU + gᵀU equals ½(L_r + L_a) up to a constant, evaluated on rolled-out predictions."""
    problem = helix_problem
    ctrl, state = _advance(problem, 10)
    plan = ctrl.plan(0.2, state)
    cfg, N = problem.config, problem.config.horizon
    aux_q = plan.prediction.q  # any trajectory serves as the linearization points
    aux_nu = plan.prediction.nu
    h = np.array([problem.task.value(aux_q[i]) for i in range(1, N + 1)])
    J = np.array([problem.task.jacobian(aux_q[i]) for i in range(1, N + 1)])
    r_d, r_d_dot = problem.reference.evaluate(0.2 + cfg.delta_p * np.arange(1, N + 1))
    nu0 = state.nu
    H_r, g_r = task_cost(J, h, aux_nu[1:, 2], r_d, r_d_dot, np.r_[nu0[:2], nu0[3:]], cfg)
    H_a, g_a = arm_cost(state.q[4:], nu0[3:], N, problem.robot.n_u, cfg)
    rng = np.random.default_rng(1)

    def direct(U: np.ndarray) -> float:
        traj = rollout(state.q, state.nu, U, plan.model, cfg.delta_p)
        L_r = 0.0
        for i in range(1, N + 1):
            nu_i = traj.nu[i].copy()
            nu_i[2] = aux_nu[i, 2]
            e = J[i - 1] @ nu_i - (r_d_dot[i - 1] + cfg.K * (r_d[i - 1] - h[i - 1]))
            L_r += e @ (cfg.W_r * e)
        L_a = sum(
            (traj.q[i, 4:] - cfg.q_a_preferred) @ (cfg.W_p * (traj.q[i, 4:] - cfg.q_a_preferred))
            + traj.nu[i, 3:] @ (cfg.W_v * traj.nu[i, 3:])
            for i in range(N)
        )
        return 0.5 * (L_r + L_a)

    def condensed(U: np.ndarray) -> float:
        x = U.reshape(-1)
        return 0.5 * x @ (H_r + H_a) @ x + (g_r + g_a) @ x

    U0 = np.zeros((N, problem.robot.n_u))
    for _ in range(3):
        U = rng.normal(0, 1, U0.shape)
        assert condensed(U) - condensed(U0) == pytest.approx(direct(U) - direct(U0), rel=1e-9, abs=1e-9)


def test_condensed_pitch_cost_equals_direct_sum(nav_problem):
    """½UᵀHU + gᵀU of the pitch-regulation cost equals ½ Σ_{i=1..N} ‖η^{k+i} − η*‖²_W on rolled-out predictions."""
    ctrl, state = _advance(nav_problem, 10)
    plan = ctrl.plan(0.2, state)
    cfg, N, n_u = nav_problem.config, nav_problem.config.horizon, nav_problem.robot.n_u
    eta0 = np.array([state.q[3], state.nu[2]])
    eta_star = plan.tail.eta_star
    assert eta_star[0] == pytest.approx(plan.tail.phi_star) and eta_star[1] == 0.0
    rng = np.random.default_rng(2)
    U0 = np.zeros((N, n_u))

    def direct(U: np.ndarray, w: np.ndarray) -> float:
        traj = rollout(state.q, state.nu, U, plan.model, cfg.delta_p)
        e = np.column_stack([traj.q[1:, 3], traj.nu[1:, 2]]) - eta_star  # i = 1..N
        return 0.5 * float(np.sum(w * e * e))

    def condensed(U: np.ndarray, H: np.ndarray, g: np.ndarray) -> float:
        x = U.reshape(-1)
        return 0.5 * x @ H @ x + g @ x

    for weight in (3.0, np.array([2.0, 0.5])):
        H, g = pitch_cost(plan.model, eta0, eta_star, weight)
        w = np.broadcast_to(weight, (2,))
        for _ in range(3):
            U = rng.normal(0, 1, U0.shape)
            expected = direct(U, w) - direct(U0, w)
            assert condensed(U, H, g) - condensed(U0, H, g) == pytest.approx(expected, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(H, H.T, atol=1e-9)


def test_pitch_weight_zero_is_the_papers_qp(nav_problem):
    """W_pitch = 0 (the default) leaves the QP as it was; W_pitch > 0 adds exactly the pitch term."""
    import dataclasses

    ctrl, state = _advance(nav_problem, 10)
    assert nav_problem.config.W_pitch == 0.0
    base = ISMPC(nav_problem.robot, nav_problem.task, nav_problem.reference, nav_problem.config)
    reg = ISMPC(
        nav_problem.robot, nav_problem.task, nav_problem.reference, dataclasses.replace(nav_problem.config, W_pitch=5.0)
    )
    base._previous = reg._previous = ctrl._previous
    p0, p1 = base.plan(0.2, state), reg.plan(0.2, state)
    n = nav_problem.config.horizon * nav_problem.robot.n_u
    H_p, g_p = pitch_cost(p0.model, np.array([state.q[3], state.nu[2]]), p0.tail.eta_star, 5.0)
    np.testing.assert_allclose(p1.qp.H[:n, :n] - p0.qp.H[:n, :n], H_p, atol=1e-9)
    np.testing.assert_allclose(p1.qp.g[:n] - p0.qp.g[:n], g_p, atol=1e-9)


def test_failed_qp_falls_back_on_shifted_solution(nav_problem):
    """A backend that fails does not crash the loop: it is counted and the previous plan is reused."""
    ctrl, state = _advance(nav_problem, 10)
    previous_U = ctrl.last_plan.U
    registry.register_backend("always-fails", lambda qp, warm: QPResult(None, "infeasible"))
    try:
        import dataclasses

        failing = ISMPC(
            nav_problem.robot,
            nav_problem.task,
            nav_problem.reference,
            dataclasses.replace(nav_problem.config, solver="always-fails"),
        )
        failing._previous = ctrl._previous
        plan = failing.plan(0.2, state)
        assert not plan.qp_ok and failing.qp_failures == 1
        # the shifted previous plan (eq. (8) on the δ_p grid), projected on the stability row (13)
        cfg = nav_problem.config
        shifted = auxiliary_trajectory(state.q, state.nu, ctrl._previous, cfg.dt / cfg.delta_p).u
        assert np.array_equal(ctrl._previous.u, previous_U)
        A, b = plan.qp.A[:, : plan.U.size], plan.qp.b
        np.testing.assert_allclose(A @ plan.U.reshape(-1), b, atol=1e-8)
        step = (plan.U - shifted).reshape(-1) * np.tile(nav_problem.config.W_u, plan.U.shape[0])
        np.testing.assert_allclose(step, (step @ A[0]) / (A[0] @ A[0]) * A[0], atol=1e-9)
        assert np.all(np.abs(plan.tau) <= nav_problem.robot.tau_limit)
    finally:
        registry._DIRECT.pop("always-fails", None)


def test_unknown_solver_lists_installed(nav_problem):
    import dataclasses

    from wipmpc.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="daqp"):
        ISMPC(
            nav_problem.robot,
            nav_problem.task,
            nav_problem.reference,
            dataclasses.replace(nav_problem.config, solver="nope"),
        )


def test_the_step_time_covers_the_whole_call(nav_problem):
    """Plan.timing_ms["total"] is the whole plan() call: the estimator's update and every phase are in it.

    The estimator's update ran before the clock started (0.4-0.6 ms of a 2-2.8 ms step were missing
    from ``wipmpc bench``); now it is its own phase and the total is measured around the call.
    """
    import time

    p = nav_problem
    ctrl = ISMPC(p.robot, p.task, p.reference, p.config)
    assert ctrl.estimator is not None
    state, dt = p.initial_state, p.config.dt
    for k in range(6):
        t0 = time.perf_counter()
        plan = ctrl.plan(k * dt, state)
        wall_ms = 1e3 * (time.perf_counter() - t0)
        state = RobotState(q=plan.prediction.q[1], nu=plan.prediction.nu[1])
        phases = sum(plan.timing_ms[key] for key in ("estimation", "linearization", "build", "solve"))
        assert phases <= plan.timing_ms["total"] <= wall_ms
    assert ctrl.estimator.updates > 0  # the estimator did run inside the timed calls
