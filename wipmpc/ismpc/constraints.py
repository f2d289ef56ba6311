"""Input constraints of Sect. IV-C: torque limits mapped to linear constraints on u, eq. (15)."""

from __future__ import annotations

import numpy as np

from wipmpc.ismpc.prediction import HorizonModel


def torque_limit_rows(model: HorizonModel, tau_limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15) as G U ≤ h for i = 0..N−1.

    Ψ̄⁻¹ u ≤ Ψ̄⁻¹ᾱ + τ_M and −Ψ̄⁻¹ u ≤ τ_M − Ψ̄⁻¹ᾱ, block-diagonal over the stages.
    """
    N, n_u, _ = model.Psi_inv.shape
    blocks = np.zeros((N, n_u, N, n_u))
    idx = np.arange(N)
    blocks[idx, :, idx, :] = model.Psi_inv
    D = blocks.reshape(N * n_u, N * n_u)
    upper = (model.Psi_inv_alpha + tau_limit).reshape(-1)
    lower = (model.Psi_inv_alpha - tau_limit).reshape(-1)
    return np.vstack([D, -D]), np.concatenate([upper, -lower])
