"""Identifying an untold measurement latency (wipmpc.ismpc.latency_id, [estimator] identify_delay)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wipmpc.errors import ConfigError
from wipmpc.ismpc.latency_id import DelayIdentifier
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario


@pytest.mark.parametrize("d", [0, 1, 2, 3])
def test_identifier_finds_the_pairing_of_synthetic_residuals(d):
    """base = w + noise + E τ_{k−1−d}: the candidate j = d leaves only w + noise, and wins within 0.5 s."""
    rng = np.random.default_rng(d)
    nv, n_u, dt = 7, 6, 0.02
    E = rng.standard_normal((nv, n_u))
    w = rng.standard_normal(nv)
    R = np.full(nv, 1.0)
    ident = DelayIdentifier(3, 0.5)
    torques: list[np.ndarray] = [rng.standard_normal(n_u) for _ in range(4)]  # newest first
    found_at = None
    for k in range(200):
        torques.insert(0, torques[0] + rng.standard_normal(n_u))  # a torque that moves as much as the noise
        base = w + E @ torques[d] + rng.standard_normal(nv)  # the interval was driven by τ_{k−1−d}
        if ident.update(base, torques, E, R, dt) == d and found_at is None:
            found_at = k
        elif ident.delay != d:
            found_at = None
    assert ident.delay == d and found_at is not None and found_at * dt <= 0.5


def _with_identification(name: str):
    scenario = load_scenario(name)
    return dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, identify_delay=True))


def test_untold_latency_is_identified_and_tracked_like_a_told_one():
    """navigation-sine on the reduced plant with noise, a CoM error and 2 steps of delay nobody told it."""
    common = dict(delay_steps=2, noise=1.0, seed=1, com_offset=(0.03, 0.0, 0.0), plots=False)
    found = run_scenario(_with_identification("navigation-sine"), **common).summary.to_dict()
    told = run_scenario("navigation-sine", latency_steps=2, **common).summary.to_dict()
    assert found["status"] == "ok"
    assert found["disturbance_estimate"]["delay_steps"]["final"] == 2
    assert found["disturbance_estimate"]["delay_steps"]["settled_s"] < 1.0
    rms, rms_told = (s["tracking_error_m"]["rms_after_transient"] for s in (found, told))
    assert rms < 1.3 * rms_told + 1e-3


def _initial(name: str, initial: int | None):
    scenario = _with_identification(name)
    return dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, initial_delay_steps=initial))


def test_identification_without_latency_settles_on_zero():
    """No latency, no noise. With one Q on every row (the default; a faster base_process_noise waits for a
    trusted pairing, which the run without identification has from the start) and d̂ = 0 until a candidate
    wins, the run is the one without identification (torques to 1e-9); from the hedge d̂ = 3 the
    identification is at 0 within 0.3 s and tracks as well."""

    def one_q(scenario):
        return dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, base_process_noise=None))

    found = run_scenario(one_q(_with_identification("helix")), plots=False, duration=6.0)
    plain_one_q = run_scenario(one_q(load_scenario("helix")), plots=False, duration=6.0, identify_latency=False)
    assert np.all(found.simulation.log.extra["delay_steps"] == 0)
    np.testing.assert_allclose(found.simulation.log.tau, plain_one_q.simulation.log.tau, atol=1e-9)
    default = run_scenario(_with_identification("helix"), plots=False, duration=6.0)
    from_three = run_scenario(_initial("helix", 3), plots=False, duration=6.0)
    plain = run_scenario("helix", plots=False, duration=6.0, identify_latency=False)
    assert np.all(default.simulation.log.extra["delay_steps"] == 0)
    d_hat, t = from_three.simulation.log.extra["delay_steps"], from_three.simulation.log.t
    assert d_hat[0] == 3 and np.all(d_hat[t >= 0.3] == 0)
    rms_plain = plain.summary.to_dict()["tracking_error_m"]["rms_after_transient"]
    for run in (default, from_three):
        assert run.summary.to_dict()["tracking_error_m"]["rms_after_transient"] < 1.05 * rms_plain + 2e-4


def test_a_hard_start_needs_the_latency_hedged():
    """navigation-setpoint starts with its wheels near their limit. With 2 steps of delay nobody told it and
    d̂ = 0 until identified (at 0.18 s) the pitch was already past 0.4 rad and the robot fell (0.38 s);
    from the hedge d̂ = 3 (``initial_delay_steps``) it reaches the set-point, the latency identified as 2."""
    common = dict(delay_steps=2, plots=False, duration=5.0)
    low = run_scenario(_with_identification("navigation-setpoint"), **common).summary.to_dict()
    high = run_scenario(_initial("navigation-setpoint", 3), **common).summary.to_dict()
    assert low["status"] == "fell"
    assert high["status"] == "ok", high["message"]
    assert high["disturbance_estimate"]["delay_steps"]["final"] == 2
    assert high["disturbance_estimate"]["delay_steps"]["settled_s"] < 0.5


def test_a_switch_continues_from_the_winning_pairings_estimate():
    """navigation-circle, 2 untold steps, d̂ = 0 until identified: its wheels swing from −8 to +10 N·m in the
    first 0.15 s, and the wrong pairing's residuals carry those torque changes (ŵ on v reached 66 N). At the
    switch the estimate continues from the filter of the identified pairing, which saw the same intervals
    with the right torques: a few N on v instead of the −47 N the old pairing had then. (The swing of the
    first steps turns the base hard enough to lift a wheel at 0.7 s, which the reduced plant's wheel_lift
    says and MuJoCo shows: it falls at 1.34 s. The reduced plant stays up and tracks.)"""
    run = run_scenario(_with_identification("navigation-circle"), delay_steps=2, plots=False, duration=6.0)
    log = run.simulation.log
    d_hat, w = log.extra["delay_steps"], log.extra["disturbance"]
    k = int(np.flatnonzero(d_hat == 2)[0])  # the first step planned with d̂ = 2
    assert np.all(d_hat[k:] == 2)
    assert abs(w[k, 0]) < 5.0, w[k]
    summary = run.summary.to_dict()
    assert summary["tracking_error_m"]["rms_after_transient"] < 0.015, summary["message"]
    assert summary["status"] == "off-track" and "a wheel would lift" in summary["message"]


@pytest.mark.parametrize(
    ("line", "says"),
    [
        ("max_delay_steps = 0", "max_delay_steps"),
        ("max_delay_steps = 51", "max_delay_steps: must be ≤ 50"),
        ("delay_filter_s = -1", "delay_filter_s"),
        ('identify_delay = "yes"', "identify_delay"),
        ("initial_delay_steps = 4", "initial_delay_steps: must be ≤ max_delay_steps"),
        ("initial_delay_steps = -1", "initial_delay_steps"),
    ],
)
def test_bad_identification_settings_are_one_line_errors(tmp_path, line, says):
    path = tmp_path / "s.toml"
    path.write_text((SCENARIO_DIR / "navigation-sine.toml").read_text() + f"\n[estimator]\n{line}\n")
    with pytest.raises(ConfigError, match=says) as e:
        load_scenario(str(path))
    assert "\n" not in str(e.value)
