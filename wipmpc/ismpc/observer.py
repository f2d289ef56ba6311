"""A state observer for offset-free IS-MPC: a Kalman filter on the augmented state (ν, θ).

The disturbance estimator of :mod:`wipmpc.ismpc.estimator` differentiates two consecutive
*measured* velocities, and the controller starts each plan from the measured ν. A velocity sensor
with σ_ν = 0.01 m/s puts M √2 σ_ν/δ ≈ 35 N of noise on the v row of that residual and 0.01 m/s
on the plan's initial state. This observer filters ν with the model instead (offset-free MPC with
a disturbance model: Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009). Its state is
x = (ν, θ), θ = w, or (w, Δb, Δτ_c) when the joint friction is estimated, and the model is (2'),

    M(q) ν̇ + c(q, ν) = E τ + H(ν) θ,   H = I (w only) or the friction regressor       (2')

with θ a random walk. Each control step (τ_{k−1} held over [t_{k−1}, t_k)):

* predict: ν⁻_k = ν̂_{k−1} + δ/2 (ν̇_a + ν̇_b) (Heun's method, second order: two evaluations of
  (2'), the same cost as the residual's two), ν̇_a = M⁻¹(E τ − c + H θ̂) at (q̃_{k−1}, ν̂_{k−1}),
  ν̇_b at (q̃_k, ν̂_{k−1} + δ ν̇_a); q̃ the measured configurations; θ⁻ = θ̂;
  P⁻ = F P Fᵀ + diag(Q_ν, Q_θ), F = [[I, δ M̄⁻¹ H], [0, I]] (∂c/∂ν left out);
* update with the measured ν̃_k, covariance R = diag(σ_ν²): the standard Kalman update.

The controller then plans from (q̃_k, ν̂_k) (:attr:`wipmpc.ismpc.controller.Plan.nu_filtered`)
and puts ŵ into its model as before. Under a known latency of d steps the filter runs on the
measured (d steps old) states, paired with the torque τ_{k−1−d} that made them, and the latency
prediction (:mod:`wipmpc.ismpc.latency`) starts from (q̃, ν̂).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from wipmpc.ismpc.kalman import kalman_gain

#: σ_ν [m/s, rad/s] the observer assumes when ``[estimator] velocity_noise`` is not given: the
#: default sensor's (:data:`wipmpc.disturbances.DEFAULT_NOISE_NU` at ``noise = 1``).
DEFAULT_VELOCITY_NOISE = 1e-2


class StateObserver:
    """The Kalman filter of (ν, θ) under (2'); a part of :class:`~wipmpc.ismpc.estimator.DisturbanceEstimator`.

    Args:
        terms: (q, ν) -> (M, c) of eq. (2), c with the modelled friction.
        E: The actuation matrix of eq. (3).
        sigma_nu: σ_ν per ν entry (the measurement noise).
        Q_nu: Process noise on ν per step (unmodelled accelerations: δ² σ_a²) per ν entry.
        Q_theta: Random walk of θ per step.
        P0_theta: Prior covariance of θ (diagonal).
    """

    def __init__(
        self,
        terms: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
        E: np.ndarray,
        sigma_nu: np.ndarray,
        Q_nu: np.ndarray,
        Q_theta: np.ndarray,
        P0_theta: np.ndarray,
    ) -> None:
        self._terms = terms
        self.E = E
        self.nv = E.shape[0]
        self.R = np.asarray(sigma_nu, dtype=float) ** 2
        self.Q = np.diag(np.r_[Q_nu, Q_theta])
        self.P0_theta = np.asarray(P0_theta, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forgets everything: the next measurement initializes ν̂."""
        self.nu: np.ndarray | None = None
        self.q: np.ndarray | None = None
        self.P: np.ndarray | None = None

    def start(self, q: np.ndarray, nu: np.ndarray, theta: np.ndarray) -> None:
        """(Re)initializes ν̂ at a measurement, P_νν = R, keeping θ̂'s covariance if there is one."""
        n = self.nv + theta.size
        P = np.zeros((n, n))
        P[: self.nv, : self.nv] = np.diag(self.R)
        if self.P is not None and self.P.shape == P.shape:
            P[self.nv :, self.nv :] = self.P[self.nv :, self.nv :]
        else:
            P[self.nv :, self.nv :] = self.P0_theta
        self.q, self.nu, self.P = q.copy(), nu.copy(), P

    def acceleration(
        self, q: np.ndarray, nu: np.ndarray, tau: np.ndarray, force: np.ndarray
    ) -> tuple[np.ndarray, tuple]:
        """ν̇ = M⁻¹(E τ − c + f) of eq. (2') at (q, ν), and M's Cholesky factor."""
        M, c = self._terms(q, nu)
        factor = cho_factor(M)
        return cho_solve(factor, self.E @ tau - c + force), factor

    def predict(
        self, q1: np.ndarray, tau: np.ndarray, theta: np.ndarray, H: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ν⁻, F_νθ): Heun's step of (2') from (q̃_{k−1}, ν̂_{k−1}) to the measured q̃_k, and δ M̄⁻¹ H."""
        assert self.q is not None and self.nu is not None
        force = H @ theta
        a0, f0 = self.acceleration(self.q, self.nu, tau, force)
        a1, f1 = self.acceleration(q1, self.nu + dt * a0, tau, force)
        F_nt = 0.5 * dt * (cho_solve(f0, H) + cho_solve(f1, H))
        return self.nu + 0.5 * dt * (a0 + a1), F_nt

    def update(
        self, q1: np.ndarray, nu1: np.ndarray, tau: np.ndarray, theta: np.ndarray, H: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """One predict-update with the measurement (q̃_k, ν̃_k); returns (ν̂_k, θ̂_k)."""
        assert self.P is not None
        nv = self.nv
        nu_prior, F_nt = self.predict(q1, tau, theta, H, dt)
        P = self.P
        # F P Fᵀ with F = [[I, F_nt], [0, I]], by blocks
        P_nn, P_nt, P_tt = P[:nv, :nv], P[:nv, nv:], P[nv:, nv:]
        FP_nt = P_nt + F_nt @ P_tt
        P_prior = np.empty_like(P)
        P_prior[:nv, :nv] = P_nn + F_nt @ P_nt.T + P_nt @ F_nt.T + F_nt @ P_tt @ F_nt.T
        P_prior[:nv, nv:] = FP_nt
        P_prior[nv:, :nv] = FP_nt.T
        P_prior[nv:, nv:] = P_tt
        P_prior += self.Q
        S = P_prior[:nv, :nv] + np.diag(self.R)
        PHt = P_prior[:, :nv]
        K = kalman_gain(PHt, S)
        x = np.r_[nu_prior, theta] + K @ (nu1 - nu_prior)
        P_post = P_prior - K @ PHt.T
        self.P = 0.5 * (P_post + P_post.T)
        self.q, self.nu = q1.copy(), x[:nv].copy()
        return self.nu, x[nv:].copy()

    @property
    def velocity_covariance(self) -> np.ndarray | None:
        """P_νν of ν̂ (None before the first measurement)."""
        return None if self.P is None else self.P[: self.nv, : self.nv].copy()
