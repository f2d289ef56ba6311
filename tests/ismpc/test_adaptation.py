"""Online adaptation of the inertial parameters (issue 9): the regressor, the estimate, the closed loop."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

from wipmpc.disturbances import with_overrides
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


def _closed_loop(perturbation: dict, seconds: float, name: str = "navigation-sine"):
    """(controller, plant robot, θ̂ per step, times) on the reduced plant."""
    scenario = load_scenario(name)
    scenario = dataclasses.replace(scenario, disturbances=with_overrides(scenario.disturbances, **perturbation))
    adaptation = dataclasses.replace(scenario.estimator.adaptation, enabled=True)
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
    """2 kg in the left hand, navigation-sine: m̂ within 20 % from 3 s on, 15 % at 8 s; right hand ≤ 0.1 kg at 8 s."""
    ctrl, _, theta, t = _closed_loop({"payload_kg": 2.0, "payload_frame": "left"}, 8.0)
    names = ctrl.estimator.adaptation.parameters.names
    left, right = names.index("payload[left_hand].mass"), names.index("payload[right_hand].mass")
    late = t >= 3.0
    assert np.all(np.abs(theta[late, left] - 2.0) <= 0.4), theta[late, left].min()
    assert abs(theta[-1, left] - 2.0) <= 0.3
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
    ctrl, robot, _, _ = _closed_loop({"payload_kg": 2.0, "payload_frame": "left"}, 1.0)
    nominal = dynamic_parameters(robot.model)
    assert ctrl.robot.model is not robot.model
    assert np.any(np.abs(dynamic_parameters(ctrl.robot.model) - nominal) > 0.1)  # the payload is in it
    ctrl.reset()
    np.testing.assert_allclose(dynamic_parameters(ctrl.robot.model), nominal)
    assert not np.any(ctrl.estimator.inertial_estimate)


# --- the closed loop through run_scenario -----------------------------------------------------


@pytest.mark.parametrize("adaptation", [False, True])
def test_navigation_sine_with_a_2kg_payload_tracks_within_nominal_plus_5mm_with_adaptation(adaptation):
    """Nominal 1.5 mm; 2 kg in the left hand: 11.4 mm with ŵ alone, 2.2 mm with the adaptation (bound: nominal
    + 5 mm)."""
    s = run_scenario("navigation-sine", plots=False, adaptation=adaptation, payload_kg=2.0, payload_frame="left")
    summary = s.summary.to_dict()
    rms = summary["tracking_error_m"]["rms_after_transient"]
    inertial = summary["disturbance_estimate"].get("inertial")
    if adaptation:
        assert summary["status"] == "ok" and rms <= 0.0015 + 0.005
        assert 1.6 <= inertial["final"]["payload[left_hand].mass"] <= 2.2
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
    table = {"adaptation": {"enabled": True, "bodies": [], "payloads": ["right"], "process_noise": 0.0}}
    scenario = scenario_from_dict(BASE | {"estimator": table}, tmp_path / "s.toml")
    problem = build_problem(scenario)
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    assert ctrl.estimator.adaptation.parameters.names == ("payload[right_hand].mass",)
    off = build_problem(
        dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, adaptation=AdaptationConfig()))
    )
    assert ISMPC(off.robot, off.task, off.reference, off.config).estimator.adaptation is None  # off by default


def test_set_dynamic_parameters_round_trips(robot):
    model = pin.Model(robot.model)
    pi = dynamic_parameters(model)
    set_dynamic_parameters(model, pi)
    np.testing.assert_allclose(dynamic_parameters(model), pi, atol=1e-12)
