"""PIQP (proximal interior point) through its own sparse API, with the multistage KKT backend.

For the non-condensed QP (:mod:`wipmpc.ismpc.sparse`) the variables come stage by stage and PIQP's
``sparse_multistage`` KKT solver detects the block structure, so a solve grows linearly with the
horizon. The solver object is set up once per QP shape and then only updated; PIQP reads the
upper triangle of P, which is extracted with a pattern computed once.
"""

from __future__ import annotations

import numpy as np
import piqp
import scipy.sparse

from wipmpc.ismpc.qp import QP
from wipmpc.solvers.backend import Capabilities, QPBackend, QPResult
from wipmpc.solvers.registry import register_workspace


class _UpperTriangle:
    """The upper triangle of a CSC matrix whose pattern does not change: a mask on ``data``."""

    def __init__(self, H: scipy.sparse.csc_matrix, indices_ref: np.ndarray) -> None:
        self.indices_ref = indices_ref  # the caller's pattern (same object while the pattern is kept)
        rows = H.indices
        cols = np.repeat(np.arange(H.shape[1]), np.diff(H.indptr))
        self.mask = rows <= cols
        upper = scipy.sparse.csc_matrix(
            (
                H.data[self.mask],
                rows[self.mask],
                np.r_[0, np.cumsum(np.bincount(cols[self.mask], minlength=H.shape[1]))],
            ),
            shape=H.shape,
        )
        self.matrix = upper

    def update(self, H: scipy.sparse.csc_matrix) -> scipy.sparse.csc_matrix:
        self.matrix.data[:] = H.data[self.mask]
        return self.matrix


@register_workspace("piqp")
class PiqpSparseWorkspace(QPBackend):
    """One ``piqp.SparseSolver`` per QP shape; ``update`` keeps its symbolic factorization.

    Args:
        kkt_solver: PIQP's KKT backend ("sparse_multistage" exploits the stage structure).
        preconditioner_iter: Ruiz equilibration passes (PIQP's default is 10).
    """

    name = "piqp"
    capabilities = Capabilities(sparse=True, native_bounds=True)

    def __init__(self, kkt_solver: str = "sparse_multistage", preconditioner_iter: int = 0) -> None:
        self.kkt_solver = kkt_solver
        self.preconditioner_iter = preconditioner_iter
        self.iteration_limit: int | None = None  # PIQP's max_iter (None: its default)
        self._solvers: dict[tuple, tuple[piqp.SparseSolver, _UpperTriangle]] = {}

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` (H, A, G sparse or dense; dense ones are converted)."""
        H = scipy.sparse.csc_matrix(qp.H)
        n = H.shape[0]
        A = None if qp.A is None else scipy.sparse.csc_matrix(qp.A)
        G = None if qp.G is None else scipy.sparse.csc_matrix(qp.G)
        key = (
            n,
            H.nnz,
            0 if A is None else A.nnz,
            0 if G is None else G.nnz,
            0 if A is None else A.shape[0],
            0 if G is None else G.shape[0],
        )
        entry = self._solvers.get(key)
        lb = None if qp.lb is None else np.asarray(qp.lb, dtype=float)
        ub = None if qp.ub is None else np.asarray(qp.ub, dtype=float)
        g = np.asarray(qp.g, dtype=float)
        b = None if qp.b is None else np.asarray(qp.b, dtype=float)
        h = None if qp.h is None else np.asarray(qp.h, dtype=float)
        try:
            if entry is None or entry[1].indices_ref is not getattr(qp.H, "indices", None):
                solver = piqp.SparseSolver()
                solver.settings.kkt_solver = getattr(piqp.KKTSolver, self.kkt_solver)
                # Measured on the IS-MPC QPs (N = 25..100): without Ruiz scaling PIQP needs 8-10
                # interior-point iterations instead of 10-13, for the same solution (1e-10).
                solver.settings.preconditioner_iter = self.preconditioner_iter
                if self.iteration_limit is not None:
                    solver.settings.max_iter = int(self.iteration_limit)
                upper = _UpperTriangle(H, getattr(qp.H, "indices", None))
                solver.setup(upper.matrix, g, A, b, G, None, h, lb, ub)
                self._solvers[key] = (solver, upper)
            else:
                solver, upper = entry
                solver.update(P=upper.update(H), c=g, A=A, b=b, G=G, h_u=h, x_l=lb, x_u=ub)
            status = solver.solve()
        except Exception as e:  # the backend's own error on a degenerate problem
            self._solvers.pop(key, None)
            return QPResult(None, f"error: {type(e).__name__}")
        if status != piqp.PIQP_SOLVED:
            return QPResult(None, str(status))
        r = solver.result
        z_box = None
        if lb is not None or ub is not None:
            z_box = np.asarray(r.z_bu) - np.asarray(r.z_bl)
        return QPResult(
            np.array(r.x),
            "solved",
            z=None if G is None else np.array(r.z_u),
            y=np.array(r.y),
            z_box=z_box,
        )
