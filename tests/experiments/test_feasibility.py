"""The least static load ℓ(r_d) of a hand target (wipmpc/experiments/feasibility.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.experiments.feasibility import StaticLoadProblem, least_loads, path_load
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.tasks.hand_position import HandPositionTask

LOW = np.array([0.35, -0.189, 0.70])  # the bottom of hand-circle's circle, the elbow's worst point


@pytest.fixture(scope="module")
def task(robot):
    return HandPositionTask(robot, "right")


def test_the_posture_found_holds_the_target_at_its_load(robot, task):
    """h(q) = r_d, φ = φ*(q_a), q_a within its limits, and ℓ = max_j |g_j(q)| / τ_M,j at that q."""
    found = StaticLoadProblem(robot, task).solve(LOW)
    q = found.q
    assert q is not None and found.reach_error_m < 1e-6
    np.testing.assert_allclose(task.value(q), LOW, atol=1e-6)
    assert q[3] == pytest.approx(PitchDynamics(robot).equilibrium_pitch(q), abs=1e-9)
    assert np.all(q[4:] >= np.asarray(robot.q_a_lower) - 1e-9) and np.all(q[4:] <= np.asarray(robot.q_a_upper) + 1e-9)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), robot.pin_configuration(q))
    util = np.abs(np.asarray(g)[np.asarray(robot.idx_v_a)]) / np.asarray(robot.tau_limit)[2:]
    assert found.load == pytest.approx(float(np.max(util)), rel=1e-9)
    assert found.joint == robot.actuated_names[int(np.argmax(util))]


def test_it_is_the_least_load_over_postures(robot, task):
    """No posture of a dense grid of the right arm that reaches the target's height carries less."""
    problem = StaticLoadProblem(robot, task)
    found = problem.solve(LOW)
    best = np.inf
    for s in np.linspace(robot.q_a_lower[0], robot.q_a_upper[0], 161):
        for e in np.linspace(robot.q_a_lower[1], robot.q_a_upper[1], 105):
            q = np.zeros(robot.nq)
            q[4:6] = s, e
            q[3] = problem.pitch.equilibrium_pitch(q)
            if abs(task.value(q)[2] - LOW[2]) < 2e-3:  # the base supplies x and y
                best = min(best, float(np.max(problem.utilization(q))))
    assert found.load <= best + 1e-3


def test_heavier_links_scale_the_load(robot, task):
    """Every mass × s (inertias alike): the CoM, hence φ* and the postures, are unchanged and g scales by s."""
    nominal = least_loads(robot, task, LOW[None])[0].load
    heavy = least_loads(perturb_robot(robot, ModelPerturbation(mass_scale=1.3, inertia_scale=1.3)), task, LOW[None])
    assert heavy[0].load == pytest.approx(1.3 * nominal, rel=2e-3)
    assert 0.8 < nominal < 1.0 < heavy[0].load  # the bottom of the circle: held nominally, not at × 1.3


def test_a_target_out_of_reach_has_no_posture(robot, task):
    found = StaticLoadProblem(robot, task).solve(np.array([0.3, -0.2, 2.0]))
    assert found.q is None and found.load == np.inf and found.reach_error_m > 0.5


def test_the_path_load_is_the_worst_point_of_the_reference_on_the_plant():
    """path_load: the largest ℓ over one period of the reference, on the plant the scenario's mismatch makes
    (masses × 1.3: 1.3 times the nominal path's, the gravity torques scale); None for a ground task."""
    from wipmpc.problem import build_problem
    from wipmpc.run import apply_overrides
    from wipmpc.scenarios.schema import load_scenario

    scenario = load_scenario("hand-circle")
    nominal = build_problem(scenario)
    found = path_load(nominal, step_s=0.5)
    targets, _ = nominal.reference.evaluate(np.arange(0.0, nominal.reference.period, 0.5))
    assert found.load == pytest.approx(max(s.load for s in least_loads(nominal.robot, nominal.task, targets)))
    heavy = build_problem(apply_overrides(scenario, mass_scale=1.3, inertia_scale=1.3))
    assert path_load(heavy, step_s=0.5).load == pytest.approx(1.3 * found.load, rel=1e-3)
    assert path_load(build_problem(load_scenario("navigation-sine"))) is None
