"""Identifying a measurement latency the controller was not told (``[estimator] identify_delay``).

With a latency of d control steps the measured interval [x̃_{k−1}, x̃_k] is the plant's
[x(t_{k−1−d}), x(t_{k−d})], driven by the torque τ_{k−1−d}. The estimator's residual of eq. (2')
over that interval with a candidate delay j,

    y_j = M̄ (ν̃_k − ν̃_{k−1})/Δt + c̄ − E τ_{k−1−j},                j = 0 .. d_max,

is the slowly varying disturbance w plus the sensor noise for j = d, and additionally
E (τ_{k−1−d} − τ_{k−1−j}) for j ≠ d: the torque changes the wrong pairing leaves in. The
noise is common to all candidates (one measured interval), so the candidates differ only by
those torque changes. Each candidate's innovation e_j = y_j − ȳ_j about its own low-pass mean ȳ_j
(time constant ``delay_filter_s``) is scored by an exponentially weighted mean of eᵀ R⁻¹ e (R the
residual's noise variance, per coordinate); the latency is the candidate of the lowest score,
switched to only when its score is below ``DELAY_SWITCH_RATIO`` times the current one's (no
chatter between two candidates that explain the data alike) and after ``DELAY_MIN_INTERVALS``
intervals. The controller then pairs the estimator's states with τ_{k−1−d̂} and predicts the
measured state through the last d̂ torques (:mod:`wipmpc.ismpc.latency`), as with a latency it
was told.
"""

from __future__ import annotations

import numpy as np

#: A candidate replaces the current latency when its score is below this share of the current's.
DELAY_SWITCH_RATIO = 0.7
#: Intervals scored before the first switch (the scores' means need a few samples).
DELAY_MIN_INTERVALS = 10


class DelayIdentifier:
    """The latency d̂ ∈ {0 .. d_max} that best pairs measured intervals with torques (module docstring).

    Args:
        max_steps: d_max [control steps].
        filter_s: Time constant of the candidates' means and of their scores [s].
    """

    def __init__(self, max_steps: int, filter_s: float) -> None:
        self.max_steps = int(max_steps)
        self.filter_s = float(filter_s)
        self.reset()

    def reset(self) -> None:
        """d̂ = 0 and the scores forgotten."""
        self.delay = 0
        self.intervals = 0
        self._mean: np.ndarray | None = None  # ȳ_j, shape (d_max + 1, nv)
        self.scores = np.zeros(self.max_steps + 1)

    def update(self, base: np.ndarray, torques: list[np.ndarray], E: np.ndarray, R: np.ndarray, dt: float) -> int:
        """Scores one interval and returns d̂.

        Args:
            base: M̄ (ν̃_k − ν̃_{k−1})/Δt + c̄, the residual without the torque.
            torques: τ_{k−1}, τ_{k−2}, ..., newest first (at least d_max + 1 of them).
            E: The actuation matrix of eq. (2).
            R: The residual's noise variance per coordinate.
            dt: The interval [s].
        """
        Y = base[None, :] - np.array(torques[: self.max_steps + 1]) @ E.T  # y_j, one row per candidate
        if not np.all(np.isfinite(Y)):
            return self.delay
        beta = dt / (self.filter_s + dt)
        if self._mean is None:
            self._mean = Y.copy()
        e = Y - self._mean
        self._mean += beta * e
        self.scores += beta * (np.sum(e * e / R[None, :], axis=1) - self.scores)
        self.intervals += 1
        best = int(np.argmin(self.scores))
        if self.intervals >= DELAY_MIN_INTERVALS and self.scores[best] < DELAY_SWITCH_RATIO * self.scores[self.delay]:
            self.delay = best
        return self.delay
