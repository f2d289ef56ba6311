"""The least static load ℓ(r_d) of a hand target (wipmpc/experiments/feasibility.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.experiments.feasibility import StaticLoadProblem, least_loads, path_load, path_times
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.tasks.hand_position import HandPositionTask

LOW = np.array([0.35, -0.189, 0.70])  # the bottom of hand-circle's circle, the elbow's worst point


@pytest.fixture(scope="module")
def task(robot):
    return HandPositionTask(robot, "right")


def _rest_utilization(robot, q):
    """|g_j(q)| / τ_M,j straight from Pinocchio, 0 for a joint on a stop its gravity torque presses it into."""
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), robot.pin_configuration(q))
    g_a = np.asarray(g)[np.asarray(robot.idx_v_a)]
    lower, upper = np.asarray(robot.q_a_lower), np.asarray(robot.q_a_upper)
    on_stop = ((q[4:] <= lower + 1e-9) & (g_a > 0)) | ((q[4:] >= upper - 1e-9) & (g_a < 0))
    return np.where(on_stop, 0.0, np.abs(g_a)) / np.asarray(robot.tau_limit)[2:]


def test_a_joint_pressed_into_its_stop_loads_its_motor_with_nothing():
    """motor_loads: |g| inside the range and on a stop the load pulls the joint off; 0 on a stop the load
    presses the joint into (g > 0 at the lower stop: toward −q; g < 0 at the upper one)."""
    from wipmpc.dynamics.static_loads import motor_loads

    lower, upper = np.array([-0.2, -0.2, -1.0, -1.0]), np.array([2.4, 2.4, 3.0, 3.0])
    q_a = np.array([-0.2, -0.2, 3.0, 1.0])
    g = np.array([0.9, -0.9, -2.0, 1.5])  # into the lower stop, off it, into the upper stop, inside
    np.testing.assert_array_equal(motor_loads(g, q_a, lower, upper), [0.0, 0.9, 0.0, 1.5])
    np.testing.assert_array_equal(motor_loads(-g, q_a, lower, upper), [0.9, 0.0, 2.0, 1.5])


def test_the_posture_found_holds_the_target_at_its_load(robot, task):
    """h(q) = r_d, φ = φ*(q_a), q_a within its limits, and ℓ = max_j |g_j(q)| / τ_M,j at that q, a joint on a
    stop that its weight presses it into carrying nothing (the stop does)."""
    found = StaticLoadProblem(robot, task).solve(LOW)
    q = found.q
    assert q is not None and found.reach_error_m < 1e-6
    np.testing.assert_allclose(task.value(q), LOW, atol=1e-6)
    assert q[3] == pytest.approx(PitchDynamics(robot).equilibrium_pitch(q), abs=1e-9)
    assert np.all(q[4:] >= np.asarray(robot.q_a_lower) - 1e-9) and np.all(q[4:] <= np.asarray(robot.q_a_upper) + 1e-9)
    util = _rest_utilization(robot, q)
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
    assert heavy[0].load == pytest.approx(1.3 * nominal, rel=5e-3)
    # the bottom of the circle: held even at × 1.3 (0.68 / 0.88), the elbow resting on its stop (0.84 / 1.09 without)
    assert nominal < heavy[0].load < 1.0


def test_a_target_out_of_reach_has_no_posture(robot, task):
    found = StaticLoadProblem(robot, task).solve(np.array([0.3, -0.2, 2.0]))
    assert found.q is None and found.load == np.inf and found.reach_error_m > 0.5


def test_the_path_load_is_the_worst_point_of_the_reference_on_the_plant():
    """path_load: the largest ℓ over one period of the reference and the whole run, on the plant the scenario's
    mismatch makes (masses × 1.3: 1.3 times the nominal path's, the gravity torques scale); None for a ground task."""
    from wipmpc.problem import build_problem
    from wipmpc.run import apply_overrides
    from wipmpc.scenarios.schema import load_scenario

    scenario = load_scenario("hand-circle")
    nominal = build_problem(scenario)
    found = path_load(nominal, step_s=0.5)
    times = path_times(nominal, step_s=0.5)  # one period every 0.5 s: the circle repeats over the run
    np.testing.assert_array_equal(times, np.arange(0.0, nominal.reference.period, 0.5))
    helix = build_problem(load_scenario("helix"))  # rises: one period and the whole run
    rising = path_times(helix)
    assert np.all(np.diff(rising) > 0) and rising[-1] == helix.scenario.simulation.duration
    assert rising.size <= 24 and np.sum(rising < helix.reference.period) >= 16
    setpoint = build_problem(load_scenario("hand-posture"))
    assert path_times(setpoint).size == 1  # one target
    targets, _ = nominal.reference.evaluate(times)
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
    util = _rest_utilization(helix.robot, q)
    assert float(np.max(util)) == pytest.approx(found.load, rel=1e-9)  # the bottleneck posture carries it


def test_the_way_onto_the_helix_rests_the_elbow_on_its_stop(helix):
    """helix starts with the arm hanging and tracks above the shoulder. Bending the elbow up passes the forearm's
    horizontal, where the elbow holds the forearm's whole gravity moment, its largest static torque anywhere
    (:func:`static_gravity_torque`, 0.94 of its limit); raising the arm straight, the forearm's weight presses
    the elbow into its lower stop, which carries it, and the way's bottleneck is the shoulder's, lower."""
    from wipmpc.dynamics.static_loads import static_gravity_torque
    from wipmpc.experiments.feasibility import way_load

    found = way_load(helix)
    elbow = list(helix.robot.actuated_names).index("right_elbow_joint")
    horizontal = static_gravity_torque(helix.robot, samples=121)[elbow] / helix.robot.tau_limit[2 + elbow]
    print(f"ℓ_way = {found.load:.4f} at {found.joint} {found.q_a}; the elbow's largest static share {horizontal:.4f}")
    assert found.joint == "right_shoulder_pitch_joint"
    assert found.q_a[elbow] == pytest.approx(helix.robot.q_a_lower[elbow])  # on its stop at the bottleneck
    assert found.load < horizontal - 0.1


def test_heavier_links_scale_the_way_load_and_leave_a_way_on_the_stop(helix):
    """Masses × s scale every gravity torque by s and leave φ* (the CoM's place) and which way a joint is pressed
    as they are: ℓ_way × s. The way on the elbow's stop still holds at × 1.3 (the campaigns' links): no helix
    failure there is the torque limits' at rest."""
    from wipmpc.experiments.feasibility import way_load

    nominal = way_load(helix).load
    for s in (1.1, 1.3):
        heavier = way_load(_problem("helix", mass_scale=s, inertia_scale=s)).load
        assert heavier == pytest.approx(s * nominal, rel=1e-9)
    assert 1.3 * nominal < 1.0
    assert way_load(_problem("navigation-sine")) is None  # a ground task holds no arm


def test_without_stops_the_way_onto_the_helix_crosses_the_forearms_horizontal(helix):
    """A plant without joint stops (the reduced plant) carries no load on its limits: the straight arm is then
    held by the elbow's motor too, and the least way onto the helix is the one through the forearm's horizontal,
    where the elbow holds the forearm's whole gravity moment (its largest static share anywhere). At links × 1.3
    that is more than the elbow has (no way at rest: the run reports only a swing gets there); with stops (MuJoCo,
    a real arm) the straight arm on the stop is a way within the limits. The run's summary follows its plant."""
    from wipmpc.dynamics.static_loads import static_gravity_torque
    from wipmpc.experiments.feasibility import path_load, way_load
    from wipmpc.run import run_scenario

    elbow = list(helix.robot.actuated_names).index("right_elbow_joint")
    horizontal = static_gravity_torque(helix.robot, samples=121)[elbow] / helix.robot.tau_limit[2 + elbow]
    bare = way_load(helix, stops=False)
    assert bare.joint == "right_elbow_joint" and bare.load == pytest.approx(horizontal, abs=0.01)
    assert bare.load > way_load(helix, stops=True).load + 0.1
    heavy = _problem("helix", mass_scale=1.3, inertia_scale=1.3)
    assert way_load(heavy, stops=False).load > 1.0 > way_load(heavy, stops=True).load
    assert path_load(heavy, stops=False).load >= path_load(heavy, stops=True).load - 1e-6  # a stop only ever helps
    from wipmpc.plants.reduced import ReducedModelPlant

    assert ReducedModelPlant.joint_stops is False
    run = run_scenario("helix", plots=False, mass_scale=1.3, inertia_scale=1.3, controller_model="plant")
    if run.summary.status == "off-track":  # (today: the exact model lifts the arm straight and stays there)
        assert run.summary.way_load == pytest.approx(way_load(heavy, stops=False).load)
