"""Step-to-step torque alternation ("chatter") of a run."""

from __future__ import annotations

import numpy as np


def alternating_share(tau: np.ndarray, threshold: float = 0.2, columns: slice = slice(0, 2)) -> float:
    """Share of the steps at which a torque alternates.

    Step k alternates when, on some actuator of ``columns`` (the two wheels by default), the
    changes Δτ_k = τ_k − τ_{k−1} and Δτ_{k+1} have opposite signs and both exceed ``threshold``
    in magnitude [N·m].

    Args:
        tau: Torques, shape (T, n_τ) [N·m] (the commanded torques of eq. (17)).
        threshold: Smallest change that counts [N·m].
        columns: The actuators looked at.

    Returns:
        The share in [0, 1] of the T − 2 interior steps; 0 for fewer than 3 steps.
    """
    tau = np.asarray(tau, dtype=float)
    if tau.ndim != 2 or tau.shape[0] < 3:
        return 0.0
    d = np.diff(tau[:, columns], axis=0)
    flips = (d[:-1] * d[1:] < 0) & (np.abs(d[:-1]) > threshold) & (np.abs(d[1:]) > threshold)
    return float(np.mean(np.any(flips, axis=1)))
