"""Known-latency compensation (wipmpc/ismpc/latency.py): prediction, estimator pairing, closed loop, settings."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
import pytest

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.experiments.campaign.sampling import reproduce_command, sample_run
from wipmpc.experiments.campaign.spec import campaign_from_dict, fingerprint
from wipmpc.ismpc import latency as latency_module
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.estimator import EstimatorConfig
from wipmpc.problem import build_problem
from wipmpc.run import apply_overrides, run_scenario
from wipmpc.scenarios.schema import load_scenario
from wipmpc.simulation import make_plant


def _delayed_loop(
    latency: int, delay: int, steps: int, estimator: bool = False, scenario: str = "navigation-sine"
) -> tuple[list, list[RobotState], ISMPC]:
    """The closed loop on the reduced plant with the measurement ``delay`` steps old (no noise).

    Returns the plans, the true states at the plans' times and the controller.
    """
    problem = build_problem(apply_overrides(load_scenario(scenario), latency_steps=latency, estimator=estimator))
    controller = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plant = make_plant(problem)
    plant.reset(problem.initial_state)
    state = plant.state
    seen: collections.deque[RobotState] = collections.deque(maxlen=delay + 1)
    plans, truth = [], []
    for k in range(steps):
        seen.append(state)
        plans.append(controller.plan(k * problem.config.dt, seen[0]))  # x(t_{k−d}) (x(0) before)
        truth.append(state)
        state = plant.step(plans[-1].tau, problem.config.dt)
    return plans, truth, controller


def _state_error(plan, state: RobotState) -> float:
    return float(max(np.max(np.abs(plan.prediction.q[0] - state.q)), np.max(np.abs(plan.prediction.nu[0] - state.nu))))


@pytest.mark.parametrize("d", [1, 2])
def test_predicted_state_equals_the_true_current_state_on_the_exact_model(d: int):
    plans, truth, _ = _delayed_loop(latency=d, delay=d, steps=80)
    errors = [_state_error(p, s) for p, s in zip(plans, truth)]
    assert max(errors) < 2e-5  # one RK4 step per 20 ms against the plant's four (measured 6e-6)
    # the measurement itself is far off: the prediction is what closes the gap
    lag = [max(np.max(np.abs(p.measured.q - s.q)), np.max(np.abs(p.measured.nu - s.nu))) for p, s in zip(plans, truth)]
    assert max(lag) > 100 * max(errors)


def test_prediction_with_the_plants_substeps_is_the_plants_integration(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(latency_module, "SUBSTEPS", 4)  # 5-ms RK4, the reduced plant's
    plans, truth, _ = _delayed_loop(latency=2, delay=2, steps=40)
    assert max(_state_error(p, s) for p, s in zip(plans, truth)) < 1e-9


def test_estimator_residual_pairs_the_delayed_measurements():
    """On the exact model ŵ stays near zero with the latency told; not told, the residual mixes torques."""

    def peak(latency: int, delay: int) -> float:
        plans, _, _ = _delayed_loop(latency=latency, delay=delay, steps=150, estimator=True)
        return float(np.max(np.abs([p.disturbance for p in plans])))

    exact = peak(0, 0)  # measured: 0.0031 (the trapezoidal residual's own error)
    told = peak(2, 2)  # 0.0031
    assert told < 1.5 * exact + 1e-3
    assert peak(0, 2) > 100.0 * told  # 33.5 (N·m on the pitch)


def test_latency_zero_is_todays_controller():
    """latency_steps = 0: no prediction, and the estimator's measured-state pairing equals the old x^k one."""
    problem = build_problem(apply_overrides(load_scenario("navigation-sine"), delay_steps=1, identify_latency=False))
    config = dataclasses.replace(problem.config, latency_steps=0)
    new = ISMPC(problem.robot, problem.task, problem.reference, config)
    old = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    assert new.latency is None
    plant = make_plant(problem)
    plant.reset(problem.initial_state)
    rng = np.random.default_rng(3)
    state = plant.state
    for k in range(60):
        noisy = RobotState(q=state.q + 1e-3 * rng.standard_normal(state.q.size), nu=state.nu)
        plan = new.plan(k * 0.02, noisy)
        reference = old.plan(k * 0.02, noisy)
        old._last_plan = dataclasses.replace(reference, measured=None)  # the estimator reads x^k, as before
        np.testing.assert_array_equal(plan.tau, reference.tau)
        np.testing.assert_array_equal(plan.measured.q, plan.prediction.q[0])
        state = plant.step(plan.tau, 0.02)


def test_reset_clears_the_torque_buffer():
    plans, _, controller = _delayed_loop(latency=2, delay=2, steps=5)
    assert controller.latency is not None and len(controller.latency.torques) == 2
    assert "latency" in plans[-1].timing_ms
    controller.reset()
    assert controller.latency.torques == ()
    measured = plans[-1].measured
    again = controller.plan(0.0, measured)
    np.testing.assert_array_equal(again.prediction.q[0], measured.q)  # nothing to predict through


def test_delay_two_tracks_with_the_latency_told_or_identified_and_not_without():
    """navigation-sine, 2 steps of delay, reduced plant: told 1.5 mm (the nominal figure), identified
    alike (wipmpc.ismpc.latency_id), neither told nor identified off its path (109 mm with ŵ alone; with
    the inertial adaptation, fitted to the wrong torques, it falls)."""
    told = run_scenario("navigation-sine", delay_steps=2, latency_steps=2).summary
    found = run_scenario("navigation-sine", delay_steps=2).summary
    blind = run_scenario("navigation-sine", delay_steps=2, identify_latency=False).summary
    assert told.status == "ok" and told.latency_steps == 2
    assert told.tracking_error_m.rms_after_transient < 0.0115
    assert found.status == "ok" and found.tracking_error_m.rms_after_transient < 0.0115
    assert blind.status != "ok" and not blind.tracking_error_m.rms_after_transient <= 0.03


def test_config_rejects_bad_latencies():
    base = ISMPCConfig.make(task_dim=2, n_a=4)
    for bad in (-1, 1.5, 26, True, "2"):
        with pytest.raises(ConfigError, match="latency_steps"):
            dataclasses.replace(base, latency_steps=bad)
    with pytest.raises(ConfigError, match="contradicts"):
        dataclasses.replace(base, latency_steps=2, estimator=EstimatorConfig(delay_steps=1))
    assert dataclasses.replace(base, latency_steps=2, estimator=EstimatorConfig(delay_steps=2)).latency_steps == 2


CAMPAIGN = {
    "name": "t",
    "scenarios": ["navigation-sine"],
    "runs": 6,
    "seed": 4,
    "sensing": {"noise": 1.0, "delay_steps": {"choice": [0, 1, 2]}},
}


def test_campaign_tells_each_run_its_drawn_delay(tmp_path):
    path = tmp_path / "c.toml"
    blind = campaign_from_dict(CAMPAIGN, path)
    told = campaign_from_dict({**CAMPAIGN, "sensing": {**CAMPAIGN["sensing"], "latency_known": True}}, path)
    assert not blind.latency_known and told.latency_known
    assert fingerprint(blind) != fingerprint(told)
    for i in range(6):
        a, b = sample_run(blind, i), sample_run(told, i)
        assert a.disturbances == b.disturbances  # the same draws
        assert a.latency_steps == 0 and b.latency_steps == b.disturbances.delay_steps
        assert b.sampled["latency_steps"] == b.latency_steps
        assert ("--latency" in reproduce_command(b)) == bool(b.latency_steps)
        assert "--latency" not in reproduce_command(a)


def test_campaign_tells_each_run_its_sensor_noise(tmp_path):
    """``[estimator] velocity_noise`` reaches every run's estimator and its reproduce command; draws unchanged."""
    from wipmpc.experiments.campaign.execute import _scenario_of as run_scenario_of

    path = tmp_path / "c.toml"
    blind = campaign_from_dict(CAMPAIGN, path)
    told = campaign_from_dict({**CAMPAIGN, "estimator": {"velocity_noise": 0.01}}, path)
    assert blind.velocity_noise is None and told.velocity_noise == 0.01
    assert fingerprint(blind) != fingerprint(told)
    for i in range(3):
        a, b = sample_run(blind, i), sample_run(told, i)
        assert a.disturbances == b.disturbances
        assert "--velocity-noise 0.01" in reproduce_command(b) and "--velocity-noise" not in reproduce_command(a)
        assert run_scenario_of(b).estimator.velocity_noise == 0.01
        assert run_scenario_of(a).estimator.velocity_noise is None
