"""Constraint generation around any dense workspace: rows are handed to the solver lazily.

The MPC QP has hundreds of inequality rows (torque limits (15), state limits) of which a handful
are active. The wrapper first solves with the equalities, the bounds and the rows that were
active at the previous solve, then checks every row at the candidate and adds the violated ones,
until none is. The last candidate is the exact optimum of a relaxation that satisfies every row,
so it is the optimum of the full QP (convexity); rows left out have zero multipliers. Rows only
ever get added, so it terminates; a failure of a reduced QP falls back on the full one.

A reduced QP with no inequality at all (no row, no finite bound) is a linear KKT system; it is
solved directly by a Cholesky factorization (LAPACK) instead of the backend, and the backend is
called only when an inequality enters. :attr:`LazyRowsWorkspace.backend_calls` counts the calls.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.linalg import lapack

from wipmpc.ismpc.qp import QP
from wipmpc.solvers.registry import QPResult, Workspace

_FEASIBILITY_TOL = 1e-9


class LazyRowsWorkspace:
    """Wraps a dense :class:`Workspace`; same answers (to solver tolerance), fewer rows per solve.

    G may be a scipy.sparse matrix (the rows are checked sparse, handed over dense).

    Args:
        inner: The workspace that solves the reduced QPs.
    """

    def __init__(self, inner: Workspace) -> None:
        self.inner = inner
        self.name = inner.name
        self.prefers_bounds = inner.prefers_bounds
        self.sparse = inner.sparse
        self.uses_warm_start = getattr(inner, "uses_warm_start", True)
        self._active: dict[tuple[int, int], np.ndarray] = {}
        self.rounds = 0  # reduced QPs solved in the last call
        self.backend_calls = 0  # calls of the inner backend since construction
        self.solves = 0  # calls of solve() since construction

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` by constraint generation over the rows of G."""
        self.solves += 1
        if qp.G is None or qp.G.shape[0] == 0:
            self.rounds = 1
            return self._solve_reduced(qp, warm_start)
        m = qp.G.shape[0]
        key = qp.G.shape
        rows = self._active.get(key, np.zeros(0, dtype=int))
        tol = _FEASIBILITY_TOL * np.maximum(1.0, np.abs(qp.h))
        self.rounds = 0
        sparse = scipy.sparse.issparse(qp.G)
        n = qp.H.shape[0]
        while True:
            self.rounds += 1
            if rows.size == 0:
                G_sub = np.zeros((0, n))
            else:
                G_sub = qp.G[rows].toarray() if sparse else qp.G[rows]
            sub = QP(H=qp.H, g=qp.g, G=G_sub, h=qp.h[rows], A=qp.A, b=qp.b, lb=qp.lb, ub=qp.ub)
            result = self._solve_reduced(sub, warm_start)
            if not result.ok:
                if rows.size == m:
                    return result
                self._active.pop(key, None)
                self.rounds += 1
                full = qp if not sparse else QP(qp.H, qp.g, qp.G.toarray(), qp.h, qp.A, qp.b, qp.lb, qp.ub)
                self.backend_calls += 1
                return self.inner.solve(full, warm_start)  # let the solver see everything
            violated = np.flatnonzero(qp.G @ result.x - qp.h > tol)
            new = np.setdiff1d(violated, rows, assume_unique=True)
            if new.size == 0:  # feasible, or violating only rows the solver saw (its tolerance)
                break
            rows = np.union1d(rows, new)
        z = np.zeros(m)
        if result.z is not None:
            z[rows] = result.z
            self._active[key] = rows[result.z > 0.0]
        else:
            self._active[key] = rows
        return QPResult(result.x, result.status, z=z, y=result.y)

    def _solve_reduced(self, qp: QP, warm_start: np.ndarray | None) -> QPResult:
        """The backend, or the KKT system directly when the QP has equalities only."""
        no_rows = qp.G is None or qp.G.shape[0] == 0
        no_bounds = all(bound is None or not np.any(np.isfinite(bound)) for bound in (qp.lb, qp.ub))
        if no_rows and no_bounds:
            result = equality_constrained_minimizer(qp)
            if result.ok:
                return result
        self.backend_calls += 1
        return self.inner.solve(qp, warm_start)


def equality_constrained_minimizer(qp: QP) -> QPResult:
    """min ½ xᵀHx + gᵀx s.t. A x = b by the KKT conditions: H x + g + Aᵀy = 0, A x = b.

    With H = RᵀR: x = −H⁻¹(g + Aᵀy), y = −(A H⁻¹ Aᵀ)⁻¹ (b + A H⁻¹ g).
    """
    R, info = lapack.dpotrf(qp.H, lower=0, clean=0)
    if info != 0:
        return QPResult(None, "H is not positive definite")
    x0 = lapack.dpotrs(R, -np.asarray(qp.g, dtype=float), lower=0)[0]
    if qp.A is None or qp.A.shape[0] == 0:
        return QPResult(x0, "solved", z=np.zeros(0), y=np.zeros(0))
    A = np.asarray(qp.A, dtype=float)
    HiAT = lapack.dpotrs(R, np.ascontiguousarray(A.T), lower=0)[0]
    S = A @ HiAT
    try:
        y = np.linalg.solve(S, A @ x0 - qp.b)
    except np.linalg.LinAlgError:
        return QPResult(None, "dependent equality rows")
    return QPResult(x0 - HiAT @ y, "solved", z=np.zeros(0), y=y)
