"""The torque-margin-aware preferred posture of L_a (``[mpc] posture_margin``, :mod:`wipmpc.ismpc.posture`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.ismpc.posture import PostureMargin, TorqueMarginPosture
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario


@pytest.fixture(scope="module")
def helix():
    return build_problem(load_scenario("helix"))


def _posture(problem, share=0.7):
    cfg = problem.config
    pitch = BatchPitchDynamics(problem.robot)
    return TorqueMarginPosture(
        problem.robot, problem.task, pitch, cfg.q_a_preferred, cfg.W_p, PostureMargin(share=share), cfg.dt
    )


def _arm_up(problem):
    q = problem.initial_state.q.copy()
    q[4:6] = [1.6, 0.1]  # the right arm forward, about where nominal helix holds it
    return q


def _gravity(problem, q):
    robot = problem.robot
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), robot.pin_configuration(q))
    return np.asarray(g)[robot.idx_v_a]


def test_load_scale_from_the_disturbance_estimate(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    w = np.zeros(helix.robot.nv)
    w[3:] = (1 - 1.2) * _gravity(helix, q)  # ŵ of links 1.2 times heavier: w = (1 − s) g
    posture.update(q, w, np.array([0.35, -0.189, 0.87]))
    assert posture.scale == pytest.approx(1.2, abs=1e-9)


def test_nominal_load_leaves_the_preferred_posture(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    target = helix.reference.evaluate(np.array([0.9]))[0][0]
    for _ in range(20):
        out = posture.update(q, np.zeros(helix.robot.nv), target)
    assert posture.beta == 0.0
    np.testing.assert_array_equal(out, helix.config.q_a_preferred)


def test_heavier_links_bend_the_preferred_elbow_to_a_posture_with_margin(helix):
    posture = _posture(helix)
    q = _arm_up(helix)
    w = np.zeros(helix.robot.nv)
    w[3:] = (1 - 1.2) * _gravity(helix, q)
    target = helix.reference.evaluate(np.array([0.9]))[0][0]
    for _ in range(50):
        out = posture.update(q, w, target)
    assert posture.beta == 1.0
    assert posture.utilization(posture.p0) > 0.97  # the straight arm L_a asks for: at the limit
    assert posture.utilization(posture.p1) < 0.75  # the shifted posture: within μ (+ the hinge's slack)
    h1, _ = helix.task.values_and_jacobians(posture._q(posture.p1)[None])
    assert np.linalg.norm(h1[0] - target) < 0.01  # it still reaches the target
    assert out[1] - helix.config.q_a_preferred[1] > 0.3  # the right elbow bent (forearm toward vertical)


def test_on_by_default_for_a_hand_task_and_in_the_controller(helix):
    from wipmpc.ismpc.config import ISMPCConfig
    from wipmpc.ismpc.posture import DEFAULT_SHARE

    assert helix.config.posture_margin == DEFAULT_SHARE == 0.7
    assert build_problem(load_scenario("navigation-sine")).config.posture_margin == 0.0  # a ground task
    assert ISMPCConfig().posture_margin == 0.0
    from wipmpc.ismpc.budget import StepBudget
    from wipmpc.ismpc.controller import ISMPC

    # no CPU budget: on a loaded machine the first step of helix can spend its 10 ms before the solve
    cfg = dataclasses.replace(helix.config, posture_margin=0.7, torque_configuration=True, step_budget=StepBudget())
    controller = ISMPC(helix.robot, helix.task, helix.reference, cfg)
    assert controller.posture is not None
    plan = controller.plan(0.0, helix.initial_state)
    assert plan.qp_ok
