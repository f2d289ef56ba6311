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


def test_identification_without_latency_changes_nothing():
    """No latency, no noise: d̂ stays 0 and the run is the one without identification."""
    found = run_scenario(_with_identification("helix"), plots=False, duration=4.0)
    plain = run_scenario("helix", plots=False, duration=4.0)
    assert found.summary.to_dict()["disturbance_estimate"]["delay_steps"]["final"] == 0
    assert np.all(found.simulation.log.extra["delay_steps"] == 0)
    np.testing.assert_allclose(found.simulation.log.tau, plain.simulation.log.tau, atol=1e-9)


@pytest.mark.parametrize(
    ("line", "says"),
    [
        ("max_delay_steps = 0", "max_delay_steps"),
        ("max_delay_steps = 51", "max_delay_steps: must be ≤ 50"),
        ("delay_filter_s = -1", "delay_filter_s"),
        ('identify_delay = "yes"', "identify_delay"),
    ],
)
def test_bad_identification_settings_are_one_line_errors(tmp_path, line, says):
    path = tmp_path / "s.toml"
    path.write_text((SCENARIO_DIR / "navigation-sine.toml").read_text() + f"\n[estimator]\n{line}\n")
    with pytest.raises(ConfigError, match=says) as e:
        load_scenario(str(path))
    assert "\n" not in str(e.value)
