"""The estimator's Kalman update (wipmpc/ismpc/kalman.py) against the textbook formulas."""

from __future__ import annotations

import numpy as np

from wipmpc.ismpc.kalman import kalman_gain, measurement_update


def _textbook(x, P, H, R, y):
    S = H @ P @ H.T + np.diag(R)
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ (y - H @ x), P - K @ H @ P


def test_measurement_update_is_the_textbook_kalman_update():
    rng = np.random.default_rng(7)
    for n, m in [(14, 7), (7, 7), (5, 2)]:
        L = rng.normal(size=(n, n))
        P = L @ L.T + 0.1 * np.eye(n)
        H = rng.normal(size=(m, n))
        R = rng.uniform(0.1, 2.0, m)
        x, y = rng.normal(size=n), rng.normal(size=m)
        x_ref, P_ref = _textbook(x, P, H, R, y)
        x_new, P_new = x.copy(), P.copy()
        measurement_update(x_new, P_new, H, R, y)
        np.testing.assert_allclose(x_new, x_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P_new, 0.5 * (P_ref + P_ref.T), rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(P_new, P_new.T)  # symmetrized
        # the gain the other filters use is the same one
        K = kalman_gain(P @ H.T, H @ P @ H.T + np.diag(R))
        np.testing.assert_allclose(x + K @ (y - H @ x), x_ref, rtol=1e-10, atol=1e-12)


def test_an_indefinite_innovation_covariance_takes_the_lu_solve():
    # P indefinite (a covariance lost to rounding): S = H P Hᵀ + R is not positive definite, so the
    # Cholesky factorization fails and the update is the general solve's, still K = P Hᵀ S⁻¹
    P = np.diag([1.0, -3.0, 2.0])
    H = np.eye(3)[:2]
    R = np.array([0.5, 0.5])
    x, y = np.array([0.1, 0.2, 0.3]), np.array([1.0, -1.0])
    x_ref, P_ref = _textbook(x, P, H, R, y)
    measurement_update(x, P, H, R, y)
    np.testing.assert_allclose(x, x_ref, rtol=1e-12)
    np.testing.assert_allclose(P, P_ref, rtol=1e-12, atol=1e-12)
