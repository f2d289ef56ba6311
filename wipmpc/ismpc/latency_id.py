"""Identifying a measurement latency the controller was not told (``[estimator] identify_delay``).

With a latency of d control steps the measured interval [x̃_{k−1}, x̃_k] is the plant's
[x(t_{k−1−d}), x(t_{k−d})], driven by the torque τ_{k−1−d}. The estimator's residual of eq. (2')
over that interval with a candidate delay j,

    y_j = M̄ (ν̃_k − ν̃_{k−1})/Δt + c̄ − E τ_{k−1−j},                j = 0 .. d_max,

is the slowly varying disturbance w plus the sensor noise for j = d, and additionally
E (τ_{k−1−d} − τ_{k−1−j}) for j ≠ d: the torque changes the wrong pairing leaves in. The noise
is common to all candidates (one measured interval), so they differ by those torque changes.

Each candidate's innovation e_j = y_j − ȳ_j about its own low-pass mean ȳ_j (time constant
``DELAY_MEAN_S``) is scored by an exponentially weighted mean of eᵀ R⁻¹ e over ``delay_filter_s``
(R the residual's noise variance per coordinate). The latency d̂ is the candidate of the lowest score, switched to only
when its score has stayed below ``DELAY_SWITCH_RATIO`` times the current one's for ``DELAY_DWELL``
intervals (after ``DELAY_MIN_INTERVALS``), and past the first ``DELAY_SETTLED_S`` below
``DELAY_SETTLED_RATIO`` for ``DELAY_SETTLED_DWELL``. An interval's score is capped at
``DELAY_OUTLIER`` times the current mean (its innovation shrunk alike in the means), so that a
push, to which the torques respond, does not pick an older torque.

Until a candidate wins, d̂ is ``initial`` (0 by default). A latency assumed too small can make the
robot fall before the evidence is in: navigation-setpoint, whose wheels start near their limit,
fell at 0.38 s with 2 untold steps from d̂ = 0, and from ``initial = 3`` it identifies 2 at 0.18 s
and reaches its set-point. One assumed too large costs tracking while it lasts, and on the
unknown-latency campaign starting from 3 lost more runs than it won (docs/ROBUSTNESS.md), hence
the default. The estimator keeps one residual filter per candidate pairing
(:class:`~wipmpc.ismpc.estimator.DisturbanceEstimator`), so that at a switch ŵ continues from the
winner's estimate rather than from the one the wrong torques drove.

The score does not separate the controller's response to the noise from a latency: with sensor
noise the candidates' scores differ by ~10 % once the robot tracks, against 1.5-50 × (most
wrong candidates) over its first 0.4 s, when the torques move the most (helix runs of the
unknown-latency campaign); hence the stricter rule once settled. The controller
pairs the estimator's states with τ_{k−1−d̂} and predicts the measured state through the last d̂
torques (:mod:`wipmpc.ismpc.latency`), as with a latency it was told.
"""

from __future__ import annotations

import numpy as np

from wipmpc.jit import kernel

#: A candidate replaces the current latency when its score is below this share of the current's.
DELAY_SWITCH_RATIO = 0.5
#: Intervals scored before the first switch (the scores' means need a few samples).
DELAY_MIN_INTERVALS = 5
#: Consecutive intervals a candidate must stay better before it replaces the current latency.
DELAY_DWELL = 5
#: After this long [s] of scored intervals a switch needs DELAY_SETTLED_RATIO for DELAY_SETTLED_DWELL
#: intervals: the start (the robot driving to its reference) excites every pairing, while later, under
#: sensor noise, the candidates' scores differ by ~10 % (the noise is common to all) and a push, to
#: which the torques respond, favours an older torque for a while (helix with no latency and a
#: 9.9 N·s push picked 3 steps).
DELAY_SETTLED_S = 1.0
DELAY_SETTLED_RATIO = 0.4
DELAY_SETTLED_DWELL = 50
#: Time constant [s] of each candidate's mean ȳ_j, the reference of its innovation: fast enough to
#: follow a disturbance that moves with the posture (helix with links × 0.7 and no latency picked
#: 1 step with a 0.5-s mean: the torques follow that disturbance with a lag, so the shifted pairing
#: looked smoother; with 0.1 s it stays at 0, 5.6 → 1.1 mm).
DELAY_MEAN_S = 0.1
#: An interval's score is capped at this many times the current candidate's mean score: during a
#: push the controller's reaction makes the torque follow the force, and an older torque then
#: "explains" the push (measured: helix with no latency switched to 3 steps at a push).
DELAY_OUTLIER = 10.0


def pairing_residuals(base: np.ndarray, torques: list[np.ndarray], E: np.ndarray) -> np.ndarray:
    """y_j = base − E τ_{k−1−j}, one row per pairing j of ``torques`` (newest first)."""
    return base[None, :] - np.asarray(torques) @ E.T


class DelayIdentifier:
    """The latency d̂ ∈ {0 .. d_max} that best pairs measured intervals with torques (module docstring).

    Args:
        max_steps: d_max [control steps].
        filter_s: Time constant of the candidates' means and of their scores [s].
        initial: d̂ until a candidate wins [control steps]. Above 0 it is a hedge without evidence: until
            the first switch (or the end of the start, ``DELAY_SETTLED_S``) any candidate whose score
            stays below its own for ``DELAY_DWELL`` intervals replaces it, and the estimator pairs its
            residual with the best-scoring candidate meanwhile.
    """

    def __init__(self, max_steps: int, filter_s: float, initial: int = 0) -> None:
        self.max_steps = int(max_steps)
        self.filter_s = float(filter_s)
        self.initial = int(initial)
        if not 0 <= self.initial <= self.max_steps:
            raise ValueError(f"initial latency {self.initial} is outside 0..{self.max_steps}")
        self.reset()

    def reset(self) -> None:
        """d̂ = the initial latency and the scores forgotten."""
        self.delay = self.initial
        self.best = self.initial  # the candidate of the lowest score at the last interval
        self.settled = False  # past the start (DELAY_SETTLED_S of scored intervals)
        self.switched = False  # d̂ has changed at least once
        self.intervals = 0
        self._mean: np.ndarray | None = None  # ȳ_j, shape (d_max + 1, nv)
        self.scores = np.zeros(self.max_steps + 1)
        self._candidate: int | None = None  # the candidate that has been better, and for how long
        self._dwell = 0

    @property
    def trusted(self) -> bool:
        """Whether the pairing d̂ rests on evidence: a switch to it, or the start over without one."""
        return self.switched or self.settled

    @property
    def confirmed(self) -> bool:
        """Whether d̂ follows the usual switching rules: not a hedge above 0 still waiting for its first evidence."""
        return self.initial == 0 or self.trusted

    def update(self, base: np.ndarray, torques: list[np.ndarray], E: np.ndarray, R: np.ndarray, dt: float) -> int:
        """Scores one interval and returns d̂.

        Args:
            base: M̄ (ν̃_k − ν̃_{k−1})/Δt + c̄, the residual without the torque.
            torques: τ_{k−1}, τ_{k−2}, ..., newest first (at least d_max + 1 of them).
            E: The actuation matrix of eq. (2).
            R: The residual's noise variance per coordinate.
            dt: The interval [s].
        """
        return self.update_residuals(pairing_residuals(base, torques[: self.max_steps + 1], E), R, dt)

    def update_residuals(self, Y: np.ndarray, R: np.ndarray, dt: float) -> int:
        """:meth:`update` from the candidates' residuals y_j = base − E τ_{k−1−j} (rows j = 0..d_max)."""
        Y = Y[: self.max_steps + 1]
        if self._mean is None:
            if not np.isfinite(Y).all():
                return self.delay
            self._mean = Y.copy()
        # a burst (a push, an impact) is capped alike for all
        cap = (
            DELAY_OUTLIER * max(float(self.scores[self.delay]), 1e-12)
            if self.intervals >= DELAY_MIN_INTERVALS
            else np.inf
        )
        if not _score(Y, self._mean, self.scores, R, dt / (self.filter_s + dt), dt / (DELAY_MEAN_S + dt), cap):
            return self.delay
        self.intervals += 1
        best = int(self.scores.argmin())
        self.best = best
        settled = self.intervals * dt > DELAY_SETTLED_S  # past the start: stronger evidence to switch
        self.settled = settled
        ratio, dwell = (DELAY_SETTLED_RATIO, DELAY_SETTLED_DWELL) if settled else (DELAY_SWITCH_RATIO, DELAY_DWELL)
        if not self.confirmed:  # the initial guess has no evidence for it: any better candidate replaces it
            ratio = 1.0
        better = best != self.delay and self.scores[best] < ratio * self.scores[self.delay]
        self._dwell = self._dwell + 1 if better and best == self._candidate else int(better)
        self._candidate = best if better else None
        if self.intervals >= DELAY_MIN_INTERVALS and self._dwell >= dwell:
            self.delay, self._dwell, self._candidate, self.switched = best, 0, None, True
        return self.delay


@kernel("b1(f8[:, :], f8[:, :], f8[:], f8[:], f8, f8, f8)")
def _score(Y, mean, scores, R, beta, beta_m, cap):
    """The candidates' scores and means advanced by one interval in place; False (and nothing done) if Y is not finite.

    Candidate j's score is s_j = Σ e²/R with e = y_j − ȳ_j, capped at ``cap`` (e scaled alike, so
    the means see the capped interval too); ȳ_j += β_m e and the score's filter += β (s_j − score).
    """
    C, nv = Y.shape
    for j in range(C):
        for i in range(nv):
            if not np.isfinite(Y[j, i]):
                return False
    for j in range(C):
        s = 0.0
        for i in range(nv):
            e = Y[j, i] - mean[j, i]
            s += e * e / R[i]
        f = np.sqrt(min(1.0, cap / max(s, 1e-300)))
        for i in range(nv):
            mean[j, i] += beta_m * f * (Y[j, i] - mean[j, i])
        scores[j] += beta * (min(s, cap) - scores[j])
    return True
