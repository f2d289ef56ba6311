"""quadprog (Goldfarb-Idnani, the dual active-set family of the paper's MATLAB solver), called directly.

The Hessian is factorized by LAPACK (H = RᵀR, then R⁻¹) and handed over with ``factorized=True``,
so quadprog skips its own unblocked factorization; everything else is quadprog's algorithm.
Simple bounds become rows (quadprog has none of its own).
"""

from __future__ import annotations

import numpy as np
import quadprog
from scipy.linalg import lapack

from wipmpc.ismpc.qp import QP
from wipmpc.solvers.backend import Capabilities, QPBackend, QPResult
from wipmpc.solvers.registry import dense, register_workspace


@register_workspace("quadprog")
class QuadprogWorkspace(QPBackend):
    """quadprog with a LAPACK factorization of H; keeps the constraint buffer between solves."""

    name = "quadprog"
    capabilities = Capabilities()  # dense; bounds become rows; Goldfarb-Idnani starts unconstrained

    def __init__(self) -> None:
        self._buffers: dict[tuple[int, int], np.ndarray] = {}

    def _constraints(self, qp: QP, n: int) -> tuple[np.ndarray, np.ndarray, int, int]:
        """quadprog's C x ≥ b as the rows [A; −G; bounds] of one C-contiguous buffer, and b."""
        me = 0 if qp.A is None else qp.A.shape[0]
        mg = 0 if qp.G is None else qp.G.shape[0]
        bound_rows, bound_rhs = [], []
        eye = None
        for bound, sign in ((qp.lb, 1.0), (qp.ub, -1.0)):
            if bound is None:
                continue
            finite = np.isfinite(bound)
            if np.any(finite):
                eye = np.eye(n) if eye is None else eye
                bound_rows.append(sign * eye[finite])
                bound_rhs.append(sign * np.asarray(bound, dtype=float)[finite])
        mb = sum(r.shape[0] for r in bound_rows)
        m = me + mg + mb
        C = self._buffers.get((m, n))
        if C is None:
            C = self._buffers[(m, n)] = np.empty((m, n))
        rhs = []
        if me:
            C[:me] = qp.A
            rhs.append(np.asarray(qp.b, dtype=float))
        if mg:
            np.negative(qp.G, out=C[me : me + mg])  # −G x ≥ −h
            rhs.append(-np.asarray(qp.h, dtype=float))
        if mb:
            C[me + mg :] = np.vstack(bound_rows)
            rhs.extend(bound_rhs)
        b = np.concatenate(rhs) if rhs else np.zeros(0)
        return C, b, me, mg

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` (dense); the warm start is ignored (Goldfarb-Idnani starts unconstrained)."""
        H = dense(qp.H)
        n = H.shape[0]
        qp = QP(H, qp.g, dense(qp.G), qp.h, dense(qp.A), qp.b, qp.lb, qp.ub)
        R, info = lapack.dpotrf(H, lower=0, clean=1)
        if info != 0:
            return QPResult(None, "H is not positive definite")
        R_inv, info = lapack.dtrtri(R, lower=0)
        if info != 0:
            return QPResult(None, "singular Cholesky factor")
        C, b, me, mg = self._constraints(qp, n)
        try:
            # C.T of a C-contiguous buffer is the Fortran-ordered (n, m) array quadprog wants
            x, _, _, _, lagrangian, _ = quadprog.solve_qp(R_inv, -np.asarray(qp.g, dtype=float), C.T, b, me, True)
        except ValueError as e:  # "constraints are inconsistent, no solution"
            return QPResult(None, f"infeasible ({e})")
        return QPResult(np.asarray(x), "solved", z=np.asarray(lagrangian[me : me + mg]), y=np.asarray(lagrangian[:me]))
