"""The settings a scenario may leave out, made for its robot: the cost's weights and the preview.

**Weights.** W_r, W_u, W_p, W_v, when a scenario sets none: the paper's, for any robot.

The paper gives two sets (Sect. V): for navigation (V-A) W_r = 50 I, W_u = diag{0.05, 0.05, 1, 1, 1, 1},
W_p = W_v = I; for the hand task (V-B) W_r = 20 I, W_u = diag{0.1, 0.025, 0.05, 0.01, 1, 1},
W_p = diag{10⁻⁴, 0.8, 1, 1}, W_v = diag{0.01, 0.1, 1, 1}, in the order (v̇, ω̇, right shoulder,
right elbow, left shoulder, left elbow) of ALTER-EGO's u. A robot of another shape gets the same
sets by the role of each joint rather than its place:

- a task that moves no arm joint (its Jacobian has no q_a column at the start): Sect. V-A;
- a task that moves some: Sect. V-B, the tasked arm's first joint (a tasked joint with no tasked
  joint between it and the body: the shoulder) gets the shoulder's entries (free to move, W_p
  10⁻⁴), the tasked joints beyond it the elbow's (kept near the preferred posture, W_p 0.8), and
  every joint the task does not move the idle arm's 1.

On ALTER-EGO these are exactly the paper's values. Unit weights (what a scenario without
``[weights]`` got before) weigh the base's accelerations like the tracking: ALTER-EGO on the paper's
grid then stayed 1.7 m behind navigation-sine's path, an 11-kg robot with one 3-joint arm likewise.
A prismatic joint (a lift) has no counterpart in the paper and keeps the idle entries (its W_p is in
m⁻², not rad⁻²; with the shoulder's a lift ran to its limit and left a hand circle 45 mm off), and
the arm's roles go to its revolute joints.

**Preview.** The stage length δ_p, when a scenario sets none, makes the preview T_c = N δ_p
:data:`PREVIEW_TIME_CONSTANTS` unstable time constants 1/λ_u* of the robot at the start
(:func:`default_stage_dt`), within [δ, 10 δ]. The unstable pitch mode is what the plan must look
past: ALTER-EGO's λ_u* = 3.9 1/s gives the shipped files' 0.036 s; on the paper's grid (T_c = 0.5 s)
a 40-kg, 1.4-m robot (λ_u* = 3.1 1/s) stayed 0.9 m behind a navigation sine and drove away from a
set-point, while a 2-kg one (λ_u* = 7.4 1/s) keeps the paper's grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.robot.description import Robot

PREVIEW_TIME_CONSTANTS = 3.5  # T_c λ_u*: ALTER-EGO's 0.9 s preview (docs/LARGE_MOTIONS.md) over its 1/λ_u*

# (W_u, W_p, W_v) of one arm joint, by its role
IDLE = (1.0, 1.0, 1.0)  # a joint the task does not move (Sect. V-A: every arm joint; V-B: the left arm)
SHOULDER = (0.05, 1e-4, 0.01)  # the tasked arm's first joint (Sect. V-B)
ELBOW = (0.01, 0.8, 0.1)  # the tasked arm's joints beyond it (Sect. V-B)
NAVIGATION_W_R, NAVIGATION_W_U_BASE = 50.0, (0.05, 0.05)  # Sect. V-A: W_r, W_u's (v̇, ω̇) entries
HAND_W_R, HAND_W_U_BASE = 20.0, (0.1, 0.025)  # Sect. V-B


@dataclass(frozen=True)
class Weights:
    """Diagonals of the cost's weights: W_r (m,), W_u (2 + n_a,), W_p and W_v (n_a,)."""

    W_r: np.ndarray
    W_u: np.ndarray
    W_p: np.ndarray
    W_v: np.ndarray


def tasked_joints(robot: Robot, J: np.ndarray) -> np.ndarray:
    """Which revolute q_a the task moves: the nonzero arm columns of its Jacobian J(q) (columns 3: of ν).

    A prismatic joint is not counted (module doc): it keeps the idle weights.
    """
    J = np.asarray(J, dtype=float)
    revolute = np.array(
        [
            robot.model.joints[robot.model.getJointId(n)].shortname().startswith("JointModelR")
            for n in robot.actuated_names
        ],
        dtype=bool,
    )
    return np.any(J[:, 3:] != 0.0, axis=0) & revolute


def first_tasked(robot: Robot, tasked: np.ndarray) -> np.ndarray:
    """Of the tasked q_a, those with no other tasked joint between them and the body (each chain's first)."""
    model = robot.model
    ids = [model.getJointId(name) for name in robot.actuated_names]
    tasked_ids = {jid for jid, t in zip(ids, tasked) if t}  # of the revolute joints: see tasked_joints
    first = np.zeros(robot.n_a, dtype=bool)
    for i, jid in enumerate(ids):
        if tasked[i]:
            ancestors = set(model.supports[jid]) - {jid}
            first[i] = not (ancestors & tasked_ids)
    return first


def paper_weights(robot: Robot, task_dim: int, J: np.ndarray) -> Weights:
    """The paper's weights of Sect. V for this robot and a task of Jacobian ``J`` at the start (module doc)."""
    tasked = tasked_joints(robot, J)
    first = first_tasked(robot, tasked)
    roles = [SHOULDER if f else ELBOW if t else IDLE for t, f in zip(tasked, first)]
    per_joint = np.array(roles, dtype=float).reshape(robot.n_a, 3)
    W_r, base = (HAND_W_R, HAND_W_U_BASE) if tasked.any() else (NAVIGATION_W_R, NAVIGATION_W_U_BASE)
    return Weights(
        W_r=np.full(task_dim, W_r),
        W_u=np.r_[base, per_joint[:, 0]],
        W_p=per_joint[:, 1].copy(),
        W_v=per_joint[:, 2].copy(),
    )


def default_stage_dt(lambda_u: float, horizon: int, dt: float) -> float:
    """δ_p [s] that makes N δ_p = :data:`PREVIEW_TIME_CONSTANTS` / λ_u*, within [δ, 10 δ] (module doc)."""
    from wipmpc.scenarios.checks import MAX_STAGE_RATIO

    return float(np.clip(PREVIEW_TIME_CONSTANTS / (lambda_u * horizon), dt, MAX_STAGE_RATIO * dt))
