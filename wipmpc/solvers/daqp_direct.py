"""DAQP (dual active-set, exact), called through its own Python API with a reusable workspace.

``daqp.Model`` keeps its memory across solves; when the QP keeps its shape, ``update`` reuses the
working set of the previous solve as the warm start (MPC problems change little between steps).
Simple bounds are native (cheaper than rows), so the condensed QP is handed over in w-variables.
"""

from __future__ import annotations

import daqp
import numpy as np

from wipmpc.ismpc.qp import QP
from wipmpc.solvers.backend import Capabilities, QPBackend, QPResult
from wipmpc.solvers.registry import dense, register_workspace

_INF = 1e30  # DAQP's infinity
_EQUALITY = 5


@register_workspace("daqp")
class DaqpWorkspace(QPBackend):
    """One ``daqp.Model`` per QP shape (hard and soft variants of the same controller QP alternate)."""

    name = "daqp"
    # the working set of the previous solve is its warm start, not a primal guess
    capabilities = Capabilities(native_bounds=True)

    def __init__(self) -> None:
        self._models: dict[tuple[int, int, int], daqp.Model] = {}
        self.iteration_limit: int | None = None  # DAQP's iter_limit (None: its default)

    def __getstate__(self) -> dict:
        """A copy (``copy.deepcopy``, pickle) without the compiled ``daqp.Model``s: it sets them up again.

        Their working sets are only warm starts: the copy's solutions are the same to DAQP's rounding.
        """
        return {**self.__dict__, "_models": {}}

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp`` (dense)."""
        H = dense(qp.H)
        n = H.shape[0]
        qp = QP(H, qp.g, dense(qp.G), qp.h, dense(qp.A), qp.b, qp.lb, qp.ub)
        lb = np.full(n, -_INF) if qp.lb is None else np.where(np.isfinite(qp.lb), qp.lb, -_INF)
        ub = np.full(n, _INF) if qp.ub is None else np.where(np.isfinite(qp.ub), qp.ub, _INF)
        rows, upper, lower, sense = [], [ub], [lb], [np.zeros(n, dtype=np.int32)]
        me = 0 if qp.A is None else qp.A.shape[0]
        mg = 0 if qp.G is None else qp.G.shape[0]
        if me:
            rows.append(qp.A)
            upper.append(qp.b)
            lower.append(qp.b)
            sense.append(np.full(me, _EQUALITY, dtype=np.int32))
        if mg:
            rows.append(qp.G)
            upper.append(qp.h)
            lower.append(np.full(mg, -_INF))
            sense.append(np.zeros(mg, dtype=np.int32))
        A = np.vstack(rows) if rows else np.zeros((0, n))
        bu, bl, s = np.concatenate(upper), np.concatenate(lower), np.concatenate(sense)
        key = (n, me, mg)
        model = self._models.get(key)
        try:
            if model is None:
                model = daqp.Model()
                flag, _ = model.setup(H, np.asarray(qp.g, dtype=float), A, bu, bl, s)
                if flag < 0:
                    return QPResult(None, f"setup failed ({flag})")
                if self.iteration_limit is not None:
                    model.settings = {"iter_limit": int(self.iteration_limit)}
                self._models[key] = model
            else:
                # (daqp 0.11's update raises IndexError on an A without rows: leave it out then)
                model.update(H=H, f=np.asarray(qp.g, dtype=float), A=A if A.shape[0] else None, bupper=bu, blower=bl)
            x, _, exitflag, info = model.solve()
        except Exception as e:
            self._models.pop(key, None)
            return QPResult(None, f"error: {type(e).__name__}")
        if exitflag < 1:
            self._models.pop(key, None)  # start the next solve from a clean workspace
            return QPResult(None, f"exitflag {exitflag}")
        lam = np.asarray(info["lam"], dtype=float)
        return QPResult(np.asarray(x, dtype=float), "solved", z=lam[n + me :].copy(), y=lam[n : n + me].copy())
