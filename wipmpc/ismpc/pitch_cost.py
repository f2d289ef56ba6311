"""An optional pitch-regulation cost, for the baseline MPC of the horizon study (not in the paper).

The MPCs the paper contrasts IS-MPC with (Sect. I) keep balance "by regulating to zero the body
pitch angle" over a long horizon. This term does that with the prediction model (9) already built:

    L_η = Σ_{i=1..N} ‖η^{k+i} − η*‖²_W,   η = (φ, v_φ),  η* = (φ*, 0),

where φ* is the static-equilibrium pitch of the terminal model (10) (not zero: it depends on the
arm posture). With the input held over each interval, η^{k+i+1} = Φ_i η^{k+i} + Γ_i (B_i u^{k+i}
+ f̄_i), so η^{k+i} is affine in U; the term is returned as (H, g) over U like those of
:mod:`wipmpc.ismpc.cost` (½ Uᵀ H U + gᵀ U is half the cost, up to a constant).
"""

from __future__ import annotations

import numpy as np

from wipmpc.ismpc.prediction import HorizonModel


def pitch_cost(
    model: HorizonModel, eta0: np.ndarray, eta_star: np.ndarray, weight: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(H, g) of L_η = Σ_{i=1..N} ‖η^{k+i} − η*‖²_W over U = (u^k, ..., u^{k+N−1}) stacked.

    Args:
        model: The discretized pitch model (9) along the auxiliary trajectory.
        eta0: η^k = (φ, v_φ) at t_k.
        eta_star: η* = (φ*, 0).
        weight: W: a scalar (the same on φ and v_φ) or the diagonal (w_φ, w_v).

    Returns:
        (H, g), of sizes N n_u.
    """
    N, _, n_u = model.B.shape
    w = np.broadcast_to(np.asarray(weight, dtype=float), (2,))
    A = np.empty((N, 2, N * n_u))  # η^{k+i+1} = A[i] U + c[i]
    c = np.empty((N, 2))
    row = np.zeros((2, N * n_u))
    const = np.asarray(eta0, dtype=float).copy()
    for i in range(N):
        row = model.Phi[i] @ row
        row[:, i * n_u : (i + 1) * n_u] += model.Gamma[i] @ model.B[i]
        const = model.Phi[i] @ const + model.Gamma[i] @ model.f_bar[i]
        A[i], c[i] = row, const
    A = A.reshape(2 * N, N * n_u)
    b = (np.asarray(eta_star, dtype=float)[None, :] - c).reshape(-1)
    Aw = A * np.tile(w, N)[:, None]
    return A.T @ Aw, -Aw.T @ b
