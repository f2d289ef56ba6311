"""Constraint generation around any dense workspace: rows are handed to the solver lazily.

The MPC QP has hundreds of inequality rows (torque limits (15), state limits) of which a handful
are active. The wrapper first solves with the equalities, the bounds and the rows that were
active at the previous solve, then checks every row at the candidate and adds the violated ones,
until none is. The last candidate is the exact optimum of a relaxation that satisfies every row,
so it is the optimum of the full QP (convexity); rows left out have zero multipliers. Rows only
ever get added, so it terminates; a failure of a reduced QP falls back on the full one.

A reduced QP with no inequality at all (no row, no finite bound) is a linear KKT system; it is
solved directly by a Cholesky factorization H = RᵀR (LAPACK) instead of the backend. When rows
enter, the backend solves the reduced QP's *dual*, a QP over the multipliers of the few generated
rows (see :func:`dual_of_reduced`), with the same factor: no factorization of H by the backend.
If the dual is ill-posed (dependent rows) or its answer fails the primal check, the backend gets the
reduced QP itself. :attr:`LazyRowsWorkspace.backend_calls` counts the backend's calls.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse
from scipy.linalg import lapack

from wipmpc.ismpc.qp import QP
from wipmpc.jit import kernel
from wipmpc.solvers.backend import QPBackend, QPResult
from wipmpc.solvers.registry import dense

_FEASIBILITY_TOL = 1e-9
#: The dual route is taken up to max(this, n / 4) generated rows; beyond, the dual QP (dense,
#: m × m) costs more than the reduced primal one.
_DUAL_MIN_ROWS = 8
#: Default of :attr:`LazyRowsWorkspace.max_rounds`.
DEFAULT_MAX_ROUNDS = 8


class LazyRowsWorkspace(QPBackend):
    """Wraps a dense :class:`QPBackend`; same answers (to solver tolerance), fewer rows per solve.

    G may be a scipy.sparse matrix (the rows are checked sparse, handed over dense).

    Args:
        inner: The workspace that solves the reduced QPs.
    """

    def __init__(self, inner: QPBackend) -> None:
        self.inner = inner
        self.name = inner.name
        self.capabilities = inner.capabilities
        self._active: dict[tuple[int, int], np.ndarray] = {}
        self.rounds = 0  # reduced QPs solved in the last call
        self.backend_calls = 0  # calls of the inner backend since construction
        self.solves = 0  # calls of solve() since construction
        self._factor: tuple[np.ndarray | None] | None = None
        #: Rounds after which a call that still finds violated rows hands the whole QP to the solver
        #: once: a deterministic bound on the work of one call (the solver's own iteration limit
        #: bounds that last solve). Rows only get added, so a QP with r active rows needs at most
        #: r + 1 rounds; a plan with many active torque rows (joint friction) needs more than 8.
        self.max_rounds = DEFAULT_MAX_ROUNDS
        #: CPU time (``time.thread_time``) after which no further round is started (None: none);
        #: a call stopped by it returns "over budget". Set per step by a controller with a hard
        #: budget (real-time use: the result then depends on the machine's speed).
        self.deadline_cpu_s: float | None = None

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` by constraint generation over the rows of G."""
        self.solves += 1
        self._factor = None  # H = RᵀR, computed once per call and shared by the rounds
        if qp.G is None or qp.G.shape[0] == 0:
            self.rounds = 1
            return self._solve_reduced(qp, warm_start)
        m = qp.G.shape[0]
        key = qp.G.shape
        rows = self._active.get(key, np.zeros(0, dtype=int))
        h = np.ascontiguousarray(qp.h, dtype=float)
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
                return self._solve_whole(qp, key, warm_start)  # let the solver see everything
            Gx = qp.G @ result.x if qp.G_times is None else qp.G_times(result.x)
            violated = _violated(np.ascontiguousarray(Gx, dtype=float), h, _FEASIBILITY_TOL)
            if violated.size == 0:  # the common case: the candidate satisfies every row
                break
            new = np.setdiff1d(violated, rows, assume_unique=True)
            if new.size == 0:  # feasible, or violating only rows the solver saw (its tolerance)
                break
            if self.deadline_cpu_s is not None and time.thread_time() > self.deadline_cpu_s:
                return QPResult(None, "over budget")
            if self.rounds >= self.max_rounds:  # many rows active: the solver sees them all at once
                return self._solve_whole(qp, key, warm_start)
            rows = np.union1d(rows, new)
        z = np.zeros(m)
        if result.z is not None:
            z[rows] = result.z
            self._active[key] = rows[result.z > 0.0]
        else:
            self._active[key] = rows
        return QPResult(result.x, result.status, z=z, y=result.y)

    def _cholesky(self, H: np.ndarray) -> np.ndarray | None:
        """L with H = LLᵀ (L = Rᵀ of H = RᵀR), once per :meth:`solve`; None if H is not positive definite.

        LAPACK's lower variant is the faster one here (≈ 65 µs instead of ≈ 95 µs at n = 150, one
        OpenBLAS thread); H.T is H's F-ordered view, whose lower triangle is H's upper one, which
        the upper variant read. The strict upper triangle of L is left as LAPACK leaves it: the
        triangular solves do not read it.
        """
        if self._factor is None:
            L, info = lapack.dpotrf(H.T, lower=1, clean=0)
            self._factor = (L if info == 0 else None,)
        return self._factor[0]

    def _solve_whole(self, qp: QP, key: tuple[int, int], warm_start: np.ndarray | None) -> QPResult:
        """The whole QP (every row, dense) handed to the inner solver once; forgets the active set."""
        self._active.pop(key, None)
        self.rounds += 1
        full = qp if not scipy.sparse.issparse(qp.G) else QP(qp.H, qp.g, dense(qp.G), qp.h, qp.A, qp.b, qp.lb, qp.ub)
        self.backend_calls += 1
        return self.inner.solve(full, warm_start)

    def _solve_reduced(self, qp: QP, warm_start: np.ndarray | None) -> QPResult:
        """A reduced QP: the KKT system, its dual through the backend, or the backend on it."""
        no_rows = qp.G is None or qp.G.shape[0] == 0
        no_bounds = (qp.lb is None or not np.isfinite(qp.lb).any()) and (qp.ub is None or not np.isfinite(qp.ub).any())
        R = self._cholesky(dense(qp.H)) if no_bounds else None
        if R is not None:
            if no_rows:
                result = equality_constrained_minimizer(qp, R, lower=True)
                if result.ok:
                    return result
            elif qp.G.shape[0] <= max(_DUAL_MIN_ROWS, qp.H.shape[0] // 4):  # few rows: the dual is small
                self.backend_calls += 1
                result = dual_of_reduced(qp, R, self.inner, lower=True)
                if result.ok:
                    return result
        self.backend_calls += 1
        return self.inner.solve(qp, warm_start)


def dual_of_reduced(qp: QP, R: np.ndarray, inner: QPBackend, lower: bool = False) -> QPResult:
    """min ½ xᵀHx + gᵀx s.t. A x = b, G x ≤ h (a few rows, no bounds) through its dual.

    With H = RᵀR, C = [A; G], d = [b; h], Y = R⁻ᵀCᵀ and ĝ = R⁻ᵀg, the minimizer for multipliers λ
    is x(λ) = −R⁻¹(ĝ + Yλ), and λ solves the dual QP min ½ λᵀ(YᵀY)λ + (Yᵀĝ + d)ᵀλ with
    λ ≥ 0 on the rows of G (free on those of A). Strong duality holds (convex QP); the answer is
    checked on the primal side (feasibility and complementarity at the backend's tolerance) and
    refused otherwise, as it is when YᵀY is singular (dependent rows: the dual is not unique).
    ``lower``: R is given as L = Rᵀ (H = LLᵀ, LAPACK's lower factor).
    """
    me = 0 if qp.A is None else qp.A.shape[0]
    G = dense(qp.G)
    C = G if me == 0 else np.vstack([dense(qp.A), G])
    d = np.asarray(qp.h, dtype=float) if me == 0 else np.r_[qp.b, qp.h]
    Y = _solve_rt(R, np.ascontiguousarray(C.T), lower)
    g_hat = _solve_rt(R, np.asarray(qp.g, dtype=float), lower)
    S = Y.T @ Y
    diag = np.diag(S)
    if not np.all(np.isfinite(S)) or np.any(diag <= 0.0):  # non-finite data: a diverged model, no dual
        return QPResult(None, "dual not positive definite")
    scale = 1.0 / np.sqrt(diag)  # rows of C normalized: the conditioning that measures dependence
    S_n = scale[:, None] * S * scale[None, :]
    L, info = lapack.dpotrf(S_n, lower=0, clean=1)
    if info != 0:
        return QPResult(None, "dual not positive definite")
    rcond, info = lapack.dpocon(L, float(np.abs(S_n).sum(axis=0).max()))  # LAPACK's 1-norm estimate
    if info != 0 or rcond < 1e-10:
        return QPResult(None, "dual not positive definite")
    m = C.shape[0]
    lb = np.r_[np.full(me, -np.inf), np.zeros(m - me)]
    dual = inner.solve(QP(H=S, g=Y.T @ g_hat + d, lb=lb, ub=np.full(m, np.inf)))
    if not dual.ok:
        return QPResult(None, f"dual: {dual.status}")
    lam = dual.x.copy()
    lam[me:] = np.maximum(lam[me:], 0.0)
    x = -_solve_r(R, g_hat + Y @ lam, lower)
    residual = G @ x - qp.h
    scale = np.maximum(1.0, np.abs(qp.h))  # of the right-hand sides, for the tolerances
    if np.any(residual > 1e-7 * scale) or np.any(np.abs(lam[me:] * residual) > 1e-7 * scale * (1 + lam[me:])):
        return QPResult(None, "dual answer fails the primal check")
    if me and np.any(np.abs(dense(qp.A) @ x - qp.b) > 1e-7 * np.maximum(1.0, np.abs(qp.b))):
        return QPResult(None, "dual answer fails the equality check")
    return QPResult(x, "solved", z=lam[me:], y=lam[:me])


def equality_constrained_minimizer(qp: QP, R: np.ndarray | None = None, lower: bool = False) -> QPResult:
    """min ½ xᵀHx + gᵀx s.t. A x = b by the KKT conditions: H x + g + Aᵀy = 0, A x = b.

    With H = RᵀR (R may be given; ``lower``: as L = Rᵀ): x = −H⁻¹(g + Aᵀy),
    y = −(A H⁻¹ Aᵀ)⁻¹ (b + A H⁻¹ g).
    """
    if R is None:
        R, info = lapack.dpotrf(dense(qp.H), lower=0, clean=1)
        lower = False
        if info != 0:
            return QPResult(None, "H is not positive definite")
    x0 = _cho_solve(R, -np.asarray(qp.g, dtype=float), lower)
    if qp.A is None or qp.A.shape[0] == 0:
        return QPResult(x0, "solved", z=np.zeros(0), y=np.zeros(0))
    A = np.asarray(qp.A, dtype=float)
    if A.shape[0] == 1:  # one equality (the stability row (13)): S is a number
        HiA = _cho_solve(R, A[0], lower)
        s = float(A[0] @ HiA)
        if not s > 0.0:  # H⁻¹ is positive definite: only a zero (or non-finite) row gets here
            return QPResult(None, "dependent equality rows")
        y = (A @ x0 - qp.b) / s
        return QPResult(x0 - HiA * y[0], "solved", z=np.zeros(0), y=y)
    HiAT = lapack.dpotrs(R, np.ascontiguousarray(A.T), lower=int(lower))[0]
    S = A @ HiAT
    try:
        y = np.linalg.solve(S, A @ x0 - qp.b)
    except np.linalg.LinAlgError:
        return QPResult(None, "dependent equality rows")
    return QPResult(x0 - HiAT @ y, "solved", z=np.zeros(0), y=y)


def _solve_rt(R: np.ndarray, v: np.ndarray, lower: bool) -> np.ndarray:
    """R⁻ᵀ v for H = RᵀR, R given as the upper factor or (``lower``) as L = Rᵀ."""
    if lower:
        return lapack.dtrtrs(R, v, lower=1)[0]
    return lapack.dtrtrs(R, v, trans=1)[0]


def _solve_r(R: np.ndarray, v: np.ndarray, lower: bool) -> np.ndarray:
    """R⁻¹ v, R as in :func:`_solve_rt`."""
    if lower:
        return lapack.dtrtrs(R, v, lower=1, trans=1)[0]
    return lapack.dtrtrs(R, v)[0]


def _cho_solve(R: np.ndarray, v: np.ndarray, lower: bool = False) -> np.ndarray:
    """H⁻¹ v for H = RᵀR: two triangular solves (cheaper than LAPACK's dpotrs for one vector)."""
    return _solve_r(R, _solve_rt(R, v, lower), lower)


@kernel("i8[:](f8[:], f8[:], f8)")
def _violated(Gx, h, tol):
    """The rows i with (G x)_i − h_i > tol · max(1, |h_i|), in increasing order."""
    count = 0
    for i in range(h.size):
        if Gx[i] - h[i] > tol * max(1.0, abs(h[i])):
            count += 1
    out = np.empty(count, dtype=np.int64)
    count = 0
    for i in range(h.size):
        if Gx[i] - h[i] > tol * max(1.0, abs(h[i])):
            out[count] = i
            count += 1
    return out
