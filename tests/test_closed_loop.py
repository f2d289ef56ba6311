"""Closed-loop outcomes of the paper's two scenarios on the robot's own full model (1)-(2)."""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.metrics import summarize
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario
from wipmpc.simulation import simulate


def _run(name: str, **mpc):
    scenario = load_scenario(name).with_overrides(mpc=mpc)
    result = simulate(build_problem(scenario))
    return result, summarize(result, scenario.name, scenario.simulation.transient, scenario.mpc.stability_constraint)


@pytest.fixture(scope="module")
def navigation():
    return _run("navigation-sine")


@pytest.fixture(scope="module")
def helix():
    return _run("helix")


def test_navigation_sine_tracks_and_balances(navigation):
    result, s = navigation
    assert s["status"] == "ok" and s["sim_time_s"] >= 10.0
    assert s["tracking_error_m"]["rms_after_transient"] <= 0.015
    assert s["transient_s"] <= 5.0
    assert s["torque_limit_violations"] == 0
    assert s["qp_failures"] == 0
    # whole-body: the arms take part although the task does not involve them
    assert np.max(np.abs(result.log.q[:, 4:])) > 0.01
    # balance: the pitch stays near its equilibrium and η_u stays bounded
    assert np.max(np.abs(result.log.q[:, 3])) < 0.3


def test_helix_tracks_and_balances(helix):
    result, s = helix
    assert s["status"] == "ok" and s["sim_time_s"] >= 10.0
    assert s["tracking_error_m"]["rms_after_transient"] <= 0.025
    assert s["torque_limit_violations"] == 0
    assert np.all(np.abs(result.log.tau) <= result.log.tau_limit + 1e-9)


@pytest.mark.parametrize("name", ["navigation-sine", "helix"])
def test_without_stability_constraint_the_robot_falls(name):
    scenario = load_scenario(name).with_overrides(mpc={"stability_constraint": False}, simulation={"duration": 4.0})
    result = simulate(build_problem(scenario))
    assert result.status == "fell"
    assert np.max(np.abs(result.log.q[:, 3])) > 0.5
