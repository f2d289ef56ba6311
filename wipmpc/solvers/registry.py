"""Registry of QP backends. The default route is qpsolvers; fast direct backends register here too.

A backend is a function ``(qp: QP, warm_start: np.ndarray | None) -> QPResult``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wipmpc.errors import UnknownNameError
from wipmpc.ismpc.qp import QP


@dataclass(frozen=True)
class QPResult:
    """A backend's answer.

    Attributes:
        x: The solution, or None when the solver failed or found the QP infeasible.
        status: A short word from the backend ("solved", "infeasible", ...).
    """

    x: np.ndarray | None
    status: str

    @property
    def ok(self) -> bool:
        """True when a finite solution came back."""
        return self.x is not None and bool(np.all(np.isfinite(self.x)))


Backend = Callable[[QP, "np.ndarray | None"], QPResult]
_DIRECT: dict[str, Backend] = {}


def register_backend(name: str, backend: Backend) -> None:
    """Adds a direct backend (used before the qpsolvers route of the same name)."""
    _DIRECT[name] = backend


def available_solvers() -> list[str]:
    """Names accepted by :func:`solve_qp`: installed qpsolvers backends and the direct ones."""
    import qpsolvers

    return sorted(set(qpsolvers.available_solvers) | set(_DIRECT))


def check_solver(name: str, where: str = "") -> str:
    """Returns the name if installed, else raises with the installed ones listed."""
    valid = available_solvers()
    if name not in valid:
        raise UnknownNameError("QP solver", name, valid, where)
    return name


def _qpsolvers_backend(name: str) -> Backend:
    import qpsolvers

    def solve(qp: QP, warm_start: np.ndarray | None) -> QPResult:
        problem = qpsolvers.Problem(qp.H, qp.g, qp.G, qp.h, qp.A, qp.b, qp.lb, qp.ub)
        kwargs = {}
        if name == "osqp":  # OSQP's default tolerances return first inputs off by O(1)
            kwargs = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "polish": True}
        elif name == "proxqp":  # its default eps_abs (1e-5) leaves visible constraint violations
            kwargs = {"eps_abs": 1e-9, "eps_rel": 0.0}
        try:
            sol = qpsolvers.solve_problem(problem, solver=name, initvals=warm_start, **kwargs)
        except Exception as e:  # a backend's own exception on a degenerate problem
            return QPResult(None, f"error: {type(e).__name__}")
        if not sol.found or sol.x is None:
            return QPResult(None, "infeasible or failed")
        return QPResult(np.asarray(sol.x, dtype=float), "solved")

    return solve


def solve_qp(qp: QP, name: str, warm_start: np.ndarray | None = None) -> QPResult:
    """Solves a QP with the named backend; never raises on a numerical failure."""
    backend = _DIRECT.get(name) or _qpsolvers_backend(name)
    return backend(qp, warm_start)
