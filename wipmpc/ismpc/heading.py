"""A heading-aware term for targets away from the robot's front (global behaviour, docs/LARGE_MOTIONS.md).

Eq. (16) pulls the task point straight at its target. A hand target behind the robot is a local
minimum of L_r: the arm swings back to its limits and the base, whose motions only move the hand
along or across the heading, stops. A navigation target far to the side makes P swing round on
a large yaw rate. This term asks the base to turn towards the target as well:

    L_θ = Σ_{i=1..N} w ‖ω^{k+i} − ω_r^{k+i}‖²,   ω_r^{k+i} = sat(K_θ wrap(θ_goal − θ̄^{k+i}), ω_max),

θ_goal = θ^k + Δ, Δ the bearing of the target's ground point from the wheel axle relative to
the heading (the front is where P is and where the arms reach; the hand's own position would
not do: an arm swung back to its limit makes a target behind look in front). The weight
w = W_θ β, β = S(|Δ|) · clip(‖r_d − h(q^k)‖ / e_0 − 1, 0, 1) with S a smoothstep from 0 at
|Δ| = 35° to 1 at 75°, is zero for targets in front and for targets near the task point
(within e_0 = 0.15 m) or over the axle (within r_0 = 0.15 m, where the bearing means nothing
and turning cannot help), so tracking a nearby reference is the paper's; it is W_θ for a far
target straight behind. The same share β of the velocity reference (16) is replaced by the
task velocity the turn would give, J(q̄) (0, ω_r, 0, ...), so that L_r does not fight the turn
(:class:`~wipmpc.ismpc.task_reference.ShapedReference`): the robot turns first and reaches as
the target comes round to its front. ω^{k+i} = ω^k + δ Σ_{j<i} u_ω^{k+j} is linear in U; the
term is returned as (H, g) over U like those of :mod:`wipmpc.ismpc.cost`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class HeadingSettings:
    """The heading-aware term's parameters.

    Attributes:
        weight: W_θ [(m)² in units of W_r]: 0 disables the term.
        gain: K_θ [1/s].
        omega_max: Bound on ω_r [rad/s].
        engage_error: e_0 [m]: below it the term is off, at 2 e_0 fully on.
        engage_distance: r_0 [m]: the same for the target's ground distance from the axle.
        side_angles: (Δ_0, Δ_1) [rad]: the term is off for |Δ| ≤ Δ_0, fully on for |Δ| ≥ Δ_1.
    """

    weight: float = 0.0
    gain: float = 2.0
    omega_max: float = 1.5
    engage_error: float = 0.15
    engage_distance: float = 0.15
    side_angles: tuple[float, float] = (np.radians(35.0), np.radians(75.0))


def heading_terms(
    q: np.ndarray, theta_bar: np.ndarray, r_d: np.ndarray, h0: np.ndarray, settings: HeadingSettings
) -> tuple[float, np.ndarray] | None:
    """(β, ω_r): the share β ∈ (0, 1] of the turn and ω_r^{k+i}, i = 1..N; None when the term is off.

    Args:
        q: q^k.
        theta_bar: θ̄^{k+i}, i = 1..N, shape (N,).
        r_d: Reference at t_{k+i}, shape (N, m), m ≥ 2 (its first two entries are a ground point).
        h0: Task value at q^k, shape (m,).
        settings: The parameters.
    """
    if settings.weight <= 0:
        return None
    e = (r_d[0] - h0).tolist()  # Python floats: a handful of scalars, no array calls
    error = math.sqrt(sum(x * x for x in e))
    engage = _clip01(error / settings.engage_error - 1.0)
    if engage <= 0:
        return None
    # the target's bearing from the wheel axle, relative to the heading; meaningless (and turning
    # pointless) for a target over the axle: off within r_0 of it, fully on beyond 2 r_0
    dx, dy = float(r_d[0, 0] - q[0]), float(r_d[0, 1] - q[1])
    engage *= _clip01(math.hypot(dx, dy) / settings.engage_distance - 1.0)
    if engage <= 0:
        return None
    target = math.atan2(dy, dx)
    delta = float(np.angle(np.exp(1j * (target - q[2]))))
    goal = q[2] + delta
    lo, hi = settings.side_angles
    x = np.clip((abs(delta) - lo) / (hi - lo), 0.0, 1.0)
    behind = x * x * (3.0 - 2.0 * x)  # smoothstep: 0 within lo of the front, 1 beyond hi
    goal = q[2] + delta
    beta = float(engage * behind)
    if beta <= 0:
        return None
    wrap = np.angle(np.exp(1j * (goal - theta_bar)))
    omega_r = np.clip(settings.gain * wrap, -settings.omega_max, settings.omega_max)
    return beta, omega_r


def _clip01(x: float) -> float:
    """x clipped to [0, 1] (np.clip for one float, without the array call)."""
    return min(max(x, 0.0), 1.0)


def heading_cost(
    omega0: float, w: np.ndarray, omega_r: np.ndarray, N: int, n_u: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(H, g) of L_θ over U (½ Uᵀ H U + gᵀ U is half of it, up to a constant).

    Args:
        omega0: ω^k [rad/s].
        w: Weights per stage i = 1..N, shape (N,).
        omega_r: ω_r^{k+i}, shape (N,).
        N: Horizon.
        n_u: Size of u (u_ω is its entry 1).
        dt: δ [s].
    """
    A = np.zeros((N, N * n_u))  # ω^{k+i} − ω^k = A[i−1] U
    for i in range(1, N + 1):
        A[i - 1, 1 : i * n_u : n_u] = dt
    Aw = A * w[:, None]
    return A.T @ Aw, -Aw.T @ (omega_r - omega0)


def heading_of_step(
    q: np.ndarray, aux: Any, r_d: np.ndarray, h: np.ndarray, cfg: Any
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The heading-aware term of one controller step: (w, ω_r, β), or None when it is off.

    Args:
        q: q^k.
        aux: The auxiliary trajectory (8) (its θ̄^{k+i}, i = 1..N).
        r_d: The reference at t_{k+i} (before any shaping), shape (N, m).
        h: Task values at q̄^{k+i}; h(q̄^{k+1}) stands for h(q^k).
        cfg: The :class:`~wipmpc.ismpc.config.ISMPCConfig` (its ``heading`` settings).

    Returns:
        The weights w and ω_r per stage (for L_θ, :func:`heading_cost`), and β for the reference.
    """
    settings = cfg.heading
    if settings.weight <= 0 or r_d.shape[1] < 2:
        return None
    theta_bar = np.asarray(aux.q[1:, 2], dtype=float)
    terms = heading_terms(q, theta_bar, r_d, h[0], settings)
    if terms is None:
        return None
    beta, omega_r = terms
    return np.full(theta_bar.shape, settings.weight * beta), omega_r, beta
