"""The stability constraint of Sect. IV-B, eqs. (10)-(13), with the truncated tail.

For t ≥ t_{k+N} the pitch follows the time-invariant model (11) at x* = (q*, 0), u = 0 (10),
where q* is the last auxiliary configuration with φ replaced by the static-equilibrium pitch φ*.
With T*'s unstable row w (the left eigenvector of A*_η for its positive eigenvalue λ_u*),
η_u = wᵀη obeys (12), η̇_u = λ_u* η_u + f_u*, and stays bounded iff (13):
η_u^{k+N} = −f_u*/λ_u*. Since f*_η = −A*_η η* at an equilibrium, f_u* = −λ_u* wᵀη* and (13)
reads wᵀ η^{k+N} = wᵀ η*: one equality row on the inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.ismpc.prediction import HorizonModel
from wipmpc.jit import kernel


@dataclass(frozen=True)
class TerminalPitch:
    """The time-invariant tail (11) and its unstable mode.

    Attributes:
        phi_star: φ* [rad].
        A_star: A*_η, shape (2, 2).
        lambda_u: λ_u* > 0 [1/s].
        w: Unstable row of T*, scaled so that w[1] = 1 (η_u = w_φ φ + v_φ) [rad/s].
        eta_star: η* = (φ*, 0).
        f_u: f_u* = wᵀ f*_η.
    """

    phi_star: float
    A_star: np.ndarray
    lambda_u: float
    w: np.ndarray
    eta_star: np.ndarray
    f_u: float

    @property
    def eta_u_target(self) -> float:
        """−f_u*/λ_u*, the right-hand side of eq. (13)."""
        return -self.f_u / self.lambda_u

    def eta_u(self, eta: np.ndarray) -> float:
        """η_u = wᵀη."""
        return float(self.w @ eta)


def terminal_pitch(pitch: PitchDynamics, q_last: np.ndarray) -> TerminalPitch:
    """Eqs. (10)-(12) at the last auxiliary configuration."""
    q_star = np.array(q_last, dtype=float).copy()
    phi_star = pitch.equilibrium_pitch(q_star)
    q_star[3] = phi_star  # eq. (10)
    n_u = pitch.robot.n_u
    lin = pitch.linearize(q_star, np.zeros(pitch.robot.nv), np.zeros(n_u))
    A_star = lin.A  # eq. (11)
    eta_star = np.array([phi_star, 0.0])
    f_star = lin.f_value - A_star @ eta_star
    eigval, left = np.linalg.eig(A_star.T)
    k = int(np.argmax(eigval.real))
    lambda_u = float(eigval[k].real)
    w = left[:, k].real
    w = w / w[1]
    return TerminalPitch(
        phi_star=phi_star,
        A_star=A_star,
        lambda_u=lambda_u,
        w=w,
        eta_star=eta_star,
        f_u=float(w @ f_star),
    )


def terminal_pitch_closed_form(
    pitch: PitchDynamics, phi_star: float, A_star: np.ndarray, f_value: np.ndarray, q_star: np.ndarray
) -> TerminalPitch:
    """Eqs. (10)-(12) from A*_η and f_η(x*, 0) already evaluated.

    A*_η = [[0, 1], [α, β]] (the first row of f_η is v_φ), so λ_u* = β/2 + √(β²/4 + α) and the
    left eigenvector with w[1] = 1 is w = (λ_u* − β, 1): the same T* row as :func:`terminal_pitch`.
    Falls back on :func:`terminal_pitch` if A*_η has no real positive eigenvalue.
    """
    alpha, beta = float(A_star[1, 0]), float(A_star[1, 1])
    disc = 0.25 * beta * beta + alpha
    if disc <= 0.0 or A_star[0, 0] != 0.0 or A_star[0, 1] != 1.0:
        return terminal_pitch(pitch, q_star)
    lambda_u = 0.5 * beta + float(np.sqrt(disc))
    w = np.array([lambda_u - beta, 1.0])
    eta_star = np.array([phi_star, 0.0])
    f_star = f_value - A_star @ eta_star
    return TerminalPitch(
        phi_star=phi_star,
        A_star=A_star,
        lambda_u=lambda_u,
        w=w,
        eta_star=eta_star,
        f_u=float(w @ f_star),
    )


def stability_row(
    model: HorizonModel,
    eta0: np.ndarray,
    tail: TerminalPitch,
    z_affine: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, float]:
    """Eq. (13) as a_s·U = b_s over U = (u^k, ..., u^{k+N−1}) stacked.

    η^{k+N} = Φ_{N−1}⋯Φ_0 η^k + Σ_i Φ_{N−1}⋯Φ_{i+1} Γ_i (B_i u_i + f̄_i): the backward recursion
    pᵢ = pᵢ₊₁ Φᵢ of wᵀ gives each stage's row in O(N) (:func:`_stability_terms`).

    Only the second row of B_i is nonzero (u enters η̇ through v̇_φ), so row_i = (pᵢ₊₁Γᵢ)₁ B_i[1].
    With the coupled model (``model.C``), ``z_affine`` = (Z0, Z_u) of :class:`CouplingMap` gives the
    stage-middle z = Z0 + Z_u U, and the term C̄_i (z_m,i − z̄_m,i) adds (pᵢ₊₁Γᵢ)₁ C̄_i Z_u,i to the row.
    """
    N, _, n_u = model.B.shape
    rows = np.empty((N, n_u))
    pG = np.empty((N, 2))
    const = _stability_terms(
        model.Phi, model.Gamma, model.B, model.f_bar, float(tail.w[0]), float(tail.w[1]),
        float(eta0[0]), float(eta0[1]), rows, pG,
    )  # fmt: skip
    row = rows.reshape(-1)
    if model.C is not None:
        if z_affine is None:
            raise ValueError("the coupled pitch model needs z_affine = (Z0, Z_u)")
        Z0, Zu = z_affine
        g = pG[:, 1, None] * model.C  # (N, n_z): what a unit of z_m,i − z̄_m,i adds to η_u^{k+N}
        row = row + g.reshape(-1) @ Zu
        const += float(np.einsum("kj,kj->", g, Z0 - model.z_bar))
    return row, float(tail.eta_u_target - const)


@kernel("f8(f8[:, :, :], f8[:, :, :], f8[:, :, :], f8[:, :], f8, f8, f8, f8, f8[:, :], f8[:, :])")
def _stability_terms(Phi, Gamma, B, f_bar, w0, w1, eta0, eta1, row, pG):
    """Rows (pᵢ₊₁Γᵢ)₁ B_i[1] of eq. (13) into ``row`` and pᵢ₊₁Γᵢ into ``pG``; returns the constant.

    The constant is Σ_i pᵢ₊₁Γᵢ f̄_i + p₀ η^k, the backward recursion pᵢ = pᵢ₊₁ Φᵢ from p_N = wᵀ.
    """
    N, _, n_u = B.shape
    p0, p1 = w0, w1
    const = 0.0
    for i in range(N - 1, -1, -1):
        g0 = p0 * Gamma[i, 0, 0] + p1 * Gamma[i, 1, 0]
        g1 = p0 * Gamma[i, 0, 1] + p1 * Gamma[i, 1, 1]
        pG[i, 0] = g0
        pG[i, 1] = g1
        for j in range(n_u):
            row[i, j] = g0 * B[i, 0, j] + g1 * B[i, 1, j]
        const += g0 * f_bar[i, 0] + g1 * f_bar[i, 1]
        p0, p1 = p0 * Phi[i, 0, 0] + p1 * Phi[i, 1, 0], p0 * Phi[i, 0, 1] + p1 * Phi[i, 1, 1]
    return const + p0 * eta0 + p1 * eta1
