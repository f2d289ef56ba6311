"""Step-to-step torque alternation ("chatter"): a figure of merit of a closed-loop run."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def alternating_share(
    tau: np.ndarray, threshold: float = 0.2, columns: Sequence[int] | slice | None = slice(0, 2)
) -> float:
    """Share of steps at which a torque reverses its change from one step to the next.

    Step k alternates when, on some selected actuator, Δτ_k = τ_k − τ_{k−1} and Δτ_{k+1} have
    opposite signs and both exceed ``threshold`` in magnitude. The share is over the steps
    k = 1..T−2 that have both differences.

    Args:
        tau: Torques, shape (T, n_u) (the commanded ones, ``log.tau_commanded``) [N·m].
        threshold: Smallest |Δτ| that counts [N·m].
        columns: Actuators to look at (default the two wheels, first in τ order); None for all.

    Returns:
        The share in [0, 1]; 0 when the run has fewer than three steps.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.ndim == 1:
        tau = tau[:, None]
    elif columns is not None:
        tau = tau[:, columns]
    if tau.shape[0] < 3 or tau.shape[1] == 0:
        return 0.0
    d = np.diff(tau, axis=0)
    before, after = d[:-1], d[1:]
    flips = (before * after < 0) & (np.abs(before) > threshold) & (np.abs(after) > threshold)
    return float(np.mean(np.any(flips, axis=1)))
