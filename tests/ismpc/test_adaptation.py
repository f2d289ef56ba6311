"""Online adaptation of the inertial parameters (issue 9): the regressor, the estimate, the closed loop."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

from wipmpc.disturbances import Push, with_overrides
from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.inertial_parameters import (
    dynamic_parameters,
    parameter_set,
    reduced_regressor,
    set_dynamic_parameters,
)
from wipmpc.dynamics.reduced_model import dynamics_terms
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.ismpc.adaptation import AdaptationConfig, InertialAdaptation
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.estimator import DisturbanceEstimator, EstimatorConfig
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario, scenario_from_dict

# --- the regressor of eq. (2'') ---------------------------------------------------------------


def test_regressor_times_parameters_is_the_inverse_dynamics(robot):
    """Y π equals Pinocchio's RNEA, and G_pinᵀ Y π equals M ν̇ + c of eq. (2), on random states."""
    rng = np.random.default_rng(11)
    data, data_y = robot.model.createData(), robot.model.createData()
    pi = dynamic_parameters(robot.model)
    for _ in range(10):
        q, nu = random_state(rng, robot)
        nu_dot = rng.normal(0, 2, robot.nv)
        q_pin, v_pin, a_pin = robot.pin_configuration(q), robot.G_pin @ nu, robot.G_pin @ nu_dot
        Y = pin.computeJointTorqueRegressor(robot.model, data_y, q_pin, v_pin, a_pin)
        np.testing.assert_allclose(Y @ pi, pin.rnea(robot.model, data, q_pin, v_pin, a_pin), atol=1e-9)
        M, c = dynamics_terms(robot, data, q, nu)
        np.testing.assert_allclose(reduced_regressor(robot, data_y, q, nu, nu_dot) @ pi, M @ nu_dot + c, atol=1e-9)


def test_payload_column_is_the_perturbed_model(robot):
    """π of the plant with a payload equals π₀ + C θ with θ = the payload's mass (exactly)."""
    params = parameter_set(robot, bodies=(), payloads=("left", "right"))
    for label, k in (("left", 0), ("right", 1)):
        plant = perturb_robot(robot, ModelPerturbation(payload_mass=1.7, payload_frame=label))
        theta = np.zeros(params.p)
        theta[k] = 1.7
        np.testing.assert_allclose(dynamic_parameters(plant.model), params.pi_nominal + params.C @ theta, atol=1e-12)


def test_body_columns_hold_the_mass_and_first_moment_of_a_com_offset(robot):
    """A 5-cm torso CoM offset moves the body's (m, m c) by (0, m_torso · offset): the body columns."""
    params = parameter_set(robot, bodies=("body",))
    offset = np.array([0.05, -0.02, 0.03])
    plant = perturb_robot(robot, ModelPerturbation(com_offset=tuple(offset)))
    j = robot.model.getJointId("base_pitch")
    delta = dynamic_parameters(plant.model) - params.pi_nominal
    root = next(f for f in robot.model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY)
    np.testing.assert_allclose(
        delta[10 * (j - 1) : 10 * (j - 1) + 4], np.r_[0.0, root.inertia.mass * offset], atol=1e-9
    )
    assert params.names == ("body.mass", "body.mc_x", "body.mc_y", "body.mc_z")


def test_written_parameters_reach_every_evaluation_of_the_controller_model(robot):
    """After the adaptation rewrites the model, the pitch dynamics with its old Data equals a fresh one."""
    model = pin.Model(robot.model)
    adapted = dataclasses.replace(robot, model=model)
    old = BatchPitchDynamics(adapted)
    adaptation = InertialAdaptation(robot, AdaptationConfig(enabled=True, scale=True))
    xi = np.array([0.3, 1.0, -0.5, 0.4, 1.2, 0.6, 0.2])
    assert adaptation.apply(model, xi)
    assert not adaptation.apply(model, xi + 0.5 * adaptation.config.refresh_threshold)  # below the threshold
    old.model_changed()
    fresh = BatchPitchDynamics(adapted)
    rng = np.random.default_rng(3)
    q = np.stack([random_state(rng, robot)[0] for _ in range(4)])
    nu = np.stack([random_state(rng, robot)[1] for _ in range(4)])
    u = rng.normal(0, 1, (4, robot.n_u))
    a, b = old.linearize_many(q, nu, u), fresh.linearize_many(q, nu, u)
    for field in ("A", "B", "f_bar", "Psi_inv", "Psi_inv_alpha"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-10)
    assert old.equilibrium_pitch_fast(q[0]) == pytest.approx(fresh.equilibrium_pitch_fast(q[0]), abs=1e-12)
    # and the payload is in the written model: its mass at the left hand
    pi = dynamic_parameters(model)
    expected = adaptation.parameters.pi_nominal + adaptation.parameters.C @ adaptation.physical(xi)
    np.testing.assert_allclose(pi, expected, atol=1e-9)
    # the nominal model was not touched
    np.testing.assert_allclose(dynamic_parameters(robot.model), adaptation.parameters.pi_nominal)


def test_regressor_residual_equals_the_estimator_residual(robot):
    """The residual through the regressor is the estimator's own (CRBA, bias forces) one."""
    est = DisturbanceEstimator(robot, EstimatorConfig(adaptation=AdaptationConfig(enabled=True)))
    rng = np.random.default_rng(8)
    for _ in range(5):
        q0, nu0 = random_state(rng, robot)
        q1, nu1 = q0 + 0.01 * rng.normal(size=q0.size), nu0 + 0.05 * rng.normal(size=nu0.size)
        tau = rng.normal(0, 1, robot.n_u)
        Y_pi, columns = est.adaptation.residual_and_columns(q0, nu0, q1, nu1, 0.02)
        np.testing.assert_allclose(Y_pi - est.E @ tau, est.residual(q0, nu0, tau, q1, nu1, 0.02), atol=1e-8)
        assert columns.shape == (robot.nv, est.adaptation.p)


# --- the estimate on the reduced plant --------------------------------------------------------


#: The parameters that a still idle arm cannot tell apart left out (no scale), the filter as fast as ŵ's:
#: how fast and how well θ̂ converges when the problem is well posed.
WELL_POSED = {"enabled": True, "scale": False, "filter_s": 0.2, "bias_process_noise": None}


def _closed_loop(perturbation: dict, seconds: float, name: str = "navigation-sine", **settings):
    """(controller, plant robot, θ̂ per step, times) on the reduced plant."""
    scenario = load_scenario(name)
    scenario = dataclasses.replace(scenario, disturbances=with_overrides(scenario.disturbances, **perturbation))
    adaptation = dataclasses.replace(scenario.estimator.adaptation, **(settings or WELL_POSED))
    scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, adaptation=adaptation))
    problem = build_problem(scenario)
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant_robot = perturb_robot(problem.robot, scenario.disturbances.perturbation)
    plant = ReducedModelPlant(plant_robot)
    plant.reset(problem.initial_state)
    dt = problem.config.dt
    thetas, times = [], []
    for k in range(int(round(seconds / dt))):
        plan = ctrl.plan(k * dt, plant.state)
        thetas.append(plan.inertial)
        times.append(k * dt)
        plant.step(plan.tau, dt)
    return ctrl, problem.robot, np.array(thetas), np.array(times)


def test_payload_estimate_converges_to_the_true_mass():
    """2 kg in the left hand, navigation-sine: m̂ within 25 % from 3 s on, 20 % at 8 s (measured: 1.55 kg at 3 s,
    1.69 at 8 s); right hand ≤ 0.1 kg at 8 s."""
    ctrl, _, theta, t = _closed_loop({"payload_kg": 2.0, "payload_frame": "left"}, 8.0)
    names = ctrl.estimator.adaptation.parameters.names
    left, right = names.index("payload[left_hand].mass"), names.index("payload[right_hand].mass")
    late = t >= 3.0
    assert np.all(np.abs(theta[late, left] - 2.0) <= 0.5), theta[late, left].min()
    assert abs(theta[-1, left] - 2.0) <= 0.4
    # the right hand shares up to 0.12 kg at 3 s with ŵ's diffuse prior (0.06 kg at 8 s)
    assert np.all(np.abs(theta[late, right]) <= 0.15) and abs(theta[-1, right]) <= 0.1


def test_com_offset_estimate_converges_to_the_true_first_moment():
    """Torso CoM 5 cm forward: m̂c_x within 10 % of m_torso · 5 cm from 4 s on (navigation-sine)."""
    ctrl, robot, theta, t = _closed_loop({"com_offset": (0.05, 0.0, 0.0)}, 8.0)
    names = ctrl.estimator.adaptation.parameters.names
    j = robot.model.getJointId("base_pitch")
    root = next(f for f in robot.model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY)
    truth = root.inertia.mass * 0.05
    late = t >= 4.0
    assert np.all(np.abs(theta[late, names.index("body.mc_x")] - truth) <= 0.1 * truth)
    assert np.all(np.abs(theta[late, names.index("body.mc_y")]) <= 0.1 * truth)


def test_reset_restores_the_nominal_model_and_the_caller_model_is_untouched():
    # 1.5 s: θ̂ enters the model once the latency identification has settled (1 s without a switch)
    ctrl, robot, _, _ = _closed_loop({"payload_kg": 2.0, "payload_frame": "left"}, 1.5)
    nominal = dynamic_parameters(robot.model)
    assert ctrl.robot.model is not robot.model
    assert np.any(np.abs(dynamic_parameters(ctrl.robot.model) - nominal) > 0.1)  # the payload is in it
    ctrl.reset()
    np.testing.assert_allclose(dynamic_parameters(ctrl.robot.model), nominal)
    assert not np.any(ctrl.estimator.inertial_estimate)


# --- the closed loop through run_scenario -----------------------------------------------------


@pytest.mark.parametrize("noise", [0.0, 1.0])
@pytest.mark.parametrize("adaptation", [False, True])
def test_navigation_sine_with_a_2kg_payload_tracks_within_nominal_plus_5mm_with_adaptation(adaptation, noise):
    """Nominal 1.5 mm; 2 kg in the left hand: 11.4 / 10.8 mm (no noise / default sensor noise) with ŵ alone,
    4.0 / 4.3 mm with the adaptation (its defaults; bound: nominal + 5 mm). Without noise the adapted model's mass
    grows by the payload's within 15 % (1.78 kg: the still left arm lets body mass, first moment, the hand's
    point mass and the scale share it); with noise the split is not physical (+0.53 kg) but what the motion
    excites is fitted."""
    s = run_scenario(
        "navigation-sine", plots=False, adaptation=adaptation, payload_kg=2.0, payload_frame="left", noise=noise
    )
    summary = s.summary.to_dict()
    rms = summary["tracking_error_m"]["rms_after_transient"]
    inertial = summary["disturbance_estimate"].get("inertial")
    if adaptation:
        assert summary["status"] == "ok" and rms <= 0.0015 + 0.005
        estimator = ISMPC(s.problem.robot, s.problem.task, s.problem.reference, s.problem.config).estimator
        params = estimator.adaptation.parameters
        theta = np.array([inertial["final"][name] for name in params.names])
        added = float(np.sum((params.C @ theta)[0::10]))  # the masses of π₀ + C θ less π₀'s
        assert noise > 0 or abs(added - 2.0) <= 0.3, added
        assert inertial["units"]["body.mc_x"] == "kg·m"
    else:
        assert rms > 0.0015 + 0.005 and inertial is None


# --- settings -----------------------------------------------------------------------------------

BASE = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())


@pytest.mark.parametrize(
    "table,words",
    [
        ({"process_noise": -1.0}, ["process_noise", "≥ 0"]),
        ({"initial_covariance": 0.0}, ["initial_covariance", "> 0"]),
        ({"refresh_threshold": float("nan")}, ["refresh_threshold"]),
        ({"bodies": "body"}, ["bodies", "list of frame names"]),
        ({"payloads": ["left", "left"]}, ["payloads", "twice"]),
        ({"payloads": [3]}, ["payloads", "list of frame names"]),
        ({"scale": 1}, ["scale", "true or false"]),
        ({"enabled": "yes"}, ["enabled", "true or false"]),
        ({"bias_process_noise": -1e-3}, ["bias_process_noise", "≥ 0"]),
        ({"impulse_gate": -4.0}, ["impulse_gate", "≥ 0"]),
        ({"impulse_hold_s": "long"}, ["impulse_hold_s"]),
        ({"rate": 0.1}, ["rate", "unknown key"]),
    ],
)
def test_bad_adaptation_settings_are_one_line_errors(tmp_path, table, words):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(BASE | {"estimator": {"adaptation": table}}, tmp_path / "s.toml")
    text = str(e.value)
    assert "\n" not in text and "[estimator.adaptation]" in text and all(w in text for w in words)


def test_an_unknown_adaptation_frame_lists_the_valid_ones(tmp_path):
    scenario = scenario_from_dict(BASE | {"estimator": {"adaptation": {"payloads": ["lefty"]}}}, tmp_path / "s.toml")
    with pytest.raises(UnknownNameError, match=r"lefty.*left_hand"):
        build_problem(scenario)


def test_adaptation_settings_reach_the_controller(tmp_path):
    table = {"adaptation": {"enabled": True, "bodies": [], "payloads": ["right"], "scale": False, "process_noise": 0.0}}
    scenario = scenario_from_dict(BASE | {"estimator": table}, tmp_path / "s.toml")
    problem = build_problem(scenario)
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    assert ctrl.estimator.adaptation.parameters.names == ("payload[right_hand].mass",)
    default = build_problem(
        dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, adaptation=AdaptationConfig()))
    )
    on = ISMPC(default.robot, default.task, default.reference, default.config).estimator.adaptation
    assert on is not None and on.parameters.names[-1] == "scale"  # on by default, with the scale
    off = scenario_from_dict(BASE | {"estimator": {"adaptation": {"enabled": False}}}, tmp_path / "s.toml")
    problem = build_problem(off)
    assert ISMPC(problem.robot, problem.task, problem.reference, problem.config).estimator.adaptation is None


def test_set_dynamic_parameters_round_trips(robot):
    model = pin.Model(robot.model)
    pi = dynamic_parameters(model)
    set_dynamic_parameters(model, pi)
    np.testing.assert_allclose(dynamic_parameters(model), pi, atol=1e-12)


# --- the filter's start and the impulse gate ----------------------------------------------------


def test_filtered_relation_is_exact_from_the_first_interval(robot):
    """Residuals y₀ = b − Φ S ξ of a constant (b, ξ): the filtered pair satisfies the same relation at every step."""
    adaptation = InertialAdaptation(robot, AdaptationConfig(enabled=True))
    rng = np.random.default_rng(3)
    b, xi = rng.normal(size=robot.nv), rng.normal(size=adaptation.p)
    for _ in range(20):
        columns = rng.normal(size=(robot.nv, adaptation.p))
        adaptation.update(b - columns @ xi, columns, 0.02)
        y_f, Phi_f = adaptation._y_f, adaptation._Phi_f
        beta_sum = 1.0 - (1.0 - 0.02 / (adaptation.config.filter_s + 0.02)) ** (_ + 1)  # the filtered constant b
        np.testing.assert_allclose(y_f, beta_sum * b - Phi_f @ xi, atol=1e-12)


def test_impulse_gate_freezes_for_a_push_and_not_for_good(robot):
    """White innovations, then 0.1 s of 10 σ (a push): frozen through it and the hold, open again after; a lasting
    step of 10 σ freezes θ̂ for less than 2 s (the RMS learns it)."""
    config = AdaptationConfig(enabled=True, impulse_gate=4.0, impulse_hold_s=0.3)
    dt, rng = 0.02, np.random.default_rng(5)
    for lasting in (False, True):
        adaptation = InertialAdaptation(robot, config)
        frozen = []
        for k in range(400):
            t = k * dt
            e = rng.normal(size=robot.nv)
            if 3.0 <= t < (8.0 if lasting else 3.1):
                e[0] += 10.0
            frozen.append(adaptation.impulsive(t, e, dt))
        frozen = np.array(frozen)
        times = np.arange(400) * dt
        assert not frozen[times < 2.9].any()  # noise alone never trips it (4 σ of the 0.1-s filtered innovation)
        assert frozen[(times >= 3.04) & (times < 3.3)].all()
        if lasting:
            assert frozen.sum() * dt < 2.0 and not frozen[times > 5.5].any()
        else:
            assert not frozen[times >= 3.6].any()


def test_no_impulse_gate_never_freezes(robot):
    adaptation = InertialAdaptation(robot, AdaptationConfig(enabled=True, impulse_gate=None))
    assert not any(adaptation.impulsive(0.02 * k, np.full(robot.nv, 100.0 * (k == 80)), 0.02) for k in range(200))


def _payload_run(**overrides):
    scenario = load_scenario("navigation-sine")
    gate = overrides.pop("impulse_gate", "default")
    if gate != "default":
        e = scenario.estimator
        adaptation = dataclasses.replace(e.adaptation, impulse_gate=gate)
        scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(e, adaptation=adaptation))
    return run_scenario(scenario, plots=False, payload_kg=2.0, payload_frame="left", **overrides).summary.to_dict()


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_a_push_does_not_enter_the_inertial_estimate(direction):
    """navigation-sine, 2 kg left, sensor noise, 10 N·s on the torso at 4 s: with the impulse gate it tracks (4.4 /
    6.3 mm, bound nominal + 5 mm); fitted as inertia, the push leaves a wrong model for seconds (off-track at 33.7
    mm / 8.5 mm)."""
    push = (Push(4.0, 100.0, 0.1, direction),)
    gated = _payload_run(pushes=push, noise=1.0)
    assert gated["status"] == "ok" and gated["tracking_error_m"]["rms_after_transient"] <= 0.0015 + 0.005
    ungated = _payload_run(pushes=push, noise=1.0, impulse_gate=None)
    rms = gated["tracking_error_m"]["rms_after_transient"]
    assert ungated["status"] != "ok" or ungated["tracking_error_m"]["rms_after_transient"] > rms + 0.001


def test_adaptation_with_an_identified_latency():
    """2 kg left and 2 steps of latency the controller is not told: the identification finds 2 with the adaptation
    on, and the run tracks at 3.3 mm (14.0 without the adaptation; bound nominal + 5 mm)."""
    summary = _payload_run(delay_steps=2)
    assert summary["disturbance_estimate"]["delay_steps"]["final"] == 2
    assert summary["status"] == "ok" and summary["tracking_error_m"]["rms_after_transient"] <= 0.0015 + 0.005
    assert _payload_run(delay_steps=2, adaptation=False)["tracking_error_m"]["rms_after_transient"] > 0.0065


def test_scale_column_is_the_other_links_parameters(robot):
    """The scale's column is π₀ of every link but the adapted body (zero on the body's joint), so that the plant
    with all links × s equals π₀ + C θ with scale = s − 1 on those links, exactly."""
    params = parameter_set(robot, bodies=("body",), payloads=(), scale=True)
    k = params.names.index("scale")
    body = params.joints[0]
    column = params.C[:, k]
    assert not np.any(column[10 * (body - 1) : 10 * body])
    plant = perturb_robot(robot, ModelPerturbation(mass_scale=1.2, inertia_scale=1.2))
    others = np.ones(params.pi_nominal.size, dtype=bool)
    others[10 * (body - 1) : 10 * body] = False
    theta = np.zeros(params.p)
    theta[k] = 0.2
    np.testing.assert_allclose(
        dynamic_parameters(plant.model)[others], (params.pi_nominal + params.C @ theta)[others], atol=1e-12
    )


def test_an_estimate_at_a_physical_bound_starts_over(robot):
    """Residuals that only a body several times its mass would explain drive ξ̂ to its bound: the filter starts over from
    the prior (θ̂ = 0) instead of holding a runaway value."""
    adaptation = InertialAdaptation(robot, AdaptationConfig(enabled=True, filter_s=0.0))
    j = adaptation.parameters.names.index("body.mass")
    columns = np.zeros((robot.nv, adaptation.p))
    columns[2, j] = 1.0
    for _ in range(200):
        adaptation.update(-np.r_[0.0, 0.0, 20.0, np.zeros(robot.nv - 3)], columns, 0.02)  # y₀ = b − Φ S ξ
        if adaptation.restarts:
            break
    assert adaptation.restarts == 1 and not np.any(adaptation.xi)


def test_unset_means_on_unless_the_friction_estimate_or_the_observer_is(robot):
    default = EstimatorConfig()
    assert DisturbanceEstimator(robot, default).adaptation is not None
    assert DisturbanceEstimator(robot, dataclasses.replace(default, friction=True)).adaptation is None
    assert DisturbanceEstimator(robot, dataclasses.replace(default, observer=True)).adaptation is None
    forced = dataclasses.replace(default, friction=True, adaptation=AdaptationConfig(enabled=True))
    assert DisturbanceEstimator(robot, forced).adaptation is not None
    both = dataclasses.replace(default, observer=True, adaptation=AdaptationConfig(enabled=True))
    with pytest.raises(ConfigError, match="observer"):
        DisturbanceEstimator(robot, both)


def test_new_adaptation_keys_reach_the_config(tmp_path):
    table = {"adaptation": {"impulse_gate": 0, "impulse_hold_s": 0.5, "bias_process_noise": 0.002}}
    config = scenario_from_dict(BASE | {"estimator": table}, tmp_path / "s.toml").estimator.adaptation
    assert config.impulse_gate is None and config.impulse_hold_s == 0.5 and config.bias_process_noise == 0.002
    assert config.enabled is None  # unset: decided by the estimator (on unless observer or friction estimate)


def test_the_adaptation_holds_the_idle_arm_of_lighter_links():
    """helix, links × 0.7 (reduced plant): with ŵ alone the idle left arm drifts past its elbow limit
    (test_estimator.py); with the adaptation's scale on the arms it stays within its limits and the run is ok."""
    s = run_scenario("helix", duration=8.0, transient=5.0, mass_scale=0.7, inertia_scale=0.7).summary.to_dict()
    assert s["status"] == "ok", s["message"]
    assert s["joint_limits"]["violations"] == []
