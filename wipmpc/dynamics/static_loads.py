"""Static gravity torques of the arm joints: what holding an arm horizontal costs each actuator."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin

from wipmpc.robot.description import Robot


def arm_static_loads(robot_name: str = "alter_ego") -> tuple[list[str], list[float], list[float]]:
    """(arm actuator names, largest static gravity torques, torque limits) of a robot [N·m]."""
    from wipmpc.robot.description import load_robot

    robot = load_robot(robot_name)
    return list(robot.actuated_names), static_gravity_torque(robot), robot.tau_limit[2:].tolist()


def arm_gravity(robot: Robot, data: object, q: np.ndarray) -> np.ndarray:
    """The gravity torques g_a(q) the arm joints hold at rest in configuration q (reduced coordinates) [N·m]."""
    g = pin.computeGeneralizedGravity(robot.model, data, robot.pin_configuration(q))
    return np.asarray(g)[robot.idx_v_a]


def static_gravity_torque(robot: Robot, samples: int = 41) -> list[float]:
    """Largest gravity torque each arm joint must hold at rest anywhere in its joint range [N·m].

    Gravity on the links beyond each joint, over a grid of arm postures (body upright, φ = 0):
    an arm actuator whose limit is above this value reaches its limit only through dynamic loads.
    """
    grids = [np.linspace(lo, hi, samples) for lo, hi in zip(robot.q_a_lower, robot.q_a_upper, strict=True)]
    data = robot.model.createData()
    worst = np.zeros(robot.n_a)
    # the arms are independent chains: sweep joints pairwise (shoulder, elbow) per arm
    pairs: list[tuple[int, ...]] = [(j, j + 1) for j in range(0, robot.n_a - 1, 2)] or [(0,)]
    for pair in pairs:
        for values in itertools.product(*(grids[j] for j in pair)):
            q = np.zeros(robot.nq)
            q[[4 + j for j in pair]] = values
            worst[list(pair)] = np.maximum(worst[list(pair)], np.abs(arm_gravity(robot, data, q)[list(pair)]))
    return worst.tolist()


def motor_torques(
    g_a: np.ndarray, q_a: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-9, stops: bool = True
) -> np.ndarray:
    """The torques the arm motors give to hold gravity torques g_a at q_a: g_a, 0 on a stop pressed into.

    At its lower stop (q_j ≤ q_min,j + ``tol``) a joint whose gravity torque is positive (the weight
    pulls toward −q, into the stop) rests on the stop, which gives a reaction ≥ 0; at its upper stop
    alike with g_j < 0. Elsewhere the motor holds g_j. ``stops`` False: the limits are no stops (the
    reduced plant's), the motors hold every g_j.
    """
    g_a, q_a = np.asarray(g_a, dtype=float), np.asarray(q_a, dtype=float)
    if not stops:
        return g_a
    on_stop = ((q_a <= np.asarray(lower) + tol) & (g_a > 0.0)) | ((q_a >= np.asarray(upper) - tol) & (g_a < 0.0))
    return np.where(on_stop, 0.0, g_a)


def motor_loads(
    g_a: np.ndarray, q_a: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-9, stops: bool = True
) -> np.ndarray:
    """|τ| of :func:`motor_torques`: what holding g_a at q_a asks of each arm motor, nothing on a stop pressed into."""
    return np.abs(motor_torques(g_a, q_a, lower, upper, tol, stops))
