"""Closed-loop outcomes of the paper's two scenarios on the robot's own full model (1)-(2)."""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.run import run_scenario


@pytest.fixture(scope="module")
def navigation():
    return run_scenario("navigation-sine")


@pytest.fixture(scope="module")
def helix():
    return run_scenario("helix")


def test_navigation_sine_tracks_and_balances(navigation):
    s = navigation.summary
    assert s.status == "ok" and s.sim_time_s >= 10.0 and s.criterion.met
    assert s.tracking_error_m.rms_after_transient <= 0.015
    assert s.transient_s <= 5.0
    assert s.torque_limit_violations == 0
    assert s.qp_failures == 0
    assert s.torque_nm.alternating_share <= 0.02
    log = navigation.log
    # the commanded torque of eq. (17), before saturation, stays within τ_M
    assert np.all(np.abs(log.tau_commanded) <= log.tau_limit + 1e-6)
    # whole-body: the arms take part although the task does not involve them
    assert np.max(np.abs(log.q[:, 4:])) > 0.01
    # balance: the pitch stays near its equilibrium and η_u stays bounded
    assert np.max(np.abs(log.q[:, 3])) < 0.3


def test_helix_tracks_and_balances(helix):
    s = helix.summary
    assert s.status == "ok" and s.sim_time_s >= 10.0
    assert s.tracking_error_m.rms_after_transient <= 0.025
    assert s.torque_limit_violations == 0
    assert s.torque_nm.alternating_share <= 0.02
    log = helix.log
    assert np.all(np.abs(log.tau_commanded) <= log.tau_limit + 1e-6)


@pytest.mark.parametrize("name", ["navigation-sine", "helix"])
def test_without_stability_constraint_the_robot_falls(name):
    run = run_scenario(name, stability_constraint=False, duration=4.0)
    assert run.status == "fell" and run.summary.exit_status == 4
    assert np.max(np.abs(run.log.q[:, 3])) > 0.5
