"""The Kalman gain of the estimator's small filters, K = P Hᵀ S⁻¹ with S = H P Hᵀ + R.

:func:`measurement_update` is the whole update (gain, state, covariance) as one compiled loop.

S is symmetric positive definite; its Cholesky solve through LAPACK (``dposv``) costs 3 µs at the
filters' sizes (7 × 7), where ``scipy.linalg.solve`` spends 60 µs and ``numpy.linalg.solve`` 16 µs
in their Python-side checks (measured on this project's machine, one BLAS thread).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from wipmpc.jit import kernel


def kalman_gain(PHt: np.ndarray, S: np.ndarray) -> np.ndarray:
    """K = PHt S⁻¹ for a symmetric positive definite S (a general solve if its Cholesky fails)."""
    _, X, info = lapack.dposv(S, PHt.T)  # S X = (P Hᵀ)ᵀ, X = S⁻¹ H P
    if info != 0:  # not positive definite in floating point: the LU solve
        X = np.linalg.solve(S, PHt.T)
    return X.T


@kernel("void(f8[:], f8[:, :], f8[:, :], f8[:], f8[:])")
def measurement_update(x, P, H, R, y):
    """One Kalman measurement update in place: y = H x + v, v ~ N(0, diag R).

    K = P Hᵀ S⁻¹ with S = H P Hᵀ + diag R (its Cholesky factor; the LU solve if S is not positive
    definite in floating point, as :func:`kalman_gain`), x ← x + K (y − H x), P ← P − K H P
    symmetrized.
    """
    n, m = x.size, y.size
    PHt = np.zeros((n, m))
    for i in range(n):
        for r in range(m):
            acc = 0.0
            for j in range(n):
                acc += P[i, j] * H[r, j]
            PHt[i, r] = acc
    S = np.zeros((m, m))
    for r in range(m):
        for c in range(m):
            acc = R[r] if r == c else 0.0
            for j in range(n):
                acc += H[r, j] * PHt[j, c]
            S[r, c] = acc
    X = np.ascontiguousarray(PHt.T)  # S X = (P Hᵀ)ᵀ: X = S⁻¹ H P, K = Xᵀ
    L = np.zeros((m, m))
    definite = True
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            definite = False
            break
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            acc = S[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    if definite:
        for c in range(n):
            for i in range(m):  # L z = b
                acc = X[i, c]
                for k in range(i):
                    acc -= L[i, k] * X[k, c]
                X[i, c] = acc / L[i, i]
            for i in range(m - 1, -1, -1):  # Lᵀ x = z
                acc = X[i, c]
                for k in range(i + 1, m):
                    acc -= L[k, i] * X[k, c]
                X[i, c] = acc / L[i, i]
    else:
        X = np.linalg.solve(S, X)  # X is still (P Hᵀ)ᵀ: the factorization stopped before the solves
    innovation = np.empty(m)
    for r in range(m):
        acc = y[r]
        for j in range(n):
            acc -= H[r, j] * x[j]
        innovation[r] = acc
    for i in range(n):
        acc = 0.0
        for r in range(m):
            acc += X[r, i] * innovation[r]
        x[i] += acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for r in range(m):
                acc += X[r, i] * PHt[j, r]
            P[i, j] -= acc
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s
