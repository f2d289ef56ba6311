"""The controller computes what the straightforward construction of ``oracles.py`` computes.

Piece by piece ("batched equals per-sample", "update equals rebuild") and end to end (the same
QP solutions on the same states).

No timing is asserted here; the figures live in ``wipmpc bench`` and docs/PERFORMANCE.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from conftest import paper_rows, random_state
from oracles import lockstep, task_cost
from oracles import rollout as rollout_per_stage
from oracles import stability_row as stability_row_per_stage

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics, PitchDynamics
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.cost import CondensedCost, arm_cost, input_cost
from wipmpc.ismpc.prediction import (
    HorizonModel,
    rollout,
    zoh_closed_form,
    zoh_discretize,
)
from wipmpc.ismpc.stability import stability_row, terminal_pitch, terminal_pitch_closed_form
from wipmpc.ismpc.state_limits import LimitRowsBuilder, limit_rows
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.solvers.registry import available_solvers

SCENARIOS = ["navigation-sine", "helix"]


@pytest.fixture(scope="module", params=SCENARIOS)
def problem(request):
    return build_problem(load_scenario(request.param))


# --- pieces -------------------------------------------------------------------------------------


def test_batched_linearization_equals_per_sample(robot):
    rng = np.random.default_rng(0)
    batch = BatchPitchDynamics(robot)
    single = PitchDynamics(robot)
    states = [random_state(rng, robot) for _ in range(12)]
    q = np.array([s[0] for s in states])
    nu = np.array([s[1] for s in states])
    u = rng.normal(size=(12, robot.n_u))
    stacked = batch.linearize_many(q, nu, u)
    for k in range(12):
        ref = single.linearize(q[k], nu[k], u[k])
        for name in ("A", "B", "f_value", "f_bar", "Psi_inv", "Psi_inv_alpha"):
            np.testing.assert_allclose(getattr(stacked, name)[k], getattr(ref, name), rtol=1e-12, atol=1e-12)
    assert batch.equilibrium_pitch_fast(q[0]) == pytest.approx(single.equilibrium_pitch(q[0]), abs=1e-14)


def test_closed_form_zoh_equals_van_loan():
    rng = np.random.default_rng(1)
    K = 400
    A = np.zeros((K, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = rng.uniform(-80.0, 80.0, K)  # negative: complex eigenvalues (the expm fallback)
    A[:, 1, 1] = rng.uniform(-5.0, 5.0, K)
    A[0] = [[0.0, 1.0], [0.0, 0.0]]  # double integrator: repeated zero eigenvalue
    A[1] = [[0.0, 1.0], [1e-9, 0.0]]  # nearly repeated
    A[2] = [[0.0, 1.0], [50.0, 0.0]]  # det ≠ 0, one eigenvalue of each sign
    A[3] = rng.normal(size=(2, 2))  # not companion form
    Phi, Gamma = zoh_closed_form(A, 0.02)
    Phi_ref, Gamma_ref = zoh_discretize(A, 0.02)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Gamma, Gamma_ref, rtol=1e-12, atol=1e-16)


def _model(rng: np.random.Generator, N: int, n_u: int) -> HorizonModel:
    A = np.zeros((N, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = rng.uniform(20.0, 60.0, N)
    A[:, 1, 1] = rng.uniform(-1.0, 1.0, N)
    B = np.zeros((N, 2, n_u))
    B[:, 1] = rng.normal(size=(N, n_u))
    f_bar = np.zeros((N, 2))
    f_bar[:, 1] = rng.normal(size=N)
    Phi, Gamma = zoh_discretize(A, 0.02)
    Psi_inv = rng.normal(size=(N, n_u, n_u)) + 3 * np.eye(n_u)
    return HorizonModel(A, B, f_bar, Phi, Gamma, Psi_inv, rng.normal(size=(N, n_u)))


def test_rollout_and_stability_row_equal_the_per_stage_construction(robot):
    rng = np.random.default_rng(2)
    N = 25
    model = _model(rng, N, robot.n_u)
    q0, nu0 = random_state(rng, robot)
    U = rng.normal(size=(N, robot.n_u))
    ref, fast = rollout_per_stage(q0, nu0, U, model, 0.02), rollout(q0, nu0, U, model, 0.02)
    np.testing.assert_allclose(fast.q, ref.q, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.nu, ref.nu, rtol=1e-12, atol=1e-12)
    pitch = BatchPitchDynamics(robot)
    tail = terminal_pitch(pitch, q0)
    row, rhs = stability_row_per_stage(model, np.array([q0[3], nu0[2]]), tail)
    row_f, rhs_f = stability_row(model, np.array([q0[3], nu0[2]]), tail)
    np.testing.assert_allclose(row_f, row, rtol=1e-12, atol=1e-12)
    assert rhs_f == pytest.approx(rhs, rel=1e-12, abs=1e-12)


def test_closed_form_tail_equals_eigendecomposition(robot):
    rng = np.random.default_rng(3)
    pitch = BatchPitchDynamics(robot)
    for _ in range(5):
        q, _ = random_state(rng, robot)
        ref = terminal_pitch(pitch, q)
        q_star = q.copy()
        q_star[3] = ref.phi_star
        lin = pitch.linearize_many(q_star[None], np.zeros((1, robot.nv)), np.zeros((1, robot.n_u)))
        fast = terminal_pitch_closed_form(pitch, ref.phi_star, lin.A[0], lin.f_value[0], q_star)
        assert fast.lambda_u == pytest.approx(ref.lambda_u, rel=1e-12)
        np.testing.assert_allclose(fast.w, ref.w, rtol=1e-10)
        assert fast.eta_u_target == pytest.approx(ref.eta_u_target, rel=1e-10, abs=1e-12)


def test_condensed_cost_update_equals_rebuild(problem):
    """The cost built once and updated per step equals input_cost + task_cost + arm_cost."""
    cfg, robot, m = problem.config, problem.robot, problem.task.dim
    N = cfg.horizon
    cost = CondensedCost(N, robot.n_u, cfg)
    rng = np.random.default_rng(4)
    for _ in range(3):
        J = rng.normal(size=(N, m, robot.nv))
        h, r_d, r_d_dot = (rng.normal(size=(N, m)) for _ in range(3))
        v_phi, nu_lin0 = rng.normal(size=N), rng.normal(size=robot.n_u)
        q_a0, v_a0 = rng.normal(size=robot.n_a), rng.normal(size=robot.n_a)
        H, g = cost.update(J, h, v_phi, r_d, r_d_dot, nu_lin0, q_a0, v_a0)
        H_r, g_r = task_cost(J, h, v_phi, r_d, r_d_dot, nu_lin0, cfg)
        H_a, g_a = arm_cost(q_a0, v_a0, N, robot.n_u, cfg)
        np.testing.assert_allclose(H, input_cost(N, cfg) + H_r + H_a, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(g, g_r + g_a, rtol=1e-12, atol=1e-10)


def test_limit_rows_builder_equals_limit_rows(problem, robot):
    cfg = problem.config
    assert cfg.state_limits is not None
    builder = LimitRowsBuilder(cfg.state_limits, cfg.horizon, cfg.dt, robot.nq, robot.nv, robot.actuated_names)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, nu = random_state(rng, robot)
        ref = limit_rows(cfg.state_limits, q, nu, cfg.horizon, cfg.dt, robot.actuated_names)
        np.testing.assert_array_equal(builder.C, ref.C)
        np.testing.assert_array_equal(builder.P, ref.P)
        np.testing.assert_allclose(builder.rhs(q, nu), ref.d, rtol=1e-13, atol=1e-12)
        assert builder.names == ref.names


# --- end to end ---------------------------------------------------------------------------------


def _every_path(base):
    """The oracle (quadprog), the controller (daqp) and, if PIQP is there, the sparse formulation."""
    configs = {
        "reference": dataclasses.replace(base, solver="quadprog"),
        "fast": dataclasses.replace(base, solver="daqp"),
    }
    if "piqp" in available_solvers():
        configs["sparse"] = dataclasses.replace(base, formulation="sparse", solver="piqp")
    return configs


FAST_VARIANTS = {
    "daqp": {"solver": "daqp"},
    "quadprog": {"solver": "quadprog"},
    "daqp, all rows (w-variables)": {"solver": "daqp", "lazy_rows": False},
    "quadprog, all rows": {"solver": "quadprog", "lazy_rows": False},
}


@pytest.mark.parametrize("variant", sorted(FAST_VARIANTS))
def test_controller_plans_equal_the_oracle_on_the_same_states(problem, variant):
    """Same states, same auxiliary trajectories: the same QP solutions, so the same torques."""
    ref_cfg = dataclasses.replace(problem.config, solver="quadprog")
    fast_cfg = dataclasses.replace(problem.config, **FAST_VARIANTS[variant])
    plans = lockstep(problem, {"reference": ref_cfg, "fast": fast_cfg}, steps=40)
    for ref, fast in zip(plans["reference"], plans["fast"]):
        assert ref.qp_ok and fast.qp_ok
        np.testing.assert_allclose(fast.U, ref.U, rtol=0, atol=1e-8)
        np.testing.assert_allclose(fast.tau_commanded, ref.tau_commanded, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.slack, ref.slack, atol=1e-8)
        np.testing.assert_allclose(fast.prediction.q, ref.prediction.q, atol=1e-8)
        assert fast.tail.eta_u_target == pytest.approx(ref.tail.eta_u_target, abs=1e-10)
    # the QP on record is the reference layout, and the solution satisfies it
    last = plans["fast"][-1]
    assert last.qp.max_violation(last.qp_solution) < 1e-7
    ref_qp = plans["reference"][-1].qp
    np.testing.assert_allclose(last.qp.H, ref_qp.H, rtol=1e-10, atol=1e-10)


def test_sparse_formulation_equals_condensed(problem):
    """The non-condensed QP has the same minimizer (PIQP is an interior-point solver: its tolerance)."""
    if "piqp" not in available_solvers():
        pytest.skip("piqp not installed")
    ref_cfg = dataclasses.replace(paper_rows(problem.config), solver="quadprog")  # what the sparse QP builds
    sparse_cfg = dataclasses.replace(paper_rows(problem.config), formulation="sparse", solver="piqp")
    plans = lockstep(problem, {"reference": ref_cfg, "sparse": sparse_cfg}, steps=30)
    for ref, sp in zip(plans["reference"], plans["sparse"]):
        assert ref.qp_ok and sp.qp_ok
        np.testing.assert_allclose(sp.U, ref.U, atol=1e-6)
        np.testing.assert_allclose(sp.tau_commanded, ref.tau_commanded, atol=1e-7)
    last = plans["sparse"][-1]
    assert last.qp.max_violation(last.qp_solution) < 1e-6


def test_binding_state_limits_same_on_every_path():
    """A speed limit below the reference speed: the soft path (slacks > 0) agrees across paths."""
    scenario = load_scenario("navigation-sine")
    problem = build_problem(scenario)
    limits = dataclasses.replace(problem.config.state_limits, v_max=0.2, slack_linear=1.0)
    base = paper_rows(dataclasses.replace(problem.config, state_limits=limits))
    problem = dataclasses.replace(problem, config=base)
    configs = _every_path(base)
    plans = lockstep(problem, configs, steps=60)
    assert max(p.slack.max() for p in plans["reference"]) > 1e-3  # the soft path was taken
    for k, ref in enumerate(plans["reference"]):
        np.testing.assert_allclose(plans["fast"][k].tau_commanded, ref.tau_commanded, atol=1e-8)
        np.testing.assert_allclose(plans["fast"][k].slack, ref.slack, atol=1e-8)
        if "sparse" in plans:
            # PIQP's interior-point tolerance, carried over 60 steps of separate histories
            np.testing.assert_allclose(plans["sparse"][k].tau_commanded, ref.tau_commanded, atol=3e-5)
            np.testing.assert_allclose(plans["sparse"][k].slack, ref.slack, atol=1e-6)


def test_default_config_is_condensed_with_constraint_generation(problem):
    assert problem.config.formulation == "condensed" and problem.config.lazy_rows


def test_block_diagonal_change_of_variables(problem):
    """w = Ψ̄⁻¹u: the w-QP is DᵀHD, Dᵀg, A D with D = diag(Ψ̄_i), and torque rows become bounds."""
    cfg = dataclasses.replace(paper_rows(problem.config), solver="daqp", lazy_rows=False)  # w needs (15) as bounds
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    plant = ReducedModelPlant(problem.robot)
    plant.reset(problem.initial_state)
    state = plant.state
    for k in range(5):
        plan = ctrl.plan(k * cfg.dt, state)
        state = plant.step(plan.tau, cfg.dt)
    previous = ctrl.previous
    assert ctrl._builder.bounds  # DAQP sees every row: the torque limits as bounds on w
    ctrl.restore(previous)
    plan = ctrl.plan(5 * cfg.dt, state)
    Psi = np.linalg.inv(plan.model.Psi_inv)
    D = scipy.linalg.block_diag(*Psi)
    full = plan.qp  # over (U, s)
    n = D.shape[0]
    x = plan.qp_solution
    w = np.linalg.solve(D, x[:n])
    tau = w.reshape(-1, problem.robot.n_u) - plan.model.Psi_inv_alpha
    assert np.all(np.abs(tau) <= problem.robot.tau_limit + 1e-9)
    np.testing.assert_allclose(tau[0], plan.tau_commanded, atol=1e-10)
    assert full.max_violation(x) < 1e-7


@pytest.mark.parametrize(("name", "bound"), [("navigation-sine", 0.015), ("helix", 0.025)])
def test_sparse_formulation_closed_loop(name, bound):
    """The paper's figures hold with the non-condensed QP too."""
    if "piqp" not in available_solvers():
        pytest.skip("piqp not installed")
    from wipmpc.run import run_scenario

    s = run_scenario(name, formulation="sparse", solver="piqp").summary
    assert s.status == "ok" and s.qp_failures == 0
    assert s.tracking_error_m.rms_after_transient <= bound
    assert s.torque_limit_violations == 0


def test_pitch_regulation_cost_on_every_path(problem):
    """The optional W_pitch term (the horizon study's baseline) is in the fast and sparse QPs too."""
    base = dataclasses.replace(paper_rows(problem.config), W_pitch=2.0)
    problem = dataclasses.replace(problem, config=base)
    configs = _every_path(base)
    plans = lockstep(problem, configs, steps=20)
    for k, ref in enumerate(plans["reference"]):
        np.testing.assert_allclose(plans["fast"][k].tau_commanded, ref.tau_commanded, atol=1e-9)
        if "sparse" in plans:
            np.testing.assert_allclose(plans["sparse"][k].tau_commanded, ref.tau_commanded, atol=1e-6)
