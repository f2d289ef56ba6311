"""What a scenario leaves out, made for its robot (wipmpc.ismpc.defaults): the paper's weights, the preview."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.ismpc.defaults import PREVIEW_TIME_CONSTANTS, default_stage_dt, first_tasked, paper_weights, tasked_joints
from wipmpc.ismpc.stability import terminal_pitch
from wipmpc.problem import build_problem
from wipmpc.robot.description import load_robot
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import scenario_from_dict
from wipmpc.tasks.hand_position import HandPositionTask
from wipmpc.tasks.navigation import NavigationTask

DATA = Path(__file__).parents[1] / "data"
ROLLER = DATA / "roller" / "roller.toml"
TALL = DATA / "tall" / "tall.toml"
LIFT = DATA / "lift" / "lift.toml"


def _q(robot):
    return np.zeros(4 + robot.n_a)


def test_alter_ego_gets_the_papers_weights_of_both_tasks(robot):
    """Sect. V-A for navigation, V-B for the right hand, in ALTER-EGO's u order; the left hand mirrored."""
    nav = paper_weights(robot, 2, NavigationTask(0.2).jacobian(_q(robot)))
    np.testing.assert_array_equal(nav.W_r, [50.0, 50.0])
    np.testing.assert_array_equal(nav.W_u, [0.05, 0.05, 1.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(nav.W_p, np.ones(4))
    np.testing.assert_array_equal(nav.W_v, np.ones(4))
    right = paper_weights(robot, 3, HandPositionTask(robot, "right").jacobian(_q(robot)))
    np.testing.assert_array_equal(right.W_r, [20.0, 20.0, 20.0])
    np.testing.assert_array_equal(right.W_u, [0.1, 0.025, 0.05, 0.01, 1.0, 1.0])
    np.testing.assert_array_equal(right.W_p, [1e-4, 0.8, 1.0, 1.0])
    np.testing.assert_array_equal(right.W_v, [0.01, 0.1, 1.0, 1.0])
    left = paper_weights(robot, 3, HandPositionTask(robot, "left").jacobian(_q(robot)))
    np.testing.assert_array_equal(left.W_u, [0.1, 0.025, 1.0, 1.0, 0.05, 0.01])
    np.testing.assert_array_equal(left.W_p, [1.0, 1.0, 1e-4, 0.8])


def test_a_three_joint_arm_gets_the_roles_by_the_tree():
    """The shoulder pitch is the chain's first tasked joint; the roll and the elbow beyond it."""
    roller = load_robot(ROLLER)
    J = HandPositionTask(roller, "right").jacobian(_q(roller))
    tasked = tasked_joints(roller, J)
    np.testing.assert_array_equal(tasked, [True, True, True])
    np.testing.assert_array_equal(first_tasked(roller, tasked), [True, False, False])
    w = paper_weights(roller, 3, J)
    np.testing.assert_array_equal(w.W_u, [0.1, 0.025, 0.05, 0.01, 0.01])
    np.testing.assert_array_equal(w.W_p, [1e-4, 0.8, 0.8])


def test_a_prismatic_lift_keeps_the_idle_weights():
    """The lift under the arm is tasked but not revolute: 1, 1, 1; the shoulder above it is the chain's first."""
    lift = load_robot(LIFT)
    w = paper_weights(lift, 3, HandPositionTask(lift, "right").jacobian(_q(lift)))
    np.testing.assert_array_equal(w.W_u, [0.1, 0.025, 1.0, 0.05, 0.01, 1.0, 1.0])
    np.testing.assert_array_equal(w.W_p, [1.0, 1e-4, 0.8, 1.0, 1.0])


def test_the_default_preview_is_the_robots():
    """N δ_p = 3.5 / λ_u*: ALTER-EGO's shipped 0.036 s; clipped to [δ, 10 δ] for very fast and very slow robots."""
    for robot, expected in ((load_robot("alter_ego"), 0.036), (load_robot(TALL), None)):
        lambda_u = terminal_pitch(PitchDynamics(robot), _q(robot)).lambda_u
        dp = default_stage_dt(lambda_u, 25, 0.02)
        assert 25 * dp * lambda_u == pytest.approx(PREVIEW_TIME_CONSTANTS)
        if expected is not None:
            assert dp == pytest.approx(expected, abs=5e-4)
    assert default_stage_dt(50.0, 25, 0.02) == 0.02
    assert default_stage_dt(0.01, 25, 0.02) == pytest.approx(0.2)


def test_a_scenario_sets_what_it_sets_and_gets_the_rest(robot):
    """A scenario's own W_u is kept; the weights it leaves out are the paper's."""
    raw = {
        "robot": {"description": "alter_ego"},
        "task": {"type": "navigation", "d": 0.2},
        "reference": {"type": "setpoint", "target": [0.5, 0.0]},
        "weights": {"W_u": 0.5},
    }
    problem = build_problem(scenario_from_dict(raw, Path("inline.toml")), robot)
    np.testing.assert_array_equal(problem.config.W_r, [50.0, 50.0])
    np.testing.assert_array_equal(problem.config.W_u, np.full(6, 0.5))


def _minimal(task: dict, reference: dict, duration: float, robot: Path = ROLLER) -> dict:
    return {
        "name": "minimal",
        "robot": {"description": str(robot)},
        "task": task,
        "reference": reference,
        "simulation": {"duration": duration, "transient": duration / 2},
    }


@pytest.mark.parametrize(
    "task, reference, bound",
    [
        ({"type": "navigation", "d": 0.15}, {"type": "sine", "speed": 0.3, "amplitude": 0.2, "wavelength": 1.0}, 0.010),
        (
            {"type": "hand_position", "frame": "right"},
            {"type": "circle", "center": [0.2, -0.25, 0.2], "radius": 0.06, "period": 3.0, "normal": "y"},
            0.020,
        ),
    ],
    ids=["navigation-sine", "hand-circle"],
)
def test_a_scenario_without_weights_tracks_on_another_robot(task, reference, bound):
    """No [mpc], no [weights]: the 11-kg one-armed robot tracks (with unit weights 1.7 m and 153 mm off)."""
    scenario = scenario_from_dict(_minimal(task, reference, 8.0), ROLLER.parent / "minimal.toml")
    summary = run_scenario(scenario).summary
    assert summary.status == "ok", summary.message
    assert summary.tracking_error_m.rms_after_transient < bound


SINE = {"type": "sine", "speed": 0.3, "amplitude": 0.2, "wavelength": 1.0}


@pytest.mark.parametrize(
    "robot, task, reference, bound",
    [
        (TALL, {"type": "navigation", "d": 0.2}, SINE, 0.010),
        (
            LIFT,
            {"type": "hand_position", "frame": "right"},
            {"type": "circle", "center": [0.3, -0.2, 0.8], "radius": 0.12, "period": 3.0, "normal": "y"},
            0.020,
        ),
    ],
    ids=["tall-sine", "lift-circle"],
)
def test_robots_unlike_alter_ego_track_with_the_defaults(robot, task, reference, bound):
    """A 40-kg robot on a sine (0.9 m behind on the paper's 0.5-s preview); a lift under the arm (45 mm off
    with the shoulder's weights on the lift)."""
    scenario = scenario_from_dict(_minimal(task, reference, 8.0, robot), robot.parent / "minimal.toml")
    summary = run_scenario(scenario).summary
    assert summary.status == "ok", summary.message
    assert summary.tracking_error_m.rms_after_transient < bound
