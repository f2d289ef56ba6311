"""The first iteration (no previous plan): eq. (9) linearized about x^k held, not about the runaway pitch.

Zero inputs rolled out from a tilted start let φ run past π/2 over the preview, and the QP linearized
there pushed the wheels the wrong way (ALTER-EGO fell within 0.2 s from 0.25 rad). Held at x^k, the
first plan drives the wheels under the body and the robot recovers.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.problem import build_problem
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario


def _tilted(phi: float | None, v_phi: float = 0.0):
    scenario = load_scenario("navigation-sine")
    nu = (0.0, 0.0, v_phi, 0.0, 0.0, 0.0, 0.0)
    return dataclasses.replace(scenario, initial_state=dataclasses.replace(scenario.initial_state, phi=phi, nu=nu))


def test_the_first_auxiliary_trajectory_holds_the_state():
    problem = build_problem(_tilted(0.25))
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    q, nu = problem.initial_state.q, problem.initial_state.nu
    aux = ctrl.initial_auxiliary(q, nu)
    np.testing.assert_array_equal(aux.q, np.tile(q, (problem.config.horizon + 1, 1)))
    np.testing.assert_array_equal(aux.nu, np.tile(nu, (problem.config.horizon + 1, 1)))
    assert not aux.u.any()


@pytest.mark.parametrize("phi, sign", [(0.25, 1.0), (0.3, 1.0), (-0.3, -1.0)])
def test_the_first_torque_drives_the_wheels_under_a_tilted_body(phi, sign):
    """Leaning forward (φ > 0) both wheels push forward, and the plan brings φ back near φ*."""
    problem = build_problem(_tilted(phi))
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    plan = ctrl.plan(0.0, RobotState(q=problem.initial_state.q.copy(), nu=problem.initial_state.nu.copy()))
    assert plan.qp_ok
    assert np.all(sign * plan.tau[:2] > 0)
    assert abs(plan.prediction.q[-1, 3]) < 0.1


@pytest.mark.parametrize("phi, v_phi", [(0.3, 0.0), (-0.4, 0.0), (None, 2.0), (None, -1.5)], ids=str)
def test_a_tilted_or_rotating_start_is_recovered(phi, v_phi):
    """Both directions, and at φ* with a pitch rate: up, and on the path (RMS after 3 s ≤ 15 mm; fell before)."""
    summary = run_scenario(_tilted(phi, v_phi), duration=6.0, transient=3.0).summary
    assert summary.status == "ok", summary.message
    assert summary.tracking_error_m.rms_after_transient < 0.015
