"""The torque-margin-aware preferred posture of L_a (``[mpc] posture_margin``, :mod:`wipmpc.ismpc.posture`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.ismpc.posture import PostureMargin, TorqueMarginPosture
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario


@pytest.fixture(scope="module")
def helix():
    return build_problem(load_scenario("helix"))


def _posture(problem, share=0.7):
    cfg = problem.config
    pitch = BatchPitchDynamics(problem.robot)
    return TorqueMarginPosture(
        problem.robot, problem.task, pitch, cfg.q_a_preferred, cfg.W_p, PostureMargin(share=share), cfg.dt
    )


def _arm_up(problem):
    q = problem.initial_state.q.copy()
    q[4:6] = [1.6, 0.1]  # the right arm forward, about where nominal helix holds it
    return q


def _gravity(problem, q):
    robot = problem.robot
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), robot.pin_configuration(q))
    return np.asarray(g)[robot.idx_v_a]


def test_load_scale_from_the_disturbance_estimate(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    w = np.zeros(helix.robot.nv)
    w[3:] = (1 - 1.2) * _gravity(helix, q)  # ŵ of links 1.2 times heavier: w = (1 − s) g
    posture.update(q, w, _times(helix, 0.0), helix.reference.evaluate)
    assert posture.scale == pytest.approx(1.2, abs=1e-9)


def _times(problem, t):
    """The stage times of L_a at t_k = t: t + i δ_p, i = 0..N−1."""
    cfg = problem.config
    return t + cfg.delta_p * np.arange(cfg.horizon)


def test_nominal_load_leaves_the_preferred_posture(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    for k in range(20):
        out = posture.update(q, np.zeros(helix.robot.nv), _times(helix, 0.02 * k), helix.reference.evaluate)
    assert posture.beta == 0.0
    np.testing.assert_array_equal(out, helix.config.q_a_preferred)  # one posture for every stage


def test_heavier_links_bend_the_preferred_elbow_to_a_posture_with_margin(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    w = np.zeros(helix.robot.nv)
    w[3:] = (1 - 1.2) * _gravity(helix, q)
    times = _times(helix, 0.0)
    for _ in range(50):
        out = posture.update(q, w, times, helix.reference.evaluate)
    assert posture.beta == 1.0
    assert out.shape == (helix.config.horizon, helix.robot.n_a)  # one posture per stage
    assert posture.utilization(posture.p0) > 0.97  # the straight arm L_a asks for: at the limit
    assert posture.utilization(posture.p1) < 0.75  # the shifted posture: within μ (+ the hinge's slack)
    assert np.all(out[:, 1] - helix.config.q_a_preferred[1] > 0.3)  # the right elbow bent at every stage


def test_each_grid_point_reaches_its_own_target_and_the_stages_interpolate_them(helix):
    """The grid covers the stage times; at each grid time q¹ puts the hand on r_d(that time), and a stage at a
    grid time gets exactly q_pref + β (q¹_a − q⁰_a) of that point (in between: linear interpolation)."""
    posture = _posture(helix)
    q = _arm_up(helix)
    w = np.zeros(helix.robot.nv)
    w[3:] = (1 - 1.2) * _gravity(helix, q)
    spacing = posture.s.period_steps * helix.config.dt
    times = np.arange(helix.config.horizon) * spacing / 2  # every other stage on a grid time
    for _ in range(60):
        out = posture.update(q, w, times, helix.reference.evaluate)
    grid = posture._grid
    assert sorted(grid) == list(range(0, round(times[-1] / spacing) + 1))  # the last stage on a grid time
    for j, pt in grid.items():
        assert pt.p1 is not None
        h1, _ = helix.task.values_and_jacobians(posture._q(pt.p1)[None])
        r_d = helix.reference.evaluate(np.array([j * spacing]))[0][0]
        assert np.linalg.norm(h1[0] - r_d) < 0.01
    for i in range(0, times.size, 2):
        pt = grid[i // 2]
        np.testing.assert_allclose(out[i], helix.config.q_a_preferred + posture.beta * (pt.p1 - pt.p0)[3:], atol=1e-12)
    mid = 0.5 * (out[0] + out[2])
    np.testing.assert_allclose(out[1], mid, atol=1e-12)
    # the points along the turn differ: one posture per stage, not the end of the horizon's for all
    assert np.ptp(out, axis=0).max() > 0.02


def test_per_stage_preference_enters_the_arm_cost_stage_by_stage(helix):
    """CondensedCost's gradient with q_pref per stage equals arm_cost's, and a constant per-stage array equals
    the one-posture form."""
    from wipmpc.ismpc.cost import CondensedCost, arm_cost, input_cost

    cfg = helix.config
    N, n_u, n_a = cfg.horizon, helix.robot.n_u, helix.robot.n_a
    rng = np.random.default_rng(3)
    q_a0, v_a0 = rng.normal(size=n_a), rng.normal(size=n_a)
    pref = rng.normal(size=(N, n_a))
    cost = CondensedCost(N, n_u, cfg)
    zeros = dict(
        J=np.zeros((N, 3, 3 + n_a)),
        h=np.zeros((N, 3)),
        v_phi_bar=np.zeros(N),
        r_d=np.zeros((N, 3)),
        r_d_dot=np.zeros((N, 3)),
        nu_lin0=np.zeros(2 + n_a),
        q_a0=q_a0,
        v_a0=v_a0,
    )
    H, g = cost.update(**zeros, q_a_preferred=pref)
    H_a, g_a = arm_cost(q_a0, v_a0, N, n_u, cfg, pref)
    np.testing.assert_allclose(H, H_a + input_cost(N, cfg), atol=1e-12)
    np.testing.assert_allclose(g, g_a, atol=1e-12)
    const = np.tile(pref[0], (N, 1))
    np.testing.assert_allclose(
        cost.update(**zeros, q_a_preferred=const)[1], cost.update(**zeros, q_a_preferred=pref[0])[1], atol=1e-12
    )
    # and the per-stage term is the stage's: moving q_pref,i changes L_a's gradient like arm_cost's
    direct = arm_cost(q_a0, v_a0, N, n_u, cfg, pref)[1] - arm_cost(q_a0, v_a0, N, n_u, cfg, const)[1]
    np.testing.assert_allclose(g - cost.update(**zeros, q_a_preferred=const)[1], direct, atol=1e-12)


def test_on_by_default_for_a_hand_task_and_in_the_controller(helix):
    from wipmpc.ismpc.config import ISMPCConfig
    from wipmpc.ismpc.posture import DEFAULT_SHARE

    assert helix.config.posture_margin == DEFAULT_SHARE == 0.7
    assert build_problem(load_scenario("navigation-sine")).config.posture_margin == 0.0  # a ground task
    assert ISMPCConfig().posture_margin == 0.0
    from wipmpc.ismpc.budget import StepBudget
    from wipmpc.ismpc.controller import ISMPC

    # no CPU budget: on a loaded machine the first step of helix can spend its 10 ms before the solve
    cfg = dataclasses.replace(helix.config, posture_margin=0.7, torque_configuration=True, step_budget=StepBudget())
    controller = ISMPC(helix.robot, helix.task, helix.reference, cfg)
    assert controller.posture is not None
    plan = controller.plan(0.0, helix.initial_state)
    assert plan.qp_ok


def test_one_posture_per_stage_tracks_hand_circle_under_heavier_links():
    """Masses × 1.13, inertias × 0.90 and 0.19 kg in the left hand (campaign run #119 without its noise and
    push), reduced plant: with the end of the horizon's posture for every stage the elbow saturated at the
    bottom of the circle and the hand lagged (37.9 mm RMS after 5 s); with one posture per stage 26.0 mm."""
    from wipmpc.run import run_scenario

    run = run_scenario("hand-circle", mass_scale=1.1313, inertia_scale=0.9005, payload_kg=0.19333, payload_frame="left")
    s = run.summary.to_dict()
    assert s["status"] in ("ok", "off-track"), s["message"]  # it stays up
    assert s["tracking_error_m"]["rms_after_transient"] < 0.030
