"""The QP of Sect. IV-D in a solver-neutral form: min ½ xᵀHx + gᵀx s.t. Gx ≤ h, Ax = b, lb ≤ x ≤ ub."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class QP:
    """One IS-MPC quadratic program over U = (u^k, ..., u^{k+N−1}).

    Attributes:
        H, g: Cost.
        G, h: Inequalities (torque limits, eq. 15), or None.
        A, b: Equalities (stability constraint, eq. 13), or None.
        lb, ub: Simple bounds, or None.
        G_times: x ↦ G x by the builder's block structure (the same numbers as ``G @ x``, fewer
            nonzeros read), or None; for the row checks of constraint generation.
    """

    H: np.ndarray
    g: np.ndarray
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    G_times: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False, compare=False)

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


@dataclass(frozen=True)
class SoftRows:
    """Soft rows C x − P s ≤ d with slacks s ≥ 0 appended after x, cost ρ₁ Σ s + ρ₂ ‖s‖².

    Attributes:
        C: Rows over the QP variables, shape (n_rows, n).
        P: Slack incidence, shape (n_rows, n_slack).
        d: Right-hand sides, shape (n_rows,).
        rho1: ρ₁, the exact-penalty weight.
        rho2: ρ₂, the quadratic weight.
    """

    C: np.ndarray
    P: np.ndarray
    d: np.ndarray
    rho1: float
    rho2: float

    @property
    def n_slack(self) -> int:
        """Number of slack variables."""
        return self.P.shape[1]


def with_soft_rows(qp: QP, C: np.ndarray, P: np.ndarray, d: np.ndarray, rho1: float, rho2: float) -> QP:
    """Appends slacks s ≥ 0 and the rows C U − P s ≤ d to a QP over U, with cost ρ₁ Σs + ρ₂ ‖s‖²."""
    n, ns = qp.H.shape[0], P.shape[1]
    if ns == 0:
        return qp
    H = np.zeros((n + ns, n + ns))
    H[:n, :n] = qp.H
    H[n:, n:] = 2.0 * rho2 * np.eye(ns)
    g = np.r_[qp.g, np.full(ns, rho1)]
    blocks = []
    rhs = []
    if qp.G is not None:
        blocks.append(np.hstack([qp.G, np.zeros((qp.G.shape[0], ns))]))
        rhs.append(qp.h)
    blocks.append(np.hstack([C, -P]))
    rhs.append(d)
    blocks.append(np.hstack([np.zeros((ns, n)), -np.eye(ns)]))
    rhs.append(np.zeros(ns))
    A = None if qp.A is None else np.hstack([qp.A, np.zeros((qp.A.shape[0], ns))])
    lb = None if qp.lb is None else np.r_[qp.lb, np.full(ns, -np.inf)]
    ub = None if qp.ub is None else np.r_[qp.ub, np.full(ns, np.inf)]
    return QP(H=H, g=g, G=np.vstack(blocks), h=np.concatenate(rhs), A=A, b=qp.b, lb=lb, ub=ub)


def solve_with_soft_rows(
    workspace: Any, qp: QP, soft: SoftRows | None, m_hard: int, warm_start: np.ndarray | None = None
) -> tuple[Any, QP]:
    """Solves min over (x, s ≥ 0) of a QP plus soft rows, usually without the slacks.

    ``qp`` holds the soft rows as hard rows (G's rows from ``m_hard`` on are soft.C): the slacks
    fixed at zero. If that QP is feasible and its multipliers λ of the soft rows satisfy
    Pᵀλ ≤ ρ₁, then (x*, 0) satisfies the KKT conditions of the soft QP (stationarity in s reads
    ρ₁ + 2ρ₂ s − Pᵀλ − μ = 0, so μ = ρ₁ − Pᵀλ ≥ 0 at s = 0), which is strictly convex: it is *the*
    solution. Otherwise (a limit binds harder than the penalty allows, or the hard QP is
    infeasible) the soft QP is solved as it is. Same solution; the common case has n_slack fewer
    variables and no active slack bounds.

    Args:
        workspace: A :class:`~wipmpc.solvers.registry.Workspace`.
        qp: The QP with the soft rows as hard rows.
        soft: The soft rows, or None (then ``qp`` is solved as it is).
        m_hard: Number of rows of ``qp.G`` before the soft rows.
        warm_start: Initial guess of x (without slacks).

    Returns:
        The backend's :class:`~wipmpc.solvers.registry.QPResult` over (x, s), and the QP solved last.
    """
    if soft is None or soft.n_slack == 0:
        return workspace.solve(qp, warm_start), qp
    ns = soft.n_slack
    hard = workspace.solve(qp, warm_start)
    if hard.ok and hard.z is not None:
        lam = np.maximum(hard.z[m_hard:], 0.0)
        active = np.flatnonzero(lam)  # usually none: then Pᵀλ = 0
        P_lam = soft.P[active].T @ lam[active] if active.size else np.zeros(ns)
        if np.all(P_lam <= soft.rho1):
            return type(hard)(np.concatenate([hard.x, np.zeros(ns)]), hard.status, z=None, y=hard.y), qp
    G = qp.G.toarray() if hasattr(qp.G, "toarray") else qp.G
    C = soft.C.toarray() if hasattr(soft.C, "toarray") else soft.C
    base = QP(
        H=qp.H,
        g=qp.g,
        G=None if m_hard == 0 else G[:m_hard],
        h=None if m_hard == 0 else qp.h[:m_hard],
        A=qp.A,
        b=qp.b,
        lb=qp.lb,
        ub=qp.ub,
    )
    full = with_soft_rows(base, C, soft.P, soft.d, soft.rho1, soft.rho2)
    warm = None if warm_start is None else np.r_[warm_start, np.zeros(ns)]
    return workspace.solve(full, warm), full
