"""The QP of Sect. IV-D in a solver-neutral form: min ½ xᵀHx + gᵀx s.t. Gx ≤ h, Ax = b, lb ≤ x ≤ ub."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class QP:
    """One IS-MPC quadratic program over U = (u^k, ..., u^{k+N−1}).

    Attributes:
        H, g: Cost.
        G, h: Inequalities (torque limits, eq. 15), or None.
        A, b: Equalities (stability constraint, eq. 13), or None.
        lb, ub: Simple bounds, or None.
    """

    H: np.ndarray
    g: np.ndarray
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀHx + gᵀx."""
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def max_violation(self, x: np.ndarray) -> float:
        """Largest violation of any constraint at x (0 when feasible)."""
        worst = 0.0
        if self.G is not None:
            worst = max(worst, float(np.max(self.G @ x - self.h, initial=0.0)))
        if self.A is not None:
            worst = max(worst, float(np.max(np.abs(self.A @ x - self.b), initial=0.0)))
        if self.lb is not None:
            worst = max(worst, float(np.max(self.lb - x, initial=0.0)))
        if self.ub is not None:
            worst = max(worst, float(np.max(x - self.ub, initial=0.0)))
        return worst
