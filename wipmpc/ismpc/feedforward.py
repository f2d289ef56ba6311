"""The base inputs the reference needs: L_u measured from them instead of from zero (``reference_feedforward``).

The paper's L_u = Σ ‖u^{k+i}‖²_{W_u} regularizes the inputs towards zero. A reference whose
tracking needs a base acceleration pays for it in L_u, and the QP settles for less: it trades
velocity residual in L_r against input in L_u, so the task lags. The tight crests of a ground
sine (P's path radius 3-7 cm with d = 0.2 m) need yaw accelerations ω̇ of ~12 rad/s²; at
W_u = 0.05 on ω̇ the QP gives up several cm/s of velocity residual rather than pay for them
(RMS 21-27 mm; 5-9 mm with W_u on ω̇ ten times smaller; docs/LARGE_MOTIONS.md). With the option,

    L_u = Σ_{i=0..N−1} ‖u^{k+i} − u_r^{k+i}‖²_{W_u},   u_r^{k+i} = ((ν_b^{k+i+1} − ν_b^{k+i}) / δ_p, 0),

where ν_b^{k+i} = (v, ω) is the base velocity that gives the reference's own task velocity at the
auxiliary sample, J_b(q̄^{k+i}) ν_b = ṙ_d(t_k + i δ_p), J_b the (v, ω) columns of J: square for
a ground task (m = 2) and regular for d ≠ 0 (footnote 1). Only ṙ_d, not ṙ_r of eq. (16): the
feed-forward of the reference; its feedback stays in L_r. A set-point (ṙ_d = 0) has u_r = 0,
the paper's L_u. The finite differences along the auxiliary trajectory carry the J̇ ν terms
(J_b turning with θ̄). The arm entries of u_r are zero.

A hand task (m = 3) is left out: its J_b is 3 × 2 and loses rank whenever the hand is beside the
axle (v and ω then both move it along the heading), as the shipped hand scenarios start; a
least-squares ν_b there reaches 24 m/s and 128 rad/s (helix, t = 0.04 s), and a least-norm
feed-forward through the arm columns as well spikes where the arm loses the vertical direction
(docs/LARGE_MOTIONS.md).
"""

from __future__ import annotations

import numpy as np

FEEDFORWARD_GROUND_ONLY = (
    "needs a ground task (m = 2, J's (v, ω) columns square and regular); this task has m = {m}, whose (v, ω)"
    " columns lose rank with the point beside the axle (wipmpc.ismpc.feedforward)"
)


def applies(task_dim: int) -> bool:
    """Whether the feed-forward is defined for a task of dimension m: J_b square (a ground point)."""
    return int(task_dim) == 2


def base_velocities(J_b: np.ndarray, r_d_dot: np.ndarray) -> np.ndarray:
    """ν_b = J_b⁻¹ ṙ_d per sample, shape (K, 2) (2 × 2 in closed form).

    Args:
        J_b: The (v, ω) columns of J at K samples, shape (K, 2, 2), regular.
        r_d_dot: Task velocities to give, shape (K, 2).
    """
    a, b, c, d = J_b[:, 0, 0], J_b[:, 0, 1], J_b[:, 1, 0], J_b[:, 1, 1]
    x, y = r_d_dot[:, 0], r_d_dot[:, 1]
    det = a * d - b * c  # the navigation task: d (the displacement of P)
    nu_b = np.empty((J_b.shape[0], 2))
    np.divide(d * x - b * y, det, out=nu_b[:, 0])
    np.divide(a * y - c * x, det, out=nu_b[:, 1])
    return nu_b


def reference_inputs(J_b: np.ndarray, r_d_dot: np.ndarray, dt: float, n_u: int) -> np.ndarray:
    """u_r^{k+i}, i = 0..N−1, shape (N, n_u): differences of ν_b at the N + 1 auxiliary samples.

    Args:
        J_b: The (v, ω) columns of J(q̄^{k+i}), i = 0..N, shape (N + 1, 2, 2).
        r_d_dot: ṙ_d(t_k + i δ_p), i = 0..N, shape (N + 1, 2).
        dt: δ_p [s].
        n_u: Size of u (the arm entries are zero).
    """
    u = np.zeros((J_b.shape[0] - 1, n_u))
    u[:, :2] = np.diff(base_velocities(J_b, np.asarray(r_d_dot, dtype=float)), axis=0) / dt
    return u


def add_reference_inputs(g: np.ndarray, u_ref: np.ndarray | None, W_u: np.ndarray) -> None:
    """L_u about u_r instead of 0: g −= W U_r in place (H is unchanged; W = diag W_u tiled).

    Args:
        g: Gradient over U, shape (N n_u,).
        u_ref: u_r^{k+i}, shape (N, n_u); None adds nothing.
        W_u: Diagonal of W_u, shape (n_u,).
    """
    if u_ref is None:
        return
    g -= (u_ref * W_u).reshape(-1)  # W_u on each stage's row
