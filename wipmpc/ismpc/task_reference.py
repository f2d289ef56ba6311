"""The velocity reference (16) bounded by what the robot can do (large motions, docs/LARGE_MOTIONS.md).

Eq. (16), ṙ_r = ṙ_d + K (r_d − h(q̄)), asks a speed proportional to the error: 3 m away with K = 1
is 3 m/s at once, from rest. The QP then plans a prediction far from the state, the next step
linearizes along it (eq. 8) and the plans alternate between two linearizations. Here the
reference keeps to the robot's means along the horizon:

* its speed ‖ṙ_r‖ is at most ``speed`` (the feedback part K (r_d − h) is scaled down, direction kept);
* its feedback part ṙ_r − ṙ_d starts from the present one, ṙ^k − ṙ_d (ṙ^k = J ν^k), and
  changes by at most ``accel`` δ per stage: the robot is asked to catch up with the reference at
  a bounded acceleration (the reference's own acceleration, in ṙ_d, is left as it is).

The shaped reference enters the cost as (r_d, ṙ_d) = (h, ṙ_r), so that eq. (16) in
:mod:`wipmpc.ismpc.cost` and :mod:`wipmpc.ismpc.sparse` gives it back unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # [m/s²]
SPEED_SHARE = 0.5  # default speed bound: this share of R ψ̇_max
FALLBACK_SPEED = 2.0  # [m/s] without a wheel speed limit
ACCEL_SHARE = 0.4  # default acceleration bound: this share of g


@dataclass(frozen=True)
class ReferenceLimits:
    """Bounds on the task velocity reference; ``inf`` disables one.

    Attributes:
        speed: Largest ‖ṙ_r‖ [m/s].
        accel: Largest change of ṙ_r per second along the horizon, from ṙ^k [m/s²].
    """

    speed: float = np.inf
    accel: float = np.inf

    @property
    def active(self) -> bool:
        """Whether any bound is finite."""
        return bool(np.isfinite(self.speed) or np.isfinite(self.accel))


def _clip_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """Rows of v scaled down to norm ≤ bound."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, bound / np.maximum(n, 1e-300))


def _max_sq_norm(v: np.ndarray) -> float:
    """The largest squared norm of the rows of v."""
    return float(np.einsum("im,im->i", v, v).max())


def bounded_velocity_reference(
    r_d: np.ndarray,
    r_d_dot: np.ndarray,
    h: np.ndarray,
    K: np.ndarray,
    r_dot0: np.ndarray,
    dt: float,
    limits: ReferenceLimits,
) -> np.ndarray:
    """ṙ_r^{k+i}, i = 1..N, eq. (16) within the limits.

    Args:
        r_d: Reference at t_{k+i}, shape (N, m).
        r_d_dot: Its derivative, shape (N, m).
        h: Task values at q̄^{k+i}, shape (N, m).
        K: Diagonal of K, shape (m,).
        r_dot0: Task velocity at t_k, shape (m,).
        dt: δ [s].
        limits: The bounds.

    Returns:
        ṙ_r, shape (N, m).
    """
    ff = np.asarray(r_d_dot, dtype=float)
    fb = K * (np.asarray(r_d, dtype=float) - h)  # eq. (16)
    if math.isfinite(limits.speed) and _max_sq_norm(ff + fb) > limits.speed**2:
        ff = _clip_norm(ff, limits.speed)
        # the largest s ∈ [0, 1] with ‖ff + s fb‖ ≤ speed (ff already within it)
        a = np.einsum("im,im->i", fb, fb)
        b = np.einsum("im,im->i", ff, fb)
        c = np.einsum("im,im->i", ff, ff) - limits.speed**2
        disc = np.sqrt(np.maximum(b * b - a * c, 0.0))
        s = np.where(a > 0, (-b + disc) / np.maximum(a, 1e-300), 1.0)
        fb = fb * np.clip(s, 0.0, 1.0)[:, None]
    if math.isfinite(limits.accel):
        # the feedback part starts from what it is now, ṙ^k − ṙ_d, and changes by ≤ accel δ a stage
        step = limits.accel * dt
        start = np.asarray(r_dot0, dtype=float) - ff[0]
        d = np.empty_like(fb)  # the changes from start, stage by stage
        np.subtract(fb[0], start, out=d[0])
        np.subtract(fb[1:], fb[:-1], out=d[1:])
        if _max_sq_norm(d) > step * step:  # else within the bound already
            prev = start.tolist()
            rows = fb.tolist()
            for i, row in enumerate(rows):
                delta = [x - p for x, p in zip(row, prev)]
                norm = math.sqrt(sum(x * x for x in delta))
                scale = min(1.0, step / norm) if norm > 0 else 1.0
                prev = [p + scale * x for p, x in zip(prev, delta)]
                rows[i] = prev
            fb = np.array(rows)
    return ff + fb


class ShapedReference:
    """Eq. (16) within :class:`ReferenceLimits`, step after step (the controller keeps one).

    The feedback part of the previous step's reference (its first stage) is where this step's
    starts, so the acceleration bound acts in time as a rate limiter; the first step (or after
    :meth:`reset`) starts from the present task velocity ṙ^k = J(q̄^{k+1}) ν^k.

    Args:
        K: Diagonal of K, shape (m,).
        dt: δ [s].
        limits: The bounds.
    """

    def __init__(self, K: np.ndarray, dt: float, limits: ReferenceLimits) -> None:
        self.K, self.dt, self.limits = np.asarray(K, dtype=float), float(dt), limits
        self._active = limits.active
        self._feedback: np.ndarray | None = None

    def reset(self) -> None:
        """Forgets the previous reference."""
        self._feedback = None

    def state(self) -> np.ndarray | None:
        """What the next step needs (see :meth:`load`)."""
        return self._feedback

    def load(self, state: np.ndarray | None) -> None:
        """Sets the state saved by :meth:`state` (None: :meth:`reset`)."""
        self._feedback = state

    def __call__(
        self,
        r_d: np.ndarray,
        r_d_dot: np.ndarray,
        h: np.ndarray,
        J: np.ndarray,
        nu: np.ndarray,
        turn: tuple[np.ndarray, np.ndarray, float] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(r_d, ṙ_d) to hand to the cost so that eq. (16) gives the bounded ṙ_r (unchanged if no bound).

        Args:
            r_d: Reference at t_{k+i}, i = 1..N, shape (N, m).
            r_d_dot: Its derivative, shape (N, m).
            h: Task values at q̄^{k+i}, shape (N, m).
            J: Task Jacobians at q̄^{k+i}, shape (N, m, nv).
            nu: ν^k.
            turn: (w, ω_r, β) of :func:`wipmpc.ismpc.heading.heading_of_step`: the share β of ṙ_r is
                replaced by the task velocity of a turn at ω_r^{k+i}, J(q̄^{k+i}) (0, ω_r, 0, ...).
        """
        if not self._active and turn is None:
            self._feedback = None
            return r_d, r_d_dot
        ff = np.asarray(r_d_dot, dtype=float)
        fb0 = J[0] @ nu - ff[0] if self._feedback is None else self._feedback
        r_dot_r = bounded_velocity_reference(r_d, r_d_dot, h, self.K, fb0 + ff[0], self.dt, self.limits)
        self._feedback = r_dot_r[0] - ff[0]
        if turn is not None:
            _, omega_r, beta = turn
            r_dot_r = (1.0 - beta) * r_dot_r + beta * J[:, :, 1] * omega_r[:, None]
        return np.array(h, dtype=float), r_dot_r


def default_reference_limits(
    robot: object, task: object, speed: float | None = None, accel: float | None = None
) -> ReferenceLimits:
    """The bounds of a scenario: given values (0 = no bound), else the defaults.

    Defaults: half the base speed the wheel speed limit allows, R ψ̇_max / 2 (2 m/s without a
    wheel limit), and 0.4 g, the acceleration of a lean of about 22° from φ*, a regime where
    the linearized pitch model (9) still holds (docs/LARGE_MOTIONS.md has the measurements).

    Args:
        robot: The robot (its wheel radius R and wheel speed limit ψ̇_max).
        task: The task (unused: the same bounds for ground and hand points).
        speed: The scenario's [mpc] reference_speed [m/s], or None.
        accel: The scenario's [mpc] reference_accel [m/s²], or None.
    """
    wheel = float(getattr(robot, "R", 0.0)) * float(getattr(robot, "wheel_velocity_limit", np.inf))
    default_speed = SPEED_SHARE * wheel if np.isfinite(wheel) and wheel > 0 else FALLBACK_SPEED
    default_accel = ACCEL_SHARE * GRAVITY

    def pick(value: float | None, default: float) -> float:
        if value is None:
            return default
        return float(value) if value > 0 else np.inf

    return ReferenceLimits(speed=pick(speed, default_speed), accel=pick(accel, default_accel))
