"""The controller in a user's own loop: what it hands back, copies, a swapped reference, and bad input from code."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.references import Helix, SetPoint
from wipmpc.scenarios.schema import load_scenario


@pytest.fixture(scope="module")
def helix():
    return build_problem(load_scenario("helix"))


def _loop(problem, controller, steps, start=0, state=None, plant=None, prepare=False):
    plant = plant or ReducedModelPlant(problem.robot)
    if state is None:
        plant.reset(problem.initial_state)
        state = plant.state
    taus = []
    for k in range(start, start + steps):
        t = k * problem.config.dt
        tau = controller.step(t, state)
        taus.append(tau.copy())
        state = plant.step(tau, problem.config.dt)
        if prepare:
            controller.prepare(t + problem.config.dt)
    return np.array(taus), state, plant


def _controller(problem):
    return ISMPC(problem.robot, problem.task, problem.reference, problem.config)


def test_writing_into_the_returned_torque_changes_nothing(helix):
    """A loop that reuses the array as its command buffer: the estimator still sees the torque applied."""
    a, b = _controller(helix), _controller(helix)
    plant_a, plant_b = ReducedModelPlant(helix.robot), ReducedModelPlant(helix.robot)
    plant_a.reset(helix.initial_state)
    plant_b.reset(helix.initial_state)
    sa, sb = plant_a.state, plant_b.state
    for k in range(60):
        t = k * helix.config.dt
        ta, tb = a.step(t, sa), b.step(t, sb)
        np.testing.assert_array_equal(ta, tb)
        sa, sb = plant_a.step(ta, helix.config.dt), plant_b.step(tb.copy(), helix.config.dt)
        tb[:] = 0.0  # b's caller clears its buffer after sending
        assert np.any(b.last_plan.tau != 0.0)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_controller_copied_mid_run_continues_with_the_same_torques(helix, how):
    c = _controller(helix)
    _, state, plant = _loop(helix, c, 40)  # the QP solver has run (its compiled workspace is set up)
    twin = copy.deepcopy(c) if how == "deepcopy" else pickle.loads(pickle.dumps(c))
    plant_twin = copy.deepcopy(plant)
    ta, _, _ = _loop(helix, c, 30, start=40, state=state, plant=plant)
    tb, _, _ = _loop(helix, twin, 30, start=40, state=state, plant=plant_twin)
    np.testing.assert_allclose(ta, tb, atol=1e-9)
    assert twin.robot.model is not c.robot.model


def test_a_reference_replaced_after_prepare_is_the_one_planned_for():
    problem = build_problem(load_scenario("navigation-sine"))
    with_prep, without = _controller(problem), _controller(problem)
    _, state, _ = _loop(problem, with_prep, 50, prepare=True)
    _loop(problem, without, 50)
    t = 50 * problem.config.dt
    with_prep.prepare(t)
    for c in (with_prep, without):
        c.reference = SetPoint(target=(1.0, 1.0))
    np.testing.assert_allclose(with_prep.step(t, state), without.step(t, state), atol=1e-9)


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"horizon": 0}, "ISMPCConfig.horizon: must be a whole number of stages ≥ 1, got 0"),
        ({"dt": -0.02}, "ISMPCConfig.dt: must be a control period > 0 s, got -0.02"),
        ({"dt": 0.0}, "ISMPCConfig.dt: must be a control period > 0 s, got 0.0"),
        ({"dt": float("nan")}, "ISMPCConfig.dt: must be a control period > 0 s, got nan"),
    ],
    ids=str,
)
def test_a_bad_config_from_code_is_one_line(helix, change, says):
    with pytest.raises(ConfigError) as info:
        dataclasses.replace(helix.config, **change)
    assert str(info.value) == says


def test_weights_and_reference_are_checked_against_the_task_and_robot(helix):
    bad_W_u = dataclasses.replace(helix.config, W_u=np.ones(5))
    with pytest.raises(ConfigError) as info:
        ISMPC(helix.robot, helix.task, helix.reference, bad_W_u)
    says = "ISMPCConfig.W_u: needs 6 entries for this task (m = 3) and robot (n_a = 4), got shape (5,)"
    assert str(info.value) == says
    nav = build_problem(load_scenario("navigation-sine"))
    with pytest.raises(ConfigError) as info:
        ISMPC(nav.robot, nav.task, Helix(), nav.config)
    assert str(info.value).endswith("Helix.evaluate([0.0]) gives r_d of shape (1, 3); the task needs (1, 2)")
    with pytest.raises(ConfigError, match=r"ISMPCConfig\.K: needs 2 entries"):
        ISMPC(nav.robot, nav.task, nav.reference, ISMPCConfig.make(task_dim=3, n_a=nav.robot.n_a))


@pytest.mark.parametrize(
    ("t", "q", "says"),
    [
        ("0.1", None, "t must be a time in seconds (a real number), got '0.1'"),
        (True, None, "t must be a time in seconds (a real number), got True"),
        (0.0, ["a"] * 8, "state.q must hold real numbers, got an array of <U1"),
        (0.0, np.zeros(8) + 1j, "state.q must hold real numbers, got an array of complex128"),
    ],
    ids=str,
)
def test_bad_values_in_step_are_one_value_error(helix, t, q, says):
    c = _controller(helix)
    state = helix.initial_state if q is None else RobotState(q=q, nu=np.zeros(helix.robot.nv))
    with pytest.raises(ValueError) as info:
        c.step(t, state)
    assert str(info.value) == "ISMPC.step: " + says
    with pytest.raises(ValueError, match="state must be a RobotState"):
        c.step(0.0, (helix.initial_state.q, helix.initial_state.nu))
    tau = c.step(np.float32(0.0), helix.initial_state)  # NumPy scalars and 0-d arrays are times
    assert np.isfinite(tau).all()
    c.step(np.array(0.02), helix.initial_state)
