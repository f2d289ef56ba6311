"""Task functions of eq. (7): Jacobians against finite differences along q̇ = G(q) ν."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import random_state
from wipmpc.dynamics.reduced_model import q_dot
from wipmpc.tasks import HandPositionTask, NavigationTask


def _fd_jacobian(task, q: np.ndarray, robot, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for e in np.eye(robot.nv):
        qd = q_dot(q, e)
        cols.append((task.value(q + eps * qd) - task.value(q - eps * qd)) / (2 * eps))
    return np.column_stack(cols)


#: The tasks each test below builds on the robot: navigation and both hands (by label and by frame name).
TASKS = [
    lambda r: NavigationTask(0.2),
    lambda r: HandPositionTask(r, "right"),
    lambda r: HandPositionTask(r, "left_hand"),
]


@pytest.mark.parametrize("make", TASKS)
def test_jacobian_matches_finite_differences(robot, make):
    task = make(robot)
    rng = np.random.default_rng(10)
    for _ in range(10):
        q, _ = random_state(rng, robot)
        h, J = task.value_and_jacobian(q)
        np.testing.assert_allclose(h, task.value(q))
        np.testing.assert_allclose(J, _fd_jacobian(task, q, robot), atol=1e-7)
        np.testing.assert_allclose(J, task.jacobian(q))


def test_navigation_jacobian_is_papers(robot):
    q = np.r_[0.3, -0.2, 0.7, 0.1, np.zeros(robot.n_a)]
    J = NavigationTask(0.2).jacobian(q)
    c, s = np.cos(0.7), np.sin(0.7)
    expected = np.zeros((2, robot.nv))
    expected[:, :2] = [[c, -0.2 * s], [s, 0.2 * c]]
    np.testing.assert_allclose(J, expected)


def test_hand_position_at_rest(robot):
    """Arms hanging, upright, at the origin: the right hand is below the shoulder by the arm length."""
    q = np.zeros(robot.nq)
    hand = HandPositionTask(robot, "right").value(q)
    np.testing.assert_allclose(hand, [0.022, -0.189, robot.R + 0.658 - 0.168 - 0.180], atol=1e-12)


@pytest.mark.parametrize("make", TASKS)
def test_batched_values_equal_the_single_evaluations(robot, make):
    """values and values_and_jacobians on a stack: the numbers of value / value_and_jacobian one by one."""
    task = make(robot)
    rng = np.random.default_rng(11)
    q = np.array([random_state(rng, robot)[0] for _ in range(6)])
    h, J = task.values_and_jacobians(q)
    np.testing.assert_array_equal(task.values(q), h)
    for k in range(q.shape[0]):
        h_k, J_k = task.value_and_jacobian(q[k])
        np.testing.assert_allclose(h[k], h_k, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(J[k], J_k, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(h[k], task.value(q[k]), rtol=1e-14, atol=1e-14)
