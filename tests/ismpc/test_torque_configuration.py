"""The torque rows (15) linearized in the state (``torque_configuration``, on by default in a scenario)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.prediction import auxiliary_trajectory
from wipmpc.problem import build_problem
from wipmpc.robot.description import load_robot
from wipmpc.scenarios.schema import load_scenario


def _tau(lin, u):
    return np.einsum("kij,kj->ki", lin.Psi_inv, u) - lin.Psi_inv_alpha


def test_state_derivative_of_the_torque_map_matches_finite_differences():
    robot = load_robot("alter_ego")
    pitch = BatchPitchDynamics(robot)
    rng = np.random.default_rng(0)
    K = 3
    q = np.zeros((K, robot.nq))
    q[:, 3] = 0.05
    q[:, 4:] = rng.uniform(0, 1.5, (K, robot.n_a))
    nu = rng.normal(0, 0.3, (K, robot.nv))
    u = rng.normal(0, 1, (K, robot.n_u))
    pitch.set_disturbance(rng.normal(0, 1, robot.nv))
    D = pitch.linearize_many(q, nu, u, True).dtau_dqa
    cols = [(0, 3)] + [(0, 4 + a) for a in range(robot.n_a)] + [(1, b) for b in range(robot.nv)]
    assert D.shape == (K, robot.n_u, len(cols))
    e = 1e-6
    for c, (which, idx) in enumerate(cols):
        plus, minus = [q.copy(), nu.copy()], [q.copy(), nu.copy()]
        plus[which][:, idx] += e
        minus[which][:, idx] -= e
        fd = (_tau(pitch.linearize_many(*plus, u), u) - _tau(pitch.linearize_many(*minus, u), u)) / (2 * e)
        np.testing.assert_allclose(D[:, :, c], fd, atol=1e-6)


def _helix_along_its_plans(steps: int):
    """helix with the torque rows in the state, each step started from the last plan's x^{k+1}.

    No estimator: states taken from the plans are not the measurements its latency identification
    expects (the plan's sample 1 is δ_p ahead, not δ), and a delay it settled on would start the
    plan from another x^k.
    """
    problem = build_problem(load_scenario("helix"))
    cfg = dataclasses.replace(problem.config, torque_configuration=True, estimator=None)
    controller = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    state = problem.initial_state
    for k in range(steps):
        plan = controller.plan(0.02 * k, state)
        state = RobotState(q=plan.prediction.q[1].copy(), nu=plan.prediction.nu[1].copy())
    return problem, cfg, controller, state, plan


def test_torque_rows_follow_the_predicted_state():
    """z^{k+i} = Z_i U + z_0 is the roll-out of U, and the rows are (15) plus ∂τ_a/∂z (z − z̄)."""
    problem, cfg, controller, state, plan = _helix_along_its_plans(30)
    previous = controller.previous
    aux = auxiliary_trajectory(state.q, state.nu, previous, 1.0 if cfg.stage_dt is None else cfg.dt / cfg.stage_dt)
    previous_aux = (aux.q, aux.nu)
    plan = controller.plan(0.6, state)
    b = controller._builder
    N, n_u = plan.U.shape
    cols = b._z_cols  # z = (q_a, v, ω, v_a): the pitch is left out
    z = np.einsum("izc,c->iz", b._Z_cols, plan.U.reshape(-1)) + b._z0[:, cols]
    pred = plan.prediction
    z_pred = np.concatenate([pred.q[:N, 3:4], pred.q[:N, 4:], pred.nu[:N]], axis=1)[:, cols]
    np.testing.assert_allclose(z, z_pred, atol=1e-9)
    # the QP's torques (rows of the full QP) against the exact torque map along the prediction
    qp = plan.qp
    n = N * n_u
    G = qp.G.toarray() if hasattr(qp.G, "toarray") else qp.G
    tau_qp = (G[:n, :n] @ plan.U.reshape(-1) - (qp.h[:n] - np.tile(problem.robot.tau_limit, N))).reshape(N, n_u)
    tau_frozen = np.einsum("kij,kj->ki", plan.model.Psi_inv, plan.U) - plan.model.Psi_inv_alpha
    # every row: (15) plus ∂τ/∂z (z − z̄), z = (q_a, ν) without the pitch
    q_bar, nu_bar = previous_aux
    D = plan.model.dtau_dqa[:, :, cols]
    z_bar = np.concatenate([q_bar[:N, 3:4], q_bar[:N, 4:], nu_bar[:N]], axis=1)[:, cols]
    np.testing.assert_allclose(tau_qp, tau_frozen + np.einsum("kuz,kz->ku", D, z_pred - z_bar), atol=1e-9)
    # eq. (17): the first stage is the frozen map (q̄^k = q^k)
    np.testing.assert_allclose(tau_qp[0], tau_frozen[0], atol=1e-9)


def test_on_by_default_for_a_task_that_moves_the_arms():
    """Unset: on for the hand tasks, the paper's rows (15) on a ground task without joint friction (with it:
    tests/ismpc/test_pitch_coupling.py), on the sparse formulation, in a library ISMPCConfig, or set false."""
    import dataclasses as dc

    assert build_problem(load_scenario("helix")).config.torque_configuration
    assert build_problem(load_scenario("hand-circle")).config.torque_configuration
    assert not build_problem(load_scenario("navigation-sine")).config.torque_configuration
    sparse = load_scenario("helix").with_overrides(mpc={"formulation": "sparse", "solver": "piqp"})
    assert not build_problem(sparse).config.torque_configuration
    off = load_scenario("helix")
    off = dc.replace(off, mpc=dc.replace(off.mpc, torque_configuration=False))
    assert not build_problem(off).config.torque_configuration
    assert not ISMPCConfig().torque_configuration


def test_heavier_arms_track_with_the_default_and_not_with_the_paper_rows():
    """helix, links × 1.15 on the reduced plant: the rows (15) at the auxiliary trajectory do not see that
    bending the elbow unloads it (the elbow sits at its 1.1 N·m limit, the hand 0.27 m off); with the rows in
    the state and the posture margin (the default for a hand task) the run tracks within nominal + 5 mm."""
    from wipmpc.run import run_scenario

    scenario = load_scenario("helix")
    paper = dataclasses.replace(scenario, mpc=dataclasses.replace(scenario.mpc, torque_configuration=False))
    paper = dataclasses.replace(paper, mpc=dataclasses.replace(paper.mpc, posture_margin=0.0))
    rms = {}
    for key, sc in (("default", scenario), ("paper", paper)):
        s = run_scenario(sc, mass_scale=1.15, inertia_scale=1.15).summary
        rms[key] = s.tracking_error_m.rms_after_transient
        assert s.status == ("ok" if key == "default" else "off-track"), (key, s.message)
    assert rms["default"] < 0.0018 + 0.005 and rms["paper"] > 0.1, rms


def test_controller_equals_the_oracle_with_both_options_on_a_heavier_plant():
    """Lockstep with the stage-by-stage oracle (tests/oracles.py): configuration-aware rows and the
    torque-margin posture, on a plant with links 1.2 times heavier (so that the posture shifts)."""
    from oracles import lockstep

    from wipmpc.robot.perturb import perturb_robot
    from wipmpc.robot.perturbation import ModelPerturbation

    problem = build_problem(load_scenario("helix"))
    from wipmpc.ismpc.budget import StepBudget

    # no CPU budget: the comparison must not depend on the machine's load (a first step over it skips the solve)
    base = dataclasses.replace(problem.config, torque_configuration=True, posture_margin=0.7, step_budget=StepBudget())
    heavy = perturb_robot(problem.robot, ModelPerturbation(mass_scale=1.2), "test")
    configs = {"reference": dataclasses.replace(base, solver="quadprog"), "fast": base}
    plans = lockstep(problem, configs, steps=80, plant_robot=heavy)
    for ref, fast in zip(plans["reference"], plans["fast"]):
        assert ref.qp_ok and fast.qp_ok, (ref.qp_status, fast.qp_status)
        np.testing.assert_allclose(fast.U, ref.U, rtol=1e-5, atol=1e-5)  # the oracle differentiates numerically
        np.testing.assert_allclose(fast.tau_commanded, ref.tau_commanded, rtol=1e-5, atol=1e-6)
    last = plans["fast"][-1]
    assert last.qp.max_violation(last.qp_solution) < 1e-7


def test_torque_rows_on_their_pattern_equal_the_dense_product():
    """T as _torque_configuration_rows gathers it equals blockdiag(Ψ̄⁻¹) + D Z, on random D."""
    _, _, controller, state, plan = _helix_along_its_plans(5)
    b = controller._builder
    N, n_u = plan.U.shape
    rng = np.random.default_rng(1)
    model = dataclasses.replace(
        plan.model,
        dtau_dqa=rng.normal(size=plan.model.dtau_dqa.shape),
        Psi_inv=rng.normal(size=plan.model.Psi_inv.shape),
    )
    stage = dataclasses.make_dataclass("Stage", ["model", "q", "nu", "q_bar", "nu_bar"])(
        model, state.q, state.nu, plan.prediction.q[:N], plan.prediction.nu[:N]
    )
    T, _ = b._torque_configuration_rows(stage)
    dense = (model.dtau_dqa[:, :, b._z_cols] @ b._Z_cols).reshape(N, n_u, N, n_u)
    idx = np.arange(N)
    dense[idx, :, idx, :] += model.Psi_inv
    n = N * n_u
    G = b._G
    sparse_T = scipy.sparse.csr_matrix((T, G.indices[: T.size], G.indptr[: n + 1]), shape=(n, n)).toarray()
    np.testing.assert_allclose(sparse_T, dense.reshape(n, n), rtol=1e-13, atol=1e-13)
    assert np.all(dense.reshape(n, n)[sparse_T == 0] == 0)  # nothing outside the pattern


@pytest.mark.parametrize("scenario", ["helix", "navigation-sine"])  # T lower block-triangular / block-diagonal
def test_row_products_from_the_blocks_equal_the_stacked_matrix(scenario):
    """QP.G_times (T x, −T x, C x from the builder's blocks) gives the numbers of G @ x exactly, every step."""
    problem = build_problem(load_scenario(scenario))
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    builder, build = controller._builder, controller._builder.build
    seen = []

    def checked(stage):
        problem_k = build(stage)
        qp = problem_k.qp
        x = np.random.default_rng(len(seen)).normal(size=qp.H.shape[0])
        seen.append(np.array_equal(qp.G_times(x), qp.G @ x))
        return problem_k

    builder.build = checked
    state = problem.initial_state
    for k in range(4):
        plan = controller.plan(0.02 * k, state)
        state = RobotState(q=plan.prediction.q[1].copy(), nu=plan.prediction.nu[1].copy())
    assert seen and all(seen)
