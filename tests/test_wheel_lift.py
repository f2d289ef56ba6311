"""The reduced plant has no roll: a motion whose roll moment would lift a wheel fails its criterion there."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.metrics import GRAVITY, wheel_lift
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario


def _circle_log(robot, v: float, omega: float, seconds: float = 2.0):
    """The base on a circle at speed v and turn rate ω, pitch and arms still."""
    t = np.arange(0.0, seconds, 0.02)
    theta = omega * t
    q = np.zeros((t.size, robot.nq))
    q[:, 0], q[:, 1], q[:, 2] = v / omega * np.sin(theta), v / omega * (1 - np.cos(theta)), theta
    return SimpleNamespace(t=t, q=q)


@pytest.mark.parametrize("v, omega", [(0.5, 1.0), (1.0, 3.0), (-0.8, -2.0)])
def test_the_roll_ratio_of_a_steady_turn_is_the_centripetal_moment(robot, v, omega):
    """Steady turn: a_lat = v ω at the CoM's height h and lateral offset y_c: ratio |g y_c − v ω h| / (g a)."""
    log = _circle_log(robot, v, omega)
    data = robot.model.createData()
    c = pin.centerOfMass(robot.model, data, robot.pin_configuration(log.q[0]))
    # the CoM runs on its own circle about the turn's centre, at v/ω to the left of the axle: its lateral
    # acceleration in the heading frame is ω² (v/ω − y_c) = v ω − ω² y_c
    a_lat = v * omega - omega**2 * c[1]
    expected = abs(GRAVITY * c[1] - a_lat * c[2]) / (GRAVITY * robot.a)
    assert wheel_lift(robot, log)["max_ratio"] == pytest.approx(expected, rel=0.02)


def test_standing_still_lifts_nothing(robot):
    log = SimpleNamespace(t=np.arange(0.0, 1.0, 0.02), q=np.zeros((50, robot.nq)))
    lift = wheel_lift(robot, log)
    assert lift["first_lift_s"] is None and lift["max_ratio"] < 0.05


def test_a_sine_too_fast_for_the_wheels_track_is_not_ok_on_the_reduced_plant():
    """0.8 m/s, amplitude 0.3 m, λ 1 m: lateral acceleration ≈ 7.6 m/s² at the crests; MuJoCo lifts a wheel at 1.0 s
    and falls; the reduced plant tracked it at 5 mm and said ok."""
    scenario = load_scenario("navigation-sine")
    params = dict(scenario.reference.params, speed=0.8, amplitude=0.3)
    scenario = dataclasses.replace(scenario, reference=dataclasses.replace(scenario.reference, params=params))
    summary = run_scenario(scenario, duration=3.0, transient=1.5).summary
    assert summary.status == "off-track"
    assert "a wheel would lift" in summary.message
    assert 0.8 < summary.wheel_lift["first_lift_s"] < 1.3
    nominal = run_scenario("navigation-sine", duration=3.0, transient=1.5).summary
    assert nominal.wheel_lift["max_ratio"] < 0.3 and nominal.status == "ok"
