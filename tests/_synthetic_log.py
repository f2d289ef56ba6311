"""A synthetic :class:`SimulationLog` for the visualisation tests: a WIP driving along a sine.

Independent of the controller: kinematics only, with a simple stick figure (axle, wheels, body,
arms as planar chains in the body's sagittal plane, one point per arm joint origin, one per hand).
"""

from __future__ import annotations

import numpy as np

from wipmpc.log import SimulationLog

WHEEL_RADIUS = 0.13
HALF_TRACK = 0.25
BODY_LENGTH = 0.80
SHOULDER_HALF_WIDTH = 0.20
SHOULDER_DROP = 0.05
LINK_LENGTH = 0.25


def arm_split(n_a: int) -> tuple[int, int]:
    """Joints of the right and left arm (right gets the odd one)."""
    return (n_a + 1) // 2, n_a // 2


def default_actuator_names(n_a: int) -> list[str]:
    """Wheel names, then per-arm joint names (shoulder, elbow, wrist_1, ...)."""
    names = ["wheel_right", "wheel_left"]
    for side, n in zip(("right", "left"), arm_split(n_a), strict=True):
        for i in range(n):
            joint = ("shoulder", "elbow")[i] if i < 2 else f"wrist_{i - 1}"
            names.append(f"{side}_{joint}")
    return names


def make_synthetic_log(
    n_a: int = 4,
    duration: float = 2.0,
    dt: float = 0.01,
    task_kind: str = "navigation",
    speed: float = 0.8,
    amplitude: float = 0.4,
    wavelength: float = 2.0,
) -> SimulationLog:
    """Builds a log of a robot following y = A sin(2π x / λ) with a decaying tracking error.

    Args:
        n_a: Number of arm joints (any n_a ≥ 0; split over a right and a left arm).
        duration: T·δ [s]; the log has T = round(duration/dt) rows at t_k = k·δ.
        dt: Control period δ [s].
        task_kind: "navigation" (r = axle ground point (x, y)) or "hand_position"
            (r = right hand position, needs n_a ≥ 1).
        speed: Forward speed along x [m/s].
        amplitude: Sine amplitude A [m].
        wavelength: Sine wavelength λ [m].

    Returns:
        A NaN-free log with consistent shapes.
    """
    if task_kind == "hand_position" and n_a < 1:
        raise ValueError("a hand task needs at least one arm joint")
    n = round(duration / dt)
    t = np.arange(n) * dt
    # Desired and actual ground paths; the actual one starts off the path and converges.
    xd = speed * t
    yd = amplitude * np.sin(2 * np.pi * xd / wavelength)
    decay = np.exp(-2.0 * t)
    x = xd - 0.10 * decay
    y = yd + 0.15 * decay
    theta = np.unwrap(np.arctan2(np.gradient(y, dt), np.gradient(x, dt)))
    phi_star = np.full(n, 0.06)
    phi = phi_star + 0.05 * np.sin(3.0 * t) * decay
    n_r, n_l = arm_split(n_a)
    q_a = np.zeros((n, n_a))
    for j in range(n_a):
        q_a[:, j] = 0.5 + 0.3 * np.sin(1.5 * t + j) if j % 2 == 0 else 0.6 + 0.2 * np.cos(t + j)
    q = np.column_stack([x, y, theta, phi, q_a])

    c, s = np.cos(theta), np.sin(theta)
    fwd = np.column_stack([c, s, np.zeros(n)])
    left = np.column_stack([-s, c, np.zeros(n)])
    ez = np.array([0.0, 0.0, 1.0])
    body_up = np.sin(phi)[:, None] * fwd + np.cos(phi)[:, None] * ez
    body_fwd = np.cos(phi)[:, None] * fwd - np.sin(phi)[:, None] * ez
    axle = np.column_stack([x, y, np.full(n, WHEEL_RADIUS)])
    names = ["axle", "wheel_right", "wheel_left", "body_top"]
    pts = [axle, axle - HALF_TRACK * left, axle + HALF_TRACK * left, axle + BODY_LENGTH * body_up]
    edges = [(0, 1), (0, 2), (0, 3)]
    act_names = default_actuator_names(n_a)
    hand_right = None
    col = 0
    for side, sign, n_arm in (("right", -1.0, n_r), ("left", 1.0, n_l)):
        if n_arm == 0:
            continue
        shoulder = pts[3] - SHOULDER_DROP * body_up + sign * SHOULDER_HALF_WIDTH * left
        prev, alpha, cur = 3, np.zeros(n), shoulder
        for i in range(n_arm):
            names.append(act_names[2 + col + i])
            pts.append(cur)
            edges.append((prev, len(pts) - 1))
            prev = len(pts) - 1
            alpha = alpha + q_a[:, col + i]
            direction = -np.cos(alpha)[:, None] * body_up + np.sin(alpha)[:, None] * body_fwd
            cur = cur + LINK_LENGTH * direction
        names.append(f"hand_{side}")
        pts.append(cur)
        edges.append((prev, len(pts) - 1))
        if side == "right":
            hand_right = cur
        col += n_arm
    skeleton = np.stack(pts, axis=1)

    if task_kind == "navigation":
        r = np.column_stack([x, y])
        r_d = np.column_stack([xd, yd])
    else:
        assert hand_right is not None
        r = hand_right
        r_d = hand_right + np.column_stack([0.08 * decay, -0.05 * decay, 0.06 * decay])

    nu = np.column_stack(
        [
            np.hypot(np.gradient(x, dt), np.gradient(y, dt)),
            np.gradient(theta, dt),
            np.gradient(phi, dt),
            np.gradient(q_a, dt, axis=0) if n > 1 else np.zeros((n, n_a)),
        ]
    )
    tau_limit = np.array([15.0, 15.0] + [10.0 if j % 2 == 0 else 6.0 for j in range(n_a)])
    k = np.arange(2 + n_a)
    tau_cmd = 1.1 * tau_limit * np.sin(2.0 * t[:, None] + k) * (0.4 + 0.6 * decay[:, None])
    tau = np.clip(tau_cmd, -tau_limit, tau_limit)
    return SimulationLog(
        t=t,
        q=q,
        nu=nu,
        tau=tau,
        tau_commanded=tau_cmd,
        tau_limit=tau_limit,
        actuator_names=act_names,
        r=r,
        r_d=r_d,
        task_kind=task_kind,
        phi_star=phi_star,
        eta_u=0.2 * np.sin(2.5 * t) * decay,
        eta_u_target=0.05 * np.cos(1.0 * t),
        skeleton=skeleton,
        skeleton_names=names,
        skeleton_edges=edges,
        wheel_radius=WHEEL_RADIUS,
        wheel_point_indices=(1, 2),
        mpc_ms=2.0 + 0.5 * np.sin(t),
        qp_ok=np.ones(n, dtype=bool),
    )
