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


def _problem(name: str, **overrides):
    from wipmpc.problem import build_problem
    from wipmpc.run import apply_overrides
    from wipmpc.scenarios.schema import load_scenario

    return build_problem(apply_overrides(load_scenario(name), **overrides))


@pytest.fixture(scope="module")
def helix():
    return _problem("helix")


def test_way_load_is_the_bottleneck_of_the_posture_grid(helix):
    """An independent oracle: the least threshold at which the start's connected set of grid postures
    (load ≤ threshold, 4-neighbours) holds a posture at a height of the path is ℓ_way."""
    from scipy import ndimage

    from wipmpc.experiments.feasibility import posture_grid, way_load

    grid, found = posture_grid(helix), way_load(helix)
    assert grid.chain == [0, 1] and found.joints == ("right_shoulder_pitch_joint", "right_elbow_joint")
    oracle = None
    for threshold in np.unique(grid.load):  # increasing
        labels, _ = ndimage.label(grid.load <= threshold)
        if labels[grid.start] and np.any(grid.reaches & (labels == labels[grid.start])):
            oracle = float(threshold)
            break
    assert found.load == oracle
    q = np.asarray(helix.initial_state.q, dtype=float).copy()
    q[:3], q[4:] = 0.0, found.q_a
    q[3] = PitchDynamics(helix.robot).equilibrium_pitch(q)
    util = np.abs(
        np.asarray(
            pin.computeGeneralizedGravity(
                helix.robot.model, helix.robot.model.createData(), helix.robot.pin_configuration(q)
            )
        )[np.asarray(helix.robot.idx_v_a)]
    )
    util = util / np.asarray(helix.robot.tau_limit)[2:]
    assert float(np.max(util)) == pytest.approx(found.load, rel=1e-9)  # the bottleneck posture carries it


def test_raising_the_forearm_costs_the_elbow_its_horizontal_load(helix):
    """helix starts with the arm hanging and tracks above the shoulder: every way passes the forearm's
    horizontal, where the elbow holds the forearm's whole gravity moment, its largest static torque
    anywhere (:func:`static_gravity_torque`): ℓ_way = that / τ_M within a grid step (61 per joint)."""
    from wipmpc.dynamics.static_loads import static_gravity_torque
    from wipmpc.experiments.feasibility import way_load

    found = way_load(helix)
    elbow = list(helix.robot.actuated_names).index("right_elbow_joint")
    largest = static_gravity_torque(helix.robot, samples=121)[elbow] / helix.robot.tau_limit[2 + elbow]
    print(f"ℓ_way = {found.load:.4f} at {found.joint} {found.q_a}; the elbow's largest static share {largest:.4f}")
    assert found.joint == "right_elbow_joint"
    assert found.load == pytest.approx(largest, rel=0.01)
    assert found.load < 1.0  # nominal: a way at rest exists (6 % to spare) ...


def test_heavier_links_leave_no_way_at_rest_onto_the_helix(helix):
    """Masses × s scale every gravity torque by s and leave φ* (the CoM's place) as it is: ℓ_way × s;
    at × 1.1 it passes 1: the arm can reach the helix only with a swing (the campaigns' helix failures)."""
    from wipmpc.experiments.feasibility import way_load

    nominal = way_load(helix).load
    for s in (1.1, 1.2):
        heavier = way_load(_problem("helix", mass_scale=s, inertia_scale=s)).load
        assert heavier == pytest.approx(s * nominal, rel=1e-9)
    assert way_load(_problem("helix", mass_scale=1.1, inertia_scale=1.1)).load > 1.0
    assert way_load(_problem("navigation-sine")) is None  # a ground task holds no arm
