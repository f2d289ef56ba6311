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

from dataclasses import dataclass

import numpy as np

from wipmpc.jit import kernel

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
    out = np.empty(np.shape(h))
    _bounded_reference(
        np.ascontiguousarray(r_d, dtype=float), np.ascontiguousarray(r_d_dot, dtype=float),
        np.ascontiguousarray(h, dtype=float), np.asarray(K, dtype=float), np.asarray(r_dot0, dtype=float),
        float(dt), float(limits.speed), float(limits.accel), out,
    )  # fmt: skip
    return out


@kernel("void(f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:], f8, f8, f8, f8[:, :])")
def _bounded_reference(r_d, r_d_dot, h, K, r_dot0, dt, speed, accel, out):
    """:func:`bounded_velocity_reference` into ``out`` (an infinite bound is no bound).

    The feed-forward ṙ_d and the feedback K (r_d − h) of eq. (16): where some stage's sum is faster
    than ``speed``, ṙ_d is clipped to it and the feedback scaled by the largest s ∈ [0, 1] with
    ‖ṙ_d + s K (r_d − h)‖ ≤ speed; then the feedback part changes by ≤ accel δ a stage, from
    ṙ^k − ṙ_d^{k+1} on (a rate limiter, only where some change exceeds it).
    """
    N, m = h.shape
    ff = r_d_dot.copy()
    fb = np.empty((N, m))
    for i in range(N):
        for j in range(m):
            fb[i, j] = K[j] * (r_d[i, j] - h[i, j])
    if np.isfinite(speed):
        fastest = 0.0
        for i in range(N):
            acc = 0.0
            for j in range(m):
                acc += (ff[i, j] + fb[i, j]) ** 2
            fastest = max(fastest, acc)
        if fastest > speed * speed:
            for i in range(N):
                nf = 0.0
                for j in range(m):
                    nf += ff[i, j] * ff[i, j]
                scale = min(1.0, speed / max(np.sqrt(nf), 1e-300))
                a = 0.0
                b = 0.0
                c = -speed * speed
                for j in range(m):
                    ff[i, j] *= scale
                    a += fb[i, j] * fb[i, j]
                    b += ff[i, j] * fb[i, j]
                    c += ff[i, j] * ff[i, j]
                s = (-b + np.sqrt(max(b * b - a * c, 0.0))) / max(a, 1e-300) if a > 0 else 1.0
                s = min(max(s, 0.0), 1.0)
                for j in range(m):
                    fb[i, j] *= s
    if np.isfinite(accel):
        step = accel * dt
        prev = np.empty(m)
        for j in range(m):
            prev[j] = r_dot0[j] - ff[0, j]
        largest = 0.0
        for i in range(N):
            acc = 0.0
            for j in range(m):
                d = fb[i, j] - (prev[j] if i == 0 else fb[i - 1, j])
                acc += d * d
            largest = max(largest, acc)
        if largest > step * step:  # else within the bound already
            for i in range(N):
                norm = 0.0
                for j in range(m):
                    norm += (fb[i, j] - prev[j]) ** 2
                norm = np.sqrt(norm)
                scale = min(1.0, step / norm) if norm > 0 else 1.0
                for j in range(m):
                    prev[j] += scale * (fb[i, j] - prev[j])
                    fb[i, j] = prev[j]
    for i in range(N):
        for j in range(m):
            out[i, j] = ff[i, j] + fb[i, j]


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
