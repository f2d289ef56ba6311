"""The impulse gate: an interval whose innovation stands out of its running RMS is an impulsive force.

A push or a collision is a large generalized force for ~0.1 s that no slowly varying parameter
explains. The estimates that learn slowly (the inertial parameters θ̂ of
:mod:`wipmpc.ismpc.adaptation`, the joints' friction corrections of :mod:`wipmpc.ismpc.estimator`)
would take a share of it and keep it for their long time constants; the gate tells them to hold
still through it, while ŵ (fast) follows it.
"""

from __future__ import annotations

import numpy as np

from wipmpc.jit import kernel

#: Time constant of the innovation's low-pass filter [s] (a push lasts ~0.1 s).
IMPULSE_FILTER_S = 0.1
#: Time constant of the running RMS the gate compares it with [s].
IMPULSE_SCALE_S = 1.0


class ImpulseGate:
    """Closes for ``hold_s`` after an interval whose low-passed innovation exceeds ``gate`` times its running RMS.

    The innovation low-passed over :data:`IMPULSE_FILTER_S` (a push's 100 N for 0.1 s stands out of
    the ~20 N of one interval's velocity noise on v) is compared, on each coordinate, with its RMS
    over :data:`IMPULSE_SCALE_S`; the gate opens after that first second.

    Args:
        gate: The threshold, in running RMS; None: the gate never closes.
        hold_s: How long it stays closed after an impulsive interval [s].
    """

    def __init__(self, gate: float | None, hold_s: float) -> None:
        self.gate = gate
        self.hold_s = hold_s
        self.reset()

    def reset(self) -> None:
        """Forgets the filters and the running RMS (open again, for its first second)."""
        self._e_f: np.ndarray | None = None  # the low-passed innovation
        self._e_ms: np.ndarray | None = None  # its running mean square
        self._n = 0
        self._t0: float | None = None
        self.closed_until = -np.inf

    def closed(self, t: float, innovation: np.ndarray, dt: float) -> bool:
        """Folds in this interval's innovation; whether the slow estimates hold still at ``t``."""
        e = np.asarray(innovation, dtype=float)
        if self._t0 is None:
            self._t0 = t
        if self._e_f is None or self._e_ms is None:
            self._e_f, self._e_ms = e.copy(), np.zeros_like(e)
            beta = 1.0  # e_f = e
        else:
            beta = dt / (IMPULSE_FILTER_S + dt)
        # the mean square learns from every interval (its plain mean over the first second, then
        # forgetting): a lasting change (a fall, a new payload) raises it and reopens the gate
        # within ~IMPULSE_SCALE_S instead of freezing the estimates for good
        self._n += 1
        weight = max(1.0 / self._n, dt / (IMPULSE_SCALE_S + dt))
        armed = self.gate is not None and t - self._t0 >= IMPULSE_SCALE_S
        threshold = 0.0 if self.gate is None else float(self.gate) ** 2
        if _filter_and_test(e, self._e_f, self._e_ms, beta, weight, threshold, armed):
            self.closed_until = t + self.hold_s
        return t < self.closed_until


@kernel("b1(f8[:], f8[:], f8[:], f8, f8, f8, b1)")
def _filter_and_test(e, e_f, e_ms, beta, weight, threshold, armed):
    """e_f += β (e − e_f); whether (``armed``) some e_f² > threshold · e_ms; then e_ms += weight (e_f² − e_ms)."""
    exceeded = False
    for i in range(e.size):
        e_f[i] += beta * (e[i] - e_f[i])
        f2 = e_f[i] * e_f[i]
        if armed and f2 > threshold * e_ms[i]:
            exceeded = True
        e_ms[i] += weight * (f2 - e_ms[i])
    return exceeded
