"""Offset-free IS-MPC (issue 9): the disturbance estimate, its place in the model, joint friction."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from conftest import random_state

from wipmpc.criterion import Criterion
from wipmpc.disturbances import with_overrides
from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics, PitchDynamics
from wipmpc.dynamics.reduced_model import actuation_matrix, dynamics_terms
from wipmpc.errors import ConfigError
from wipmpc.ismpc.estimator import EstimatorConfig, kalman_random_walk, project_onto_lower_bounds, steady_gain
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.robot.description import DATA_DIR, load_robot
from wipmpc.robot.joint_dynamics import write_with_joint_dynamics
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.robustness import true_disturbance
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario, scenario_from_dict

WHEELS = ("right_wheel_joint", "left_wheel_joint")
ARMS = ("right_shoulder_pitch_joint", "right_elbow_joint", "left_shoulder_pitch_joint", "left_elbow_joint")


def _friction_robot(tmp_path, damping=1.5, friction=0.8, modeled=True):
    """ALTER-EGO with wheel damping/friction and a tenth of it on the arm joints."""
    values = {j: (damping, friction) for j in WHEELS} | {j: (0.1 * damping, 0.1 * friction) for j in ARMS}
    return write_with_joint_dynamics(DATA_DIR / "alter_ego.toml", tmp_path, values, model_joint_friction=modeled)


def _run(name="navigation-sine", duration=8.0, estimator=True, robot_file=None, plant="reduced", **overrides):
    """(problem, simulation, summary.json content) of a run through ``run_scenario``."""
    scenario = load_scenario(name)
    if robot_file is not None:
        scenario = dataclasses.replace(scenario, robot=str(robot_file))
    run = run_scenario(scenario, duration=duration, transient=5.0, plant=plant, estimator=estimator, **overrides)
    return run.problem, run.simulation, run.summary.to_dict()


# --- the filter ---------------------------------------------------------------------------------


def test_random_walk_filter_reaches_its_steady_gain_and_a_constant():
    cfg = EstimatorConfig()
    Q, R, P0 = cfg.arrays(3)
    w, P = np.zeros(3), P0
    target = np.array([2.0, -1.0, 0.5])
    for _ in range(100):  # 2 s at δ = 0.02 s
        w, P = kalman_random_walk(w, P, target, Q, R)
    np.testing.assert_allclose(w, target, rtol=0.02)
    P_prior = P + Q
    np.testing.assert_allclose(P_prior / (P_prior + R), steady_gain(Q, R), rtol=1e-3)


def test_base_rows_get_their_own_random_walk():
    """One number for process_noise: with base_process_noise the base and pitch rows (v, ω, v_φ) take it, the
    arm rows process_noise; a list sets every entry itself; by default one Q."""
    Q = EstimatorConfig(base_process_noise=0.1).arrays(7)[0]
    np.testing.assert_array_equal(Q, [0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.01])
    listed = EstimatorConfig(process_noise=(1e-3,) * 7, base_process_noise=0.1).arrays(7)[0]
    np.testing.assert_array_equal(listed, np.full(7, 1e-3))
    np.testing.assert_array_equal(EstimatorConfig().arrays(7)[0], np.full(7, 0.01))
    assert steady_gain(Q[:3], np.ones(3))[0] > 2.5 * steady_gain(Q[3:], np.ones(4))[0]  # a faster base estimate


def test_a_payloads_inertia_is_followed_faster_on_the_base_rows():
    """2 kg in the left hand of navigation-sine: the payload's force follows the base's accelerations, which a
    constant ŵ follows with its lag. With Q = 0.01 on every row (the default): 11.4 mm RMS; with
    base_process_noise = 0.1 on v, ω, v_φ: 9.2 mm; the nominal run is the same either way (1.5 mm). ŵ alone
    (the inertial adaptation, which fits the payload, off)."""
    scenario = load_scenario("navigation-sine")
    fast = dataclasses.replace(scenario.estimator, base_process_noise=0.1)
    runs = {}
    for label, estimator in (("fast", fast), ("slow", scenario.estimator)):
        for payload in (0.0, 2.0):
            s = run_scenario(
                dataclasses.replace(scenario, estimator=estimator), transient=5.0, payload_kg=payload,
                payload_frame="left", plots=False, adaptation=False,
            ).summary.to_dict()  # fmt: skip
            assert s["status"] == "ok", s["message"]
            runs[label, payload] = s["tracking_error_m"]["rms_after_transient"]
    assert runs["fast", 2.0] < runs["slow", 2.0] - 0.0015
    assert abs(runs["fast", 0.0] - runs["slow", 0.0]) < 2e-4


# --- the estimate in the model ------------------------------------------------------------------


def test_disturbance_enters_torque_map_pitch_and_equilibrium(robot):
    """With w set, τ = Ψ⁻¹u − Ψ⁻¹α gives u in M ν̇ + c = Eτ + w, f_η is its pitch row, φ* its rest."""
    rng = np.random.default_rng(5)
    data = robot.model.createData()
    E = actuation_matrix(robot)
    single, batch = PitchDynamics(robot), BatchPitchDynamics(robot)
    rows = np.r_[0, 1, 3 : robot.nv]
    for _ in range(8):
        q, nu = random_state(rng, robot)
        u = rng.normal(0, 1, robot.n_u)
        w = rng.normal(0, 3, robot.nv)
        single.set_disturbance(w)
        batch.set_disturbance(w)
        lin = single.linearize(q, nu, u)
        tau = lin.Psi_inv @ u - lin.Psi_inv_alpha  # eq. (17)
        M, c = dynamics_terms(robot, data, q, nu)
        nu_dot = np.linalg.solve(M, E @ tau - c + w)
        np.testing.assert_allclose(nu_dot[rows], u, atol=1e-9)
        np.testing.assert_allclose(nu_dot[2], lin.f_value[1], atol=1e-9)
        stacked = batch.linearize_many(q[None], nu[None], u[None])
        for name in ("A", "f_bar", "Psi_inv_alpha"):
            np.testing.assert_allclose(getattr(stacked, name)[0], getattr(lin, name), atol=1e-10)
        # φ*: at rest the pitch acceleration vanishes
        q_star = q.copy()
        q_star[3] = batch.equilibrium_pitch_fast(q)
        assert q_star[3] == pytest.approx(single.equilibrium_pitch(q), abs=1e-12)
        rest = single.f_eta(q_star, np.zeros(robot.nv), np.zeros(robot.n_u))
        assert abs(rest[1]) < 1e-9


def test_estimate_converges_within_two_seconds_on_a_constant_disturbance():
    """Robot holding still (set-point) with its torso CoM 3 cm forward: ŵ → the true w in < 2 s (ŵ alone: with
    the inertial adaptation the first moment moves into the model, test_adaptation.py)."""
    problem, result, s = _run("navigation-setpoint", duration=3.0, com_offset=(0.03, 0.0, 0.0), adaptation=False)
    assert s["status"] in ("ok", "off-track")  # balanced (3 s: the set-point is still being reached)
    w = result.log.extra["disturbance"]
    plant_robot = perturb_robot(problem.robot, problem.scenario.disturbances.perturbation)
    true = true_disturbance(problem.robot, plant_robot, result.log)
    k2 = int(round(2.0 / problem.config.dt))
    # the pitch moment of the offset: 12.5 kg x g x 3 cm ≈ 3.7 N·m; within 5 % of it from t = 2 s on
    assert true[k2, 2] > 3.0
    assert np.max(np.abs(w[k2:, 2] - true[k2:, 2])) < 0.05 * abs(true[k2, 2])
    assert s["disturbance_estimate"]["settled_s"] <= 2.0


def test_velocity_noise_sets_r_from_the_mass_matrix(robot):
    """With the sensor's σ_ν, R_i = Σ_j M̄_ij² 2 σ_j²/Δt² (the variance of M̄ (ν₁ − ν₀)/Δt); untold, the same
    at the default σ_ν, capped by the given R."""
    from wipmpc.ismpc.estimator import DisturbanceEstimator

    rng = np.random.default_rng(5)
    sigma = rng.uniform(0.005, 0.02, robot.nv)
    est = DisturbanceEstimator(robot, EstimatorConfig(velocity_noise=tuple(sigma)))
    plain = DisturbanceEstimator(robot, EstimatorConfig(measurement_noise=2.0))
    (q0, nu0), (q1, nu1) = random_state(rng, robot), random_state(rng, robot)
    tau = rng.normal(size=robot.n_u)
    for e in (est, plain):
        e.residual(q0, nu0, tau, q1, nu1, 0.02)
    data = robot.model.createData()
    M = 0.5 * (dynamics_terms(robot, data, q0, nu0)[0] + dynamics_terms(robot, data, q1, nu1)[0])
    expected = (M**2) @ (2 * sigma**2) / 0.02**2
    np.testing.assert_allclose(est.residual_noise(), expected, rtol=1e-9)
    # Monte Carlo: the residual's spread under that velocity noise is what R says
    draws = []
    for _ in range(4000):
        n0, n1 = rng.normal(0, sigma), rng.normal(0, sigma)
        draws.append(M @ ((n1 - n0) / 0.02))
    np.testing.assert_allclose(np.var(draws, axis=0), expected, rtol=0.1)
    # untold: the same variance at the default σ_ν = 0.01, clipped to [measurement_noise_min, measurement_noise]
    # (the base and the pitch keep the upper end, the light arm joints get the lower one)
    untold = (M**2) @ np.full(robot.nv, 2 * 0.01**2) / 0.02**2
    np.testing.assert_allclose(plain.residual_noise(), np.clip(untold, 0.1, 2.0), rtol=1e-9)
    assert np.any(untold > 2.0) and np.any(untold < 0.1)  # both ends bind
    # the filter that estimates the joints' friction too keeps R as given when σ_ν is untold, R from σ_ν if told
    with_friction = DisturbanceEstimator(robot, EstimatorConfig(measurement_noise=2.0, friction=True))
    told_friction = DisturbanceEstimator(robot, EstimatorConfig(velocity_noise=tuple(sigma), friction=True))
    for e in (with_friction, told_friction):
        e.residual(q0, nu0, tau, q1, nu1, 0.02)
    np.testing.assert_allclose(with_friction.friction_filter_noise(), np.full(robot.nv, 2.0))
    np.testing.assert_allclose(told_friction.friction_filter_noise(), expected, rtol=1e-9)


def test_diffuse_prior_catches_an_offset_present_from_the_start():
    """helix with the torso CoM 5 cm forward: lost with the old P₀ = 0.05 (0.5 m RMS), tracked with the default."""
    _, _, s = _run("helix", duration=10.0, com_offset=(0.05, 0.0, 0.0))
    assert s["status"] == "ok" and s["tracking_error_m"]["rms_after_transient"] <= 0.0061 + 0.005


def test_a_known_velocity_noise_keeps_the_estimate_from_feeding_it_back():
    """helix with the default sensor noise on the paper's grid (δ_p = δ, nominal 6.1 mm): off-track with
    R = 1, within nominal + 10 mm with R from σ_ν, at the paper's K = I. (On the files' grid, δ_p = 0.036 s,
    and K = 2 I, both are within 4 mm.) ŵ alone: the inertial adaptation off."""
    base = load_scenario("helix").with_overrides(mpc={"stage_dt": 0.02, "K": 1.0})
    told = dataclasses.replace(base, estimator=dataclasses.replace(base.estimator, velocity_noise=0.01))
    rms = {}
    for key, scenario in (("untold", base), ("told", told)):
        s = run_scenario(scenario, noise=1.0, seed=3, adaptation=False).summary.to_dict()
        rms[key] = s["tracking_error_m"]["rms_after_transient"]
        assert s["status"] in ("ok", "off-track")
    assert rms["told"] <= 0.0061 + 0.01 < rms["untold"], rms


# --- closed loop: offset-free -------------------------------------------------------------------


@pytest.fixture(scope="module")
def nominal_rms():
    return _run()[2]["tracking_error_m"]["rms_after_transient"]


@pytest.mark.parametrize(
    "mismatch",
    [
        {"com_offset": (0.02, 0.0, 0.0)},
        {"com_offset": (-0.04, 0.0, 0.0)},
        {"payload_kg": 1.0},
        {"mass_scale": 1.3, "inertia_scale": 0.7},
    ],
    ids=["com+2cm", "com-4cm", "payload1kg", "mass1.3"],
)
def test_model_error_leaves_no_offset(nominal_rms, mismatch):
    """Within 6 mm of the nominal run (8 s, RMS after 5 s). The 1 kg payload is the largest: 7.0 mm against
    1.5 nominal with the reference feed-forward (``[mpc] reference_feedforward``, on for ground tasks), 7.5
    against 4.0 without it; the feed-forward removes the nominal run's kinematic lag, not the payload's share."""
    _, _, s = _run(**mismatch)
    assert s["status"] == "ok"
    assert s["tracking_error_m"]["rms_after_transient"] <= nominal_rms + 0.006


def test_the_model_gets_the_estimate_after_its_warmup_steps():
    """For the first ``warmup_steps`` updates the model keeps ŵ = 0 while the filter runs; then it gets ŵ."""
    problem, result, _ = _run("navigation-setpoint", duration=0.5, com_offset=(0.03, 0.0, 0.0))
    n = problem.config.estimator.warmup_steps
    assert n == 3  # the default
    w = result.log.extra["disturbance"]  # what each step's model held
    # step 0 has no interval; steps 1..n-1 hold 0 though n-1 updates ran; from step n the model has ŵ
    assert np.all(w[:n] == 0.0)
    assert abs(w[n, 2]) > 1.0  # the 3-cm offset's pitch moment (~3.7 N·m), caught by the diffuse prior
    scenario = load_scenario("navigation-setpoint")
    scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, warmup_steps=0))
    run = run_scenario(scenario, duration=0.5, transient=0.1, plant="reduced", com_offset=(0.03, 0.0, 0.0))
    w0 = run.log.extra["disturbance"]
    assert np.all(w0[0] == 0.0) and abs(w0[1, 2]) > 1.0  # without a warm-up: from the first interval


def test_a_warmup_keeps_the_first_noisy_residual_out_of_the_plan():
    """helix, known-latency campaign run #97 on the reduced plant (masses × 0.89, inertias × 1.13, CoM +2.6 cm,
    1.65 kg in the left hand, sensor noise, no push): taking the first noisy residual as ŵ (5.6 N·m standard
    deviation on the pitch) the plan once set off on a branch 538 mm from the helix, which 3 steps of warm-up
    avoided (2 mm). Since the first iteration is linearized about x^k held (ISMPC.initial_auxiliary), not
    about the zero inputs' runaway pitch, the first plans stay on the helix's branch without it too: 5.8 mm
    against 2.3 mm with the warm-up.
    ŵ alone (the inertial adaptation off: its model enters after the latency identification has settled)."""
    scenario = load_scenario("helix")
    mismatch = dict(
        mass_scale=0.8899674742754158, inertia_scale=1.1308980207364132,
        com_offset=(0.02588636302752488, -0.0010887672389740324, 0.0004796995614625779),
        payload_kg=1.6518722840808016, payload_frame="left", noise=1.0, seed=2042535965,
    )  # fmt: skip
    rms = {}
    for warmup in (0, 3):
        s = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, warmup_steps=warmup))
        summary = run_scenario(s, plant="reduced", adaptation=False, **mismatch).summary.to_dict()
        assert summary["status"] == "ok", (warmup, summary["message"])
        rms[warmup] = summary["tracking_error_m"]["rms_after_transient"]
    assert rms[3] < 0.004 and rms[0] < 0.01
    assert rms[3] < rms[0]  # what the warm-up still buys


def test_lighter_links_leave_the_arms_hanging():
    """Links lighter than the model (× 0.85): the model's gravity compensation pushes each arm away from
    hanging (a negative stiffness), and with R = 1 on every coordinate the estimate lagged it by 0.2 s: the
    arms of navigation-sine drifted to their joint limits (shoulder −1, elbow 2.4 rad) and the run went
    off-track. With R from the residual's own noise on the light arm joints they stay near q_pref = 0."""
    _, _, s = _run(duration=6.0, mass_scale=0.85, inertia_scale=0.85)
    limits = s["joint_limits"]
    assert s["status"] == "ok", s["message"]
    assert max(map(abs, limits["min"] + limits["max"])) < 0.3, limits
    assert limits["violations"] == []


@pytest.mark.parametrize("extrapolate", [True, False], ids=["extrapolated", "lagged"])
def test_posture_extrapolation_keeps_the_idle_arm_of_helix_within_its_limits(extrapolate):
    """Links × 0.7 (masses and inertias): the arm's disturbance follows the posture, w_a ≈ (1 − s) g_a(q),
    a negative stiffness of the model's gravity compensation. With ŵ_a as filtered (its lag of ~4 steps)
    the idle left arm of helix swung to its joint limits (shoulder −1 → 1.8 rad, the elbow below its
    lower limit at 6.4 s: off-track); with ŵ_a extrapolated to the measured posture through each arm's
    fitted ŝ ≈ 0.7 it stays within 0.5 rad of hanging and the run is ok."""
    scenario = load_scenario("helix")
    estimator = dataclasses.replace(scenario.estimator, posture_extrapolation=extrapolate)
    scenario = dataclasses.replace(scenario, estimator=estimator)
    # ŵ alone: the inertial adaptation's scale (on by default) holds the idle arm too
    run = run_scenario(scenario, duration=8.0, transient=5.0, mass_scale=0.7, inertia_scale=0.7, adaptation=False)
    s = run.summary.to_dict()
    left = [s["joint_limits"]["joints"].index(j) for j in ARMS[2:]]
    swing = max(max(abs(s["joint_limits"]["min"][i]), abs(s["joint_limits"]["max"][i])) for i in left)
    if extrapolate:
        assert s["status"] == "ok", s["message"]
        assert s["joint_limits"]["violations"] == []
        assert swing < 0.5, s["joint_limits"]
    else:  # the lag alone: the drift this option removes
        assert s["status"] != "ok"
        assert "left_elbow_joint" in s["joint_limits"]["violations"]


def test_posture_extrapolation_is_each_arms_load_scale_times_the_gravity_change(robot):
    """at_posture: ŵ_a + (1 − ŝ)(g_a(q) − ĝ_f,a), one ŝ per arm, the other rows as estimated; ŵ before an
    update or when off. The right arm × 0.7, the left arm as the model: only the right rows move."""
    from wipmpc.ismpc.estimator import DisturbanceEstimator, arm_chains

    assert [list(c) for c in arm_chains(robot)] == [[2, 3], [0, 1]]  # q_a: right shoulder, elbow, left ...
    est = DisturbanceEstimator(robot, EstimatorConfig(posture_extrapolation=True, load_scale_prior=0.0))
    q0 = np.zeros(robot.nv + 1)
    q0[4:] = [0.8, 0.5, -0.6, 0.9]  # arms raised: g_a ≠ 0
    np.testing.assert_array_equal(est.at_posture(q0), est.w)  # no update yet
    g0 = est.gravity(q0)
    est.w = np.zeros(robot.nv)
    est.w[3:5] = 0.3 * g0[3:5]  # the right arm's disturbance at masses × 0.7
    est._filter_gravity(g0, np.ones(robot.nv), 0.02)
    np.testing.assert_allclose(est.load_scales, [0.7, 0.7, 1.0, 1.0])
    q1 = q0.copy()
    q1[4:] = [0.5, 0.3, -0.4, 0.8]
    w1 = est.at_posture(q1)
    np.testing.assert_allclose(w1[3:5], 0.3 * est.gravity(q1)[3:5], atol=1e-9)
    np.testing.assert_array_equal(w1[5:], est.w[5:])
    np.testing.assert_array_equal(w1[:3], est.w[:3])
    # the default prior λ = 0.3 (N·m)²: with little gravity ŝ stays near 1
    prior = DisturbanceEstimator(robot, EstimatorConfig(posture_extrapolation=True))
    prior.w = 0.3 * prior.gravity(q0 * 0.01)
    prior._filter_gravity(prior.gravity(q0 * 0.01), np.ones(robot.nv), 0.02)
    assert np.all(np.abs(prior.load_scales - 1.0) < 0.05)
    off = DisturbanceEstimator(robot, EstimatorConfig(posture_extrapolation=False))
    off.w, off.gravity_filtered = est.w.copy(), g0.copy()
    np.testing.assert_array_equal(off.at_posture(q1), off.w)


def test_without_the_estimator_a_com_offset_drifts(nominal_rms):
    """The same CoM offset without the estimator: tens of mm off (the criterion tells them apart)."""
    bound = Criterion("rms", nominal_rms + 0.005)
    _, _, s = _run(estimator=False, com_offset=(0.02, 0.0, 0.0), criterion=bound)
    rms = s["tracking_error_m"]["rms_after_transient"]
    assert rms > nominal_rms + 0.05
    assert s["status"] == "off-track" and not s["criterion"]["met"] and s["criterion"]["value"] == rms
    _, _, s = _run(com_offset=(0.02, 0.0, 0.0), criterion=bound)  # the estimator removes the offset
    assert s["status"] == "ok" and s["criterion"]["met"]


# --- joint friction -----------------------------------------------------------------------------


def test_friction_is_what_the_urdf_says(tmp_path):
    robot = load_robot(str(_friction_robot(tmp_path)))
    f = robot.friction
    assert f.by_joint["right_wheel_joint"] == (1.5, 0.8) and f.by_joint["left_elbow_joint"] == pytest.approx(
        (0.15, 0.08)
    )
    # Pinocchio's own URDF reader agrees, coordinate by coordinate
    np.testing.assert_allclose(f.damping, robot.model.damping)
    np.testing.assert_allclose(f.coulomb, robot.model.friction)
    assert load_robot("alter_ego").friction.is_zero


def test_reduced_plant_applies_the_friction(tmp_path, robot):
    """ν̇ with friction − ν̇ without = −M⁻¹ G_pinᵀ (b v + τ_c tanh(v/ε)), v = G_pin ν."""
    fric = load_robot(str(_friction_robot(tmp_path)))
    rng = np.random.default_rng(6)
    with_f, without = ReducedModelPlant(fric), ReducedModelPlant(robot)
    data = robot.model.createData()
    for _ in range(5):
        q, nu = random_state(rng, robot)
        tau = rng.normal(0, 1, robot.n_u)
        v = robot.G_pin @ nu
        expected = 1.5 * v + 0.8 * np.tanh(v / 0.05)
        arm = [robot.model.joints[robot.model.getJointId(j)].idx_v for j in ARMS]
        expected[arm] = 0.15 * v[arm] + 0.08 * np.tanh(v[arm] / 0.05)
        wheel_or_arm = np.zeros(robot.model.nv, bool)
        wheel_or_arm[[robot.model.joints[i].idx_v for i in robot.wheel_joint_ids] + arm] = True
        expected[~wheel_or_arm] = 0.0
        M, _ = dynamics_terms(robot, data, q, nu)
        diff = with_f._deriv(q, nu, tau)[1] - without._deriv(q, nu, tau)[1]
        np.testing.assert_allclose(diff, -np.linalg.solve(M, robot.G_pin.T @ expected), atol=1e-10)


def test_model_joint_friction_switch(tmp_path):
    """The controller models the URDF's friction unless the joint map says no; the estimator absorbs it then."""
    modeled = load_robot(str(_friction_robot(tmp_path / "a")))
    unmodeled = load_robot(str(_friction_robot(tmp_path / "b", modeled=False)))
    assert PitchDynamics(modeled).friction is not None and PitchDynamics(unmodeled).friction is None
    # eq. (17) with friction in α: the torque differs by the friction of the joints
    q, nu = np.zeros(modeled.nq), np.r_[0.3, 0.0, 0.0, np.zeros(modeled.n_a)]
    u = np.zeros(modeled.n_u)
    tau_m = PitchDynamics(modeled).torque(q, nu, u)
    tau_u = PitchDynamics(unmodeled).torque(q, nu, u)
    assert np.all(np.abs(tau_m[:2] - tau_u[:2]) > 0.5)  # ≈ 1.5 · 0.3/R + 0.8 per wheel (signed)


@pytest.mark.parametrize("modeled,estimator", [(True, False), (False, True)], ids=["modeled", "estimated"])
def test_friction_modeled_or_estimated_tracks(tmp_path, nominal_rms, modeled, estimator):
    """Wheel damping 0.5 N·m·s/rad and friction 0.5 N·m (arms a tenth): modelled in α, or absorbed by ŵ."""
    robot_file = _friction_robot(tmp_path, damping=0.5, friction=0.5, modeled=modeled)
    _, _, s = _run(estimator=estimator, robot_file=robot_file)
    assert s["status"] == "ok"
    assert s["tracking_error_m"]["rms_after_transient"] <= nominal_rms + 0.005
    model = s["disturbances"]["model"]
    assert model["plant_joint_friction"]["right_wheel_joint"] == {"damping": 0.5, "friction": 0.5}
    assert bool(model["controller_joint_friction"]) == modeled


def test_friction_scale_reaches_the_plant(tmp_path):
    robot = load_robot(str(_friction_robot(tmp_path)))
    plant_robot = perturb_robot(robot, ModelPerturbation(friction_scale=0.5))
    assert plant_robot.friction.by_joint["right_wheel_joint"] == pytest.approx((0.75, 0.4))
    assert robot.friction.by_joint["right_wheel_joint"] == (1.5, 0.8)


# --- settings -----------------------------------------------------------------------------------


BASE = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())


@pytest.mark.parametrize(
    "table,words",
    [
        ({"process_noise": -1.0}, ["process_noise", "≥ 0"]),
        ({"base_process_noise": -1.0}, ["base_process_noise", "≥ 0"]),
        ({"measurement_noise": 0.0}, ["measurement_noise", "> 0"]),
        ({"initial_covariance": [0.1, -0.1]}, ["initial_covariance", "≥ 0"]),
        ({"gain": 0.1}, ["gain", "unknown key"]),
        ({"enabled": "yes"}, ["enabled", "true or false"]),
        ({"observer": "yes"}, ["observer", "true or false"]),  # the state observer (test_observer.py)
        ({"observer_process_noise": -1.0}, ["observer_process_noise", "≥ 0"]),
        ({"observer_disturbance_noise": [0.1, -0.1]}, ["observer_disturbance_noise", "≥ 0"]),
        ({"observer": True, "adaptation": {"enabled": True}}, ["observer", "adaptation"]),
        ({"measurement_noise_min": -0.1}, ["measurement_noise_min", "≥ 0"]),
        ({"measurement_noise_min": 2.0}, ["measurement_noise_min", "above measurement_noise"]),
        ({"measurement_noise_min": 0.5, "measurement_noise": [1, 1, 0.2, 1, 1, 1, 1]}, ["measurement_noise_min"]),
        ({"posture_extrapolation": 1}, ["posture_extrapolation", "true or false"]),
        ({"load_scale_bounds": [1.2, 2.0]}, ["load_scale_bounds", "low ≤ 1 ≤ high"]),
        ({"load_scale_bounds": 0.5}, ["load_scale_bounds", "list"]),
        ({"load_scale_prior": -1.0}, ["load_scale_prior", "≥ 0"]),
        ({"load_scale_memory_s": -1.0}, ["load_scale_memory_s", "≥ 0"]),
        ({"warmup_steps": -1}, ["warmup_steps", "≥ 0"]),
        ({"warmup_steps": 2.5}, ["warmup_steps", "whole number"]),
        ({"warmup_steps": "five"}, ["warmup_steps", "number"]),
        ({"friction_process_noise": -1e-6}, ["friction_process_noise", "≥ 0"]),
        ({"friction_initial_covariance": 0.0}, ["friction_initial_covariance", "> 0"]),
        ({"friction_impulse_gate": -4.0}, ["friction_impulse_gate", "≥ 0"]),
        ({"friction_impulse_gate": "on"}, ["friction_impulse_gate", "number"]),
        ({"friction_impulse_hold_s": -0.3}, ["friction_impulse_hold_s", "≥ 0"]),
    ],
)
def test_bad_estimator_settings_are_one_line_errors(tmp_path, table, words):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(BASE | {"estimator": table}, tmp_path / "s.toml")
    text = str(e.value)
    assert "\n" not in text and "[estimator]" in text and all(w in text for w in words)


def test_friction_filter_settings_reach_the_estimator(tmp_path):
    table = {"friction_process_noise": 2e-6, "friction_initial_covariance": 0.5, "friction_impulse_hold_s": 0.5}
    config = scenario_from_dict(BASE | {"estimator": table}, tmp_path / "s.toml").estimator
    assert (config.friction_process_noise, config.friction_initial_covariance) == (2e-6, 0.5)
    default_gate = EstimatorConfig().friction_impulse_gate
    assert (config.friction_impulse_gate, config.friction_impulse_hold_s) == (default_gate, 0.5)
    off = scenario_from_dict(BASE | {"estimator": {"friction_impulse_gate": 0}}, tmp_path / "s.toml").estimator
    assert off.friction_impulse_gate is None  # 0: no gate


def test_estimator_lists_need_one_entry_per_nu(tmp_path):
    scenario = scenario_from_dict(BASE | {"estimator": {"process_noise": [1e-3] * 3}}, tmp_path / "s.toml")
    with pytest.raises(ConfigError, match=r"process_noise needs 7 entries.*got 3"):
        build_problem(scenario)
    ok = scenario_from_dict(BASE | {"estimator": {"process_noise": [1e-3] * 7}}, tmp_path / "s.toml")
    assert build_problem(ok).config.estimator.process_noise == (1e-3,) * 7


def test_reset_clears_the_estimate():
    from wipmpc.ismpc.controller import ISMPC

    scenario = load_scenario("navigation-setpoint")
    problem = build_problem(
        dataclasses.replace(scenario, disturbances=with_overrides(scenario.disturbances, com_offset=(0.03, 0.0, 0.0)))
    )

    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant = ReducedModelPlant(perturb_robot(problem.robot, problem.scenario.disturbances.perturbation))
    plant.reset(problem.initial_state)
    for k in range(20):
        plan = ctrl.plan(k * problem.config.dt, plant.state)
        plant.step(plan.tau, problem.config.dt)
    assert np.any(ctrl.last_plan.disturbance != 0)
    ctrl.reset()
    assert ctrl.last_plan is None and not np.any(ctrl.pitch.w)
    assert not np.any(ctrl.plan(0.0, plant.state).disturbance)


def test_campaign_success_needs_the_tracking_criterion(tmp_path):
    """A run that stays up but misses its RMS bound is no success (status off-track)."""
    from wipmpc.experiments.campaign import execute_run, load_campaign, sample_run

    text = (
        'name = "c"\nscenarios = ["navigation-sine"]\nruns = 1\nplant = "reduced"\nduration = 1.5\n'
        'transient = 1.0\n[criterion]\nkind = "rms"\nbound = {bound}\n[mismatch]\ncom_offset = [0.03, 0.0, 0.0]\n'
    )
    records = {}
    for bound in (1e-4, 1.0):
        path = tmp_path / f"c{bound}.toml"
        path.write_text(text.format(bound=bound))
        records[bound] = execute_run(sample_run(load_campaign(path), 0))
    assert records[1e-4]["status"] == "off-track" and not records[1e-4]["success"]
    assert "criterion RMS" in records[1e-4]["message"] and not records[1e-4]["criterion"]["met"]
    assert records[1.0]["status"] == "ok" and records[1.0]["success"]


def test_friction_regressor_is_the_friction_model(tmp_path):
    """H(ν)(0, b, τ_c) = −G_pinᵀ τ_f(G_pin ν): the estimated corrections mean what the URDF's values mean."""
    from wipmpc.ismpc.estimator import DisturbanceEstimator
    from wipmpc.robot.joint_dynamics import friction_in_reduced

    robot = load_robot(str(_friction_robot(tmp_path, modeled=False)))
    est = DisturbanceEstimator(robot, EstimatorConfig())
    assert est.estimates_friction  # the joint map does not model it: estimated by default
    assert not DisturbanceEstimator(load_robot("alter_ego"), EstimatorConfig()).estimates_friction
    f = robot.friction
    joints = [robot.model.joints[robot.model.getJointId(n)].idx_v for n in robot.actuator_names]
    theta = np.r_[np.zeros(robot.nv), f.damping[joints], f.coulomb[joints]]
    rng = np.random.default_rng(7)
    for _ in range(4):
        nu = rng.normal(0, 0.5, robot.nv)
        np.testing.assert_allclose(est.regressor(nu) @ theta, -friction_in_reduced(f, robot.G_pin, nu), atol=1e-12)


def test_projection_onto_the_friction_bounds_is_the_p_norm_projection():
    """argmin (θ − θ̂)ᵀP⁻¹(θ − θ̂) s.t. θ_B ≥ lower_B: KKT (P⁻¹(θ − θ̂) = μ on B, μ ≥ 0, μ ⊥ θ_B − lower_B,
    zero off B) and no feasible point nearer in that norm (SLSQP from the clip)."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(3)
    for _ in range(40):
        n, n_free = 9, 3
        A = rng.normal(size=(n, n))
        P = A @ A.T + 0.05 * np.eye(n)
        theta_hat = rng.normal(size=n)
        lower = np.r_[np.full(n_free, -np.inf), 0.5 * rng.normal(size=n - n_free)]
        theta = project_onto_lower_bounds(theta_hat, P, lower)
        B = slice(n_free, n)
        assert np.all(theta[B] >= lower[B] - 1e-12)
        mu = np.linalg.solve(P, theta - theta_hat)
        np.testing.assert_allclose(mu[:n_free], 0.0, atol=1e-8)
        assert np.all(mu[B] >= -1e-8)
        np.testing.assert_allclose(mu[B] * (theta[B] - lower[B]), 0.0, atol=1e-8)
        P_inv = np.linalg.inv(P)

        def cost(x, P_inv=P_inv, theta_hat=theta_hat):
            return (x - theta_hat) @ P_inv @ (x - theta_hat)

        rows = [{"type": "ineq", "fun": lambda x, i=i, lo=lower: x[i] - lo[i]} for i in range(n_free, n)]
        best = minimize(cost, np.maximum(theta_hat, lower), constraints=rows, method="SLSQP", options={"ftol": 1e-12})
        assert cost(theta) <= best.fun + 1e-7
    inside = np.r_[0.3, 1.0, 2.0]
    np.testing.assert_array_equal(project_onto_lower_bounds(inside, np.eye(3), np.r_[-np.inf, 0.0, 0.0]), inside)


def test_the_friction_estimate_keeps_the_residual_filters_gain_on_w(robot):
    """With the friction estimated too, each entry of ŵ converges to the gain of the residual filter
    without it, √(Q/R_res) (:func:`steady_gain`), also on the light arm joints, where the friction filter's R
    (``measurement_noise``) is 10 times the residual filter's (its lower clip). At rest (ν = 0) the friction
    columns of H vanish, so w's block is the elementwise filter with Q R / R_res and R."""
    from wipmpc.ismpc.estimator import DisturbanceEstimator

    rng = np.random.default_rng(3)
    est = DisturbanceEstimator(robot, EstimatorConfig(friction=True))
    q, _ = random_state(rng, robot)
    zero = np.zeros(robot.nv)
    est.residual(q, zero, np.zeros(robot.n_u), q, zero, 0.02)  # sets M̄ and Δt, hence R_res
    R_res, R = est.residual_noise(), est.friction_filter_noise()
    assert np.any(R > 5.0 * R_res)  # the arm joints: R = 1 against R_res = 0.1
    for k in range(600):
        gain = est._update_with_friction(rng.normal(size=robot.nv), zero, 0.02 * k, 0.02)
    np.testing.assert_allclose(gain, steady_gain(est.Q, R_res), rtol=1e-3)
    assert np.all(gain > steady_gain(est.Q, R) * (1.0 - 1e-9))


def test_a_push_leaves_the_friction_corrections_where_they_are(robot):
    """Residuals of a joint friction the model lacks, y = H(ν) θ + noise, ν sweeping, then 0.1 s of a 100 N push
    on v. With the impulse gate the corrections do not move through the push and its hold (the Schmidt-Kalman
    gain: their rows are zero) while ŵ on v takes the push, P stays symmetric positive definite, and after
    the hold the corrections are still the injected friction within 10 %; without the gate the push moves
    a wheel's damping estimate by more than a quarter of its value."""
    from wipmpc.ismpc.estimator import DisturbanceEstimator

    n_u, nv, dt = robot.n_u, robot.nv, 0.02
    true = np.r_[np.zeros(nv), np.full(n_u, 0.5), np.full(n_u, 0.3)]  # Δb, Δτ_c of every actuated joint
    true[nv + 2 : nv + n_u] *= 0.1  # the arm joints a tenth
    true[nv + n_u + 2 :] *= 0.1
    estimates = {}
    for gate in (4.0, None):
        est = DisturbanceEstimator(robot, EstimatorConfig(friction=True, friction_impulse_gate=gate))
        rng = np.random.default_rng(11)
        history = []
        for k in range(300):
            t = k * dt
            nu = np.r_[4.0 * np.sin(1.3 * t), 1.5 * np.cos(0.7 * t), 0.0, 1.5 * np.sin(np.arange(nv - 3) + 2.1 * t)]
            y = est.regressor(nu) @ true + rng.normal(0.0, 0.3, nv)
            if 4.0 <= t < 4.1:  # on the torso, 0.5 m above the axle
                y[0] += 100.0
                y[2] += 50.0
            est._update_with_friction(y, nu, t, dt)
            history.append((t, est.theta.copy()))
        estimates[gate] = history
        assert np.allclose(est.P_theta, est.P_theta.T) and np.all(np.linalg.eigvalsh(est.P_theta) > 0.0)
    gated = dict(estimates[4.0])
    before = gated[3.98][nv:]
    for t, theta in estimates[4.0]:
        if 4.0 <= t < 4.36:  # the push's last interval (4.08) + the 0.3-s hold
            np.testing.assert_array_equal(theta[nv:], before)
    assert gated[4.08][0] > 20.0  # ŵ on v follows the push
    np.testing.assert_allclose(estimates[4.0][-1][1][nv : nv + 2], true[nv : nv + 2], rtol=0.1)
    ungated = dict(estimates[None])
    moved = max(abs(theta[nv] - ungated[3.98][nv]) for t, theta in estimates[None] if 4.0 <= t < 4.36)
    assert moved > 0.25 * true[nv]  # 0.17 N·m·s/rad of 0.5


def test_heavier_arms_with_the_friction_estimate_track_helix():
    """Links × 1.2 and the friction estimated (no friction in plant or model): with w's random walk unscaled
    in the friction filter, ŵ on the elbow lagged its posture-dependent share 3 times longer than without the
    friction estimate, the elbow stalled at its 1.1 N·m limit below the horizontal and the arm folded (286 mm
    RMS); with the residual filter's gain (above) helix tracks as without the friction estimate (3.4 mm)."""
    _, _, s = _run("helix", duration=8.0, mass_scale=1.2, friction_estimate=True)
    assert s["status"] == "ok", s["message"]
    assert s["tracking_error_m"]["rms_after_transient"] < 0.010


def test_estimated_friction_stays_physical_under_a_static_mismatch():
    """Masses × 0.89, inertias × 1.2, the torso CoM (−2.5, 1, 2.3) cm, 0.66 kg in the left hand and wheel
    friction 0.72 N·m·s/rad + 0.12 N·m (arms a tenth) the controller's model lacks, friction estimated.
    Unprojected, the filter fitted a negative damping on the idle right shoulder (−0.14 N·m·s/rad, a motor
    that pushes); the model clipped it at 0 but ŵ kept the value fitted with it, and the arm swung to its
    limits: 130 mm RMS on the reduced plant (26 mm over 10 s on MuJoCo). Projected onto b, τ_c ≥ 0 it tracks
    (7 mm) and the wheels' estimate is the injected friction within 20 %. The idle right
    elbow still passes its lower limit (−0.2 rad, 0.2 below hanging) on the reduced plant by 0.04 rad, beyond
    the summary's 0.01 tolerance, so the status is off-track there (0.014 rad without the estimator's
    warm-up); on MuJoCo the run is ok."""
    _, result, s = _run(
        mass_scale=0.89, inertia_scale=1.2, com_offset=(-0.025, 0.01, 0.023), payload_kg=0.66,
        payload_frame="left", wheel_damping=0.72, wheel_friction=0.12, arm_damping=0.072, arm_friction=0.012,
        friction_estimate=True,
    )  # fmt: skip
    assert s["tracking_error_m"]["rms_after_transient"] < 0.015
    assert max(s["joint_limits"]["max_excursion_rad"]) < 0.1  # unprojected: 0.96 rad (the left elbow)
    friction = result.log.extra["friction"]  # (steps, 2, n_u): damping, Coulomb
    assert np.all(friction >= 0.0)
    final = s["disturbance_estimate"]["friction"]["final"]
    for wheel in WHEELS:
        assert abs(final[wheel]["damping"] - 0.72) < 0.2 * 0.72
        assert abs(final[wheel]["friction"] - 0.12) < 0.2 * 0.12


def test_friction_figure_draws_each_joints_estimate_against_the_plant(tmp_path):
    """friction.png with the friction estimate: per panel (damping, Coulomb) one estimate line per actuated
    joint, at the logged values, and the plant's value dashed."""
    from wipmpc.viz.estimate import build_friction_figure

    run = run_scenario(
        "navigation-sine", duration=1.0, transient=0.5, plant="reduced", wheel_damping=0.5, wheel_friction=0.2,
        friction_estimate=True, out=tmp_path / "run",
    )  # fmt: skip
    assert (tmp_path / "run" / "friction.png").stat().st_size > 0
    log = run.log
    plant = run.summary.to_dict()["disturbances"]["model"]["plant_joint_friction"]
    fig = build_friction_figure(log, "t", plant)
    names = list(log.extra["friction_joints"])
    for row, ax in enumerate(fig.axes[:2]):
        solid = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
        dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert len(solid) == len(names) and len(dashed) == len(plant)
        for j, line in enumerate(solid):
            np.testing.assert_array_equal(line.get_ydata(), log.extra["friction"][:, row, j])
    dashed_damping = [line.get_ydata()[0] for line in fig.axes[0].get_lines() if line.get_linestyle() == "--"]
    assert sorted(dashed_damping) == sorted(v["damping"] for v in plant.values())
    assert max(dashed_damping) == 0.5  # the wheels' (the arms get a tenth)


def test_run_options_switch_the_estimator_and_scale_friction(tmp_path):
    import json

    from click.testing import CliRunner

    from wipmpc.cli.main import main

    base = ["run", "navigation-sine", "--duration", "0.2", "--transient", "0.1", "-q", "--no-plots"]
    for flag, on in (("--no-estimator", False), ("--estimator", True)):
        out = tmp_path / flag
        run = CliRunner().invoke(main, [*base, flag, "--friction-scale", "0.5", "--out", str(out)])
        assert run.exit_code == 3, run.output  # balanced; 0.2 s from 0.1 m off the path is off-track
        s = json.loads((out / "summary.json").read_text())
        assert (s["disturbance_estimate"] is not None) == on
        assert s["disturbances"]["model"]["disturbance_estimator"] == on
        assert s["disturbances"]["mismatch"]["friction_scale"] == 0.5
    bad = CliRunner().invoke(main, [*base, "--friction-scale", "-1", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "--friction-scale" in bad.output and "Traceback" not in bad.output


def test_offset_free_on_mujoco():
    """The one MuJoCo closed loop: torso CoM 3 cm forward, within 5 mm of the nominal MuJoCo run."""
    pytest.importorskip("mujoco")
    nominal = _run(plant="mujoco")[2]
    _, _, s = _run(plant="mujoco", com_offset=(0.03, 0.0, 0.0))
    assert nominal["status"] == "ok" and s["status"] == "ok"
    assert s["tracking_error_m"]["rms_after_transient"] <= nominal["tracking_error_m"]["rms_after_transient"] + 0.005


def test_bad_friction_inputs_are_one_line_errors(tmp_path):
    from wipmpc.robot.description import load_joint_map

    path = _friction_robot(tmp_path)
    path.write_text(path.read_text().replace("model_joint_friction = true", 'model_joint_friction = "yes"'))
    with pytest.raises(ConfigError, match="model_joint_friction' must be true or false") as e:
        load_joint_map(path)
    assert "\n" not in str(e.value)
    urdf = tmp_path / "alter_ego.urdf"
    urdf.write_text(urdf.read_text().replace('damping="1.5"', 'damping="-1"', 1))
    path.write_text(path.read_text().replace('"yes"', "true"))
    with pytest.raises(ConfigError, match="must be ≥ 0"):
        load_robot(str(path))
