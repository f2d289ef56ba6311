"""The state observer (wipmpc/ismpc/observer.py): a Kalman filter on (ν, w) of eq. (2')."""

from __future__ import annotations

import dataclasses
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import random_state

from wipmpc.dynamics.forward_dynamics import ReducedDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.experiments.campaign.sampling import reproduce_command, sample_run
from wipmpc.experiments.campaign.spec import campaign_from_dict, fingerprint
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.estimator import DisturbanceEstimator, EstimatorConfig
from wipmpc.problem import build_problem
from wipmpc.run import apply_overrides, run_scenario
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario, scenario_from_dict
from wipmpc.simulation import make_plant

SIGMA = 0.01  # the default sensor's σ_ν at noise = 1


def _truth(steps: int, force: np.ndarray | None = None, scenario: str = "navigation-sine"):
    """A balancing robot: (robot, dt, states, torques) of the closed loop on the exact model (no noise).

    The controller (estimator off) balances and tracks; the truth is integrated with the model's
    own dynamics (RK4, 4 substeps per step) with the generalized force ``force`` of eq. (2').
    """
    problem = build_problem(apply_overrides(load_scenario(scenario), estimator=False))
    robot, dt = problem.robot, problem.config.dt
    controller = ISMPC(robot, problem.task, problem.reference, problem.config)
    friction = robot.friction if robot.friction is not None and robot.friction.modeled else None
    dynamics = ReducedDynamics(robot, friction)
    q, nu = np.array(problem.initial_state.q, dtype=float), np.array(problem.initial_state.nu, dtype=float)
    states, torques = [], []
    for k in range(steps):
        states.append(RobotState(q=q.copy(), nu=nu.copy()))
        tau = controller.plan(k * dt, states[-1]).tau
        torques.append(tau)
        q, nu = dynamics.rk4(q, nu, tau, dt, 4, force)
    return robot, dt, states, torques


def _observe(robot, dt, states, torques, config: EstimatorConfig, rng=None):
    """Feeds the (noisy, with ``rng``) measured states to an observer; returns (ν̂, ŵ, P_νν) per step."""
    estimator = DisturbanceEstimator(robot, config)
    previous = None
    nus, ws, Ps = [], [], []
    for k, (state, tau) in enumerate(zip(states, torques)):
        nu = state.nu if rng is None else state.nu + rng.normal(0.0, SIGMA, robot.nv)
        w = estimator.update(k * dt, RobotState(q=state.q, nu=nu), previous)
        nus.append(estimator.nu_filtered.copy())
        ws.append(w.copy())
        Ps.append(np.diag(estimator.observer.velocity_covariance))
        previous = SimpleNamespace(t=k * dt, tau=tau, measured=None)
    return np.array(nus), np.array(ws), np.array(Ps)


OBSERVER = EstimatorConfig(observer=True, velocity_noise=SIGMA)


def _residual_estimates(robot, dt, states, torques, rng):
    """ŵ of the residual filter (observer off, default settings) on the same noisy measurements."""
    estimator = DisturbanceEstimator(robot, EstimatorConfig())
    previous, ws = None, []
    for k, (state, tau) in enumerate(zip(states, torques)):
        measured = RobotState(q=state.q, nu=state.nu + rng.normal(0.0, SIGMA, robot.nv))
        ws.append(estimator.update(k * dt, measured, previous).copy())
        previous = SimpleNamespace(t=k * dt, tau=tau, measured=measured)
    return None, np.array(ws), None


def test_predict_step_is_the_forward_dynamics_of_eq_2(robot):
    """ν̇ of the observer is eq. (2') (the forward dynamics), and its Heun step is second order."""
    rng = np.random.default_rng(3)
    estimator = DisturbanceEstimator(robot, dataclasses.replace(OBSERVER, friction=False))
    observer = estimator.observer
    friction = robot.friction if robot.friction is not None and robot.friction.modeled else None
    dynamics = ReducedDynamics(robot, friction)
    for _ in range(5):  # anywhere: ν̇ of eq. (2')
        q, nu = random_state(rng, robot)
        tau = rng.normal(0.0, 2.0, robot.n_u)
        w = rng.normal(0.0, 3.0, robot.nv)
        a, _ = observer.acceleration(q, nu, tau, w)
        np.testing.assert_allclose(a, dynamics.derivative(q, nu, tau, w)[1], rtol=1e-9, atol=1e-9)
    _, _, states, torques = _truth(40)
    w = np.r_[2.0, 0.5, 1.0, np.full(robot.nv - 3, 0.05)]  # N, N·m: a CoM offset's size
    for state, tau in list(zip(states, torques))[::8]:  # along a balancing motion: the step's accuracy
        errors = []
        for dt in (0.02, 0.01):  # one step against a fine RK4 integration of the same model
            q1, nu1 = dynamics.rk4(state.q, state.nu, tau, dt, 20, w)
            observer.start(state.q, state.nu, w)
            nu_prior, _ = observer.predict(q1, tau, w, np.eye(robot.nv), dt)
            errors.append(np.max(np.abs(nu_prior - nu1)))
        assert errors[0] < 0.5 * SIGMA  # measured: up to 2.4e-3 (an arm row), against the sensor's 0.01
        assert errors[1] < errors[0] / 4.0  # local error O(δ³): halving δ divides it by ~8


def test_filtered_velocity_is_much_less_noisy_than_the_measurement():
    """Balancing with σ_ν = 0.01 on every ν: the error of ν̂ has the variance the filter claims, ≪ σ²."""
    robot, dt, states, torques = _truth(150)
    nus, _, Ps = _observe(robot, dt, states, torques, OBSERVER, np.random.default_rng(0))
    truth = np.array([s.nu for s in states])
    settled = slice(50, None)  # after 1 s
    err_var = np.mean((nus[settled] - truth[settled]) ** 2, axis=0)
    P_steady = Ps[-1]
    assert np.all(P_steady <= SIGMA**2)  # never worse than the measurement
    assert P_steady[0] < 0.5 * SIGMA**2  # v: the model carries it (measured 0.26 σ²)
    assert np.all(err_var < 1.5 * P_steady)  # the error has the variance the filter claims
    # and ŵ is no longer a differentiated noise: its spread on v against the residual filter's
    _, ws_residual, _ = _residual_estimates(robot, dt, states, torques, np.random.default_rng(0))
    _, ws, _ = _observe(robot, dt, states, torques, OBSERVER, np.random.default_rng(0))
    assert np.std(ws[settled, 0]) < 0.6 * np.std(ws_residual[settled, 0])  # measured: 0.39 against 0.99 N


def test_estimate_converges_to_a_constant_disturbance_without_noise(robot):
    """An exactly modelled robot with a constant w of eq. (2'): ŵ → w within a second, ν̂ = ν."""
    w_true = np.zeros(robot.nv)
    w_true[:4] = [4.0, 1.0, -2.0, 0.5]  # N on v, N·m on ω, v_φ, the first arm joint
    robot, dt, states, torques = _truth(100, w_true)
    nus, ws, _ = _observe(robot, dt, states, torques, OBSERVER)
    after = ws[50:]  # from 1 s on
    assert np.max(np.abs(after - w_true)) < 0.05 * np.max(np.abs(w_true)) + 0.05
    truth = np.array([s.nu for s in states])
    assert np.max(np.abs(nus[50:] - truth[50:])) < 1e-3


def _rms(name: str, duration: float, mpc: dict | None = None, **overrides) -> tuple[float, bool]:
    run = run_scenario(load_scenario(name).with_overrides(mpc=mpc or {}), duration=duration, **overrides)
    s = run.summary.to_dict()
    return s["tracking_error_m"]["rms_after_transient"], s["criterion"]["met"]


def test_hand_circle_with_sensor_noise_meets_its_criterion_with_the_observer():
    """hand-circle, default sensor noise, on the paper's grid (δ_p = δ) and gain (K = I): the observer tracks
    within the criterion, the residual filter does not. (On the files' grid, δ_p = 0.036 s, both do: 12.0 /
    13.0 mm; at K = 2 I on the paper's grid both do too.)"""
    paper = {"stage_dt": 0.02, "K": 1.0}
    with_observer, met = _rms("hand-circle", 10.0, paper, noise=1.0, observer=True)
    without, met_without = _rms("hand-circle", 10.0, paper, noise=1.0, observer=False)
    assert met and not met_without
    assert with_observer < 0.7 * without  # measured over 10 s: 21 vs 42 mm


def test_nominal_runs_are_unchanged_by_the_observer():
    """No noise, exact model: the observer's ν̂ is the measured ν; the same tracking."""
    on, _ = _rms("navigation-sine", 8.0, observer=True)
    off, _ = _rms("navigation-sine", 8.0, observer=False)
    assert abs(on - off) < 0.03 * off


def test_plan_starts_from_the_filtered_velocity_and_reset_clears_it():
    problem = build_problem(apply_overrides(load_scenario("navigation-sine"), observer=True, noise=1.0))
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant = make_plant(problem)
    plant.reset(problem.initial_state)
    rng = np.random.default_rng(1)
    for k in range(10):
        state = plant.state
        noisy = RobotState(q=state.q, nu=state.nu + rng.normal(0.0, SIGMA, problem.robot.nv))
        plan = controller.plan(k * problem.config.dt, noisy)
        plant.step(plan.tau, problem.config.dt)
        assert plan.nu_filtered is not None
        np.testing.assert_array_equal(plan.prediction.nu[0], plan.nu_filtered)
        np.testing.assert_array_equal(plan.measured.nu, noisy.nu)
    assert not np.array_equal(plan.nu_filtered, plan.measured.nu)
    controller.reset()
    assert controller.estimator.nu_filtered is None and controller.estimator.observer.nu is None
    plan = controller.plan(0.0, plant.state)  # the first measurement initializes ν̂
    np.testing.assert_array_equal(plan.nu_filtered, plant.state.nu)
    off = build_problem(load_scenario("navigation-sine"))
    assert ISMPC(off.robot, off.task, off.reference, off.config).plan(0.0, plant.state).nu_filtered is None


@pytest.mark.parametrize("d", [1, 2])
def test_known_latency_predicts_from_the_filtered_state(d: int):
    """Exact model, no noise, delay = latency = d: the plan still starts at the true current state."""
    problem = build_problem(apply_overrides(load_scenario("navigation-sine"), latency_steps=d, observer=True))
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant = make_plant(problem)
    plant.reset(problem.initial_state)
    seen: list[RobotState] = []
    errors, w_peak = [], 0.0
    for k in range(80):
        seen.append(plant.state)
        truth = seen[-1]
        plan = controller.plan(k * problem.config.dt, seen[max(0, k - d)])  # x(t_{k−d})
        errors.append(
            max(np.max(np.abs(plan.prediction.q[0] - truth.q)), np.max(np.abs(plan.prediction.nu[0] - truth.nu)))
        )
        w_peak = max(w_peak, float(np.max(np.abs(plan.disturbance))))
        plant.step(plan.tau, problem.config.dt)
    assert max(errors[25:]) < 1e-4  # the delayed measurements paired with the torques that made them
    assert max(errors) < 2e-3  # the first steps: the diffuse prior of ŵ (far below σ_ν of a sensor)
    assert w_peak < 0.05  # and ŵ stays near zero (the latency not told would give tens of N·m)


BASE = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())


def test_observer_lists_need_one_entry_per_nu_and_adaptation_is_refused(tmp_path):
    scenario = scenario_from_dict(BASE | {"estimator": {"observer_process_noise": [1e-6] * 3}}, tmp_path / "s.toml")
    with pytest.raises(ConfigError, match=r"observer_process_noise needs 7 entries.*got 3"):
        build_problem(scenario)
    ok = scenario_from_dict(BASE | {"estimator": {"observer": True}}, tmp_path / "s.toml")
    with pytest.raises(ConfigError) as e:  # the adaptation switched on from the command line
        ISMPC(*_controller_args(apply_overrides(ok, adaptation=True)))
    assert "\n" not in str(e.value) and "observer" in str(e.value)
    # the adaptation is on by default: the observer alone replaces it, in a file and from the command line
    assert ISMPC(*_controller_args(ok)).estimator.adaptation is None
    cli = apply_overrides(load_scenario("navigation-sine"), observer=True)
    assert ISMPC(*_controller_args(cli)).estimator.adaptation is None
    assert ISMPC(*_controller_args(load_scenario("navigation-sine"))).estimator.adaptation is not None


def _controller_args(scenario):
    problem = build_problem(scenario)
    return problem.robot, problem.task, problem.reference, problem.config


def test_campaign_sets_each_runs_observer(tmp_path):
    from wipmpc.experiments.campaign.execute import _scenario_of as run_scenario_of

    campaign = {"name": "t", "scenarios": ["navigation-sine"], "runs": 3, "seed": 4, "sensing": {"noise": 1.0}}
    path = tmp_path / "c.toml"
    plain = campaign_from_dict(campaign, path)
    observed = campaign_from_dict({**campaign, "estimator": {"observer": True}}, path)
    assert plain.observer is None and observed.observer is True
    assert fingerprint(plain) != fingerprint(observed)
    for i in range(3):
        a, b = sample_run(plain, i), sample_run(observed, i)
        assert a.disturbances == b.disturbances
        assert "--observer" in reproduce_command(b) and "observer" not in reproduce_command(a)
        assert run_scenario_of(b).estimator.observer and not run_scenario_of(a).estimator.observer
