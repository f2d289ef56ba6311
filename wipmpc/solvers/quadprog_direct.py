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
from wipmpc.solvers.registry import QPResult, register_workspace


class QuadprogWorkspace:
    """quadprog with a LAPACK factorization of H; no state is kept between solves."""

    name = "quadprog"
    prefers_bounds = False
    sparse = False

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` (dense); the warm start is ignored (Goldfarb-Idnani starts unconstrained)."""
        H = np.asarray(qp.H, dtype=float)
        n = H.shape[0]
        R, info = lapack.dpotrf(H, lower=0, clean=1)
        if info != 0:
            return QPResult(None, "H is not positive definite")
        R_inv, info = lapack.dtrtri(R, lower=0)
        if info != 0:
            return QPResult(None, "singular Cholesky factor")
        blocks, rhs = [], []
        meq = 0
        if qp.A is not None and qp.A.shape[0]:
            blocks.append(np.asarray(qp.A, dtype=float))
            rhs.append(np.asarray(qp.b, dtype=float))
            meq = qp.A.shape[0]
        m_G = 0
        if qp.G is not None and qp.G.shape[0]:
            blocks.append(-np.asarray(qp.G, dtype=float))  # C x ≥ b form: −G x ≥ −h
            rhs.append(-np.asarray(qp.h, dtype=float))
            m_G = qp.G.shape[0]
        eye = np.eye(n)
        for bound, sign in ((qp.lb, 1.0), (qp.ub, -1.0)):
            if bound is None:
                continue
            finite = np.isfinite(bound)
            if np.any(finite):
                blocks.append(sign * eye[finite])
                rhs.append(sign * np.asarray(bound, dtype=float)[finite])
        if blocks:
            C = np.vstack(blocks)  # C-contiguous, so C.T is the Fortran array quadprog wants
            b = np.concatenate(rhs)
        else:
            C, b = np.zeros((0, n)), np.zeros(0)
        try:
            x, _, _, _, lagrangian, _ = quadprog.solve_qp(R_inv, -np.asarray(qp.g, dtype=float), C.T, b, meq, True)
        except ValueError as e:  # "constraints are inconsistent, no solution"
            return QPResult(None, f"infeasible ({e})")
        return QPResult(
            np.asarray(x),
            "solved",
            z=np.asarray(lagrangian[meq : meq + m_G]),
            y=np.asarray(lagrangian[:meq]),
        )


register_workspace("quadprog", QuadprogWorkspace)
