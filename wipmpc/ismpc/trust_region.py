"""A trust region on the auxiliary trajectory (8): ρ ‖U − Ū‖²_{W_u} added to the QP cost.

IS-MPC linearizes each step along the previous prediction (eq. 8). When a plan moves far from
it, the next linearization differs and the plans can alternate between two linearizations from
one step to the next: a period-2 cycle of the fixed-point iteration "plan → linearize → plan",
seen as wheel torques that alternate every δ. Penalizing the distance of the inputs U from the
auxiliary inputs Ū (the shifted previous plan) is a Levenberg–Marquardt trust region: it keeps
the plan where its linearization holds and damps the cycle. Weighted by W_u, the term is ρ times
the input regularization L_u measured from Ū instead of from zero, so ρ is dimensionless.

A fixed ρ also slows the tracking of a moving reference (the plan is pulled to the old one), so
by default ρ adapts, as Levenberg–Marquardt damping does: it grows when successive corrections
U − Ū point in opposite directions (the cycle) and decays to zero while they agree.
See docs/LARGE_MOTIONS.md for the measurements.
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_TRUST_REGION = 8.0  # ρ_max
DEFAULT_ADAPTIVE = True
_REVERSAL_COSINE = -0.3  # successive corrections this opposed count as a cycle
_GROW, _DECAY = 4.0, 0.9  # LM-style factors
_FLOOR = 1e-3  # below ρ_max times this, ρ is zero
_FIRST = 0.25  # share of ρ_max at the first sign of a cycle


def add_trust_region(H: np.ndarray, g: np.ndarray, u_bar: np.ndarray | None, W_u: np.ndarray, rho: float) -> None:
    """Adds ρ ‖U − Ū‖²_{W_u} to the QP ½ Uᵀ H U + gᵀ U in place (H += ρ W, g −= ρ W Ū, W = diag W_u).

    Args:
        H: Hessian (N n_u, N n_u) over U = (u^k, ..., u^{k+N−1}).
        g: Gradient (N n_u,).
        u_bar: Ū, shape (N, n_u); None (no auxiliary inputs) adds nothing.
        W_u: Diagonal of W_u, shape (n_u,).
        rho: ρ ≥ 0 (0 adds nothing).
    """
    if rho <= 0 or u_bar is None:
        return
    w = rho * np.asarray(W_u, dtype=float)  # ρ W_u, the same on every stage
    diagonal = np.einsum("ii->i", H).reshape(-1, w.size)  # a view of H's diagonal, one row per stage
    diagonal += w
    g -= (np.asarray(u_bar, dtype=float).reshape(-1, w.size) * w).reshape(-1)


class TrustRegion:
    """The weight ρ of the step, fixed or adapted from one step to the next.

    Args:
        rho_max: ρ of the fixed mode, the largest ρ of the adaptive one (0: no trust region).
        adaptive: Whether ρ adapts (see the module docstring).
        W_u: Diagonal of W_u (the metric of the corrections).
    """

    def __init__(self, rho_max: float, adaptive: bool, W_u: np.ndarray) -> None:
        self.rho_max = float(rho_max)
        self.adaptive = bool(adaptive)
        self._sqrt_w = np.sqrt(np.asarray(W_u, dtype=float))
        self.reset()

    def reset(self) -> None:
        """Forgets the history (ρ = 0 in the adaptive mode)."""
        self._rho = 0.0 if self.adaptive else self.rho_max
        self._previous: np.ndarray | None = None

    def state(self) -> tuple[float, np.ndarray | None]:
        """What the next step needs (see :meth:`load`)."""
        return self._rho, self._previous

    def load(self, state: tuple[float, np.ndarray | None] | None) -> None:
        """Sets the state saved by :meth:`state` (None: :meth:`reset`)."""
        if state is None:
            self.reset()
        else:
            self._rho, self._previous = state

    @property
    def rho(self) -> float:
        """ρ for the next QP."""
        return self._rho

    def update(self, U: np.ndarray, u_bar: np.ndarray | None) -> None:
        """Records the step's correction U − Ū and adapts ρ for the next step.

        Ū^{k+1}_i = U^k_{i+1}, so correction k at stage i and correction k−1 at stage i + 1
        concern the same instant: their cosine tells whether the plans cycle.
        """
        if not self.adaptive or self.rho_max <= 0:
            return
        if u_bar is None:
            self._previous = None
            return
        corr = (np.asarray(U, dtype=float) - u_bar) * self._sqrt_w
        prev, self._previous = self._previous, corr
        if prev is None or prev.shape != corr.shape:
            return
        a, b = corr[:-1].reshape(-1), prev[1:].reshape(-1)
        denom = math.sqrt(a @ a) * math.sqrt(b @ b)  # np.linalg.norm's own formula, without its checks
        cosine = float(a @ b / denom) if denom > 0 else 0.0
        if cosine < _REVERSAL_COSINE:
            self._rho = min(self.rho_max, max(self._rho * _GROW, _FIRST * self.rho_max))
        else:
            self._rho *= _DECAY
            if self._rho < _FLOOR * self.rho_max:
                self._rho = 0.0
