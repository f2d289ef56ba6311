"""Registry of QP backends. The default route is qpsolvers; fast direct backends register here too.

Two contracts:

* a *backend* is a function ``(qp: QP, warm_start: np.ndarray | None) -> QPResult``, stateless, the
  route of the reference controller path (:func:`solve_qp`);
* a *workspace* (:class:`Workspace`) is an object made once per controller by :func:`make_workspace`
  that may keep solver memory between the solves of a closed loop (factorizations, a DAQP model,
  a PIQP KKT structure). Direct workspaces live one file per solver in this package and register
  with :func:`register_workspace` from a guarded import; every other installed qpsolvers backend
  gets a stateless workspace over qpsolvers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from wipmpc.errors import UnknownNameError
from wipmpc.ismpc.qp import QP


@dataclass(frozen=True)
class QPResult:
    """A backend's answer.

    Attributes:
        x: The solution, or None when the solver failed or found the QP infeasible.
        status: A short word from the backend ("solved", "infeasible", ...).
        z: Multipliers of G x ≤ h (≥ 0), when the backend reports them.
        y: Multipliers of A x = b, when the backend reports them.
        z_box: Multipliers of lb ≤ x ≤ ub (> 0 at an active upper bound, < 0 at a lower one).
    """

    x: np.ndarray | None
    status: str
    z: np.ndarray | None = None
    y: np.ndarray | None = None
    z_box: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        """True when a finite solution came back."""
        return self.x is not None and bool(np.all(np.isfinite(self.x)))


Backend = Callable[[QP, "np.ndarray | None"], QPResult]
_DIRECT: dict[str, Backend] = {}


class Workspace(Protocol):
    """A QP backend that may keep memory between solves.

    Attributes:
        name: The solver name.
        prefers_bounds: True when simple bounds are cheaper for it than general rows (so the
            condensed QP is better posed in the torque-like variables w, see :mod:`wipmpc.ismpc.condensed`).
        sparse: True when it takes scipy.sparse matrices (the non-condensed formulation).
        uses_warm_start: Whether an initial guess helps it (optional, True if absent).
        opaque: Whether it must see the reference path's QP whole (optional, False if absent).
    """

    name: str
    prefers_bounds: bool
    sparse: bool

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp``; never raises on a numerical failure (the result says so)."""
        ...


_WORKSPACES: dict[str, Callable[[], Workspace]] = {}


def dense(M: Any) -> np.ndarray | None:
    """A dense array of a matrix that may be scipy.sparse (None stays None)."""
    if M is None:
        return None
    return M.toarray() if hasattr(M, "toarray") else np.asarray(M, dtype=float)


def register_backend(name: str, backend: Backend) -> None:
    """Adds a direct backend (used before the qpsolvers route of the same name)."""
    _DIRECT[name] = backend


def register_workspace(name: str, factory: Callable[[], Workspace]) -> None:
    """Adds a direct workspace factory (used by :func:`make_workspace` before the qpsolvers route)."""
    _WORKSPACES[name] = factory


def available_solvers() -> list[str]:
    """Names accepted by :func:`solve_qp` and :func:`make_workspace`."""
    import qpsolvers

    return sorted(set(qpsolvers.available_solvers) | set(_DIRECT) | set(_WORKSPACES))


def check_solver(name: str, where: str = "") -> str:
    """Returns the name if installed, else raises with the installed ones listed."""
    valid = available_solvers()
    if name not in valid:
        raise UnknownNameError("QP solver", name, valid, where)
    return name


def _qpsolvers_kwargs(name: str) -> dict:
    if name == "osqp":  # OSQP's default tolerances return first inputs off by O(1)
        return {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "polish": True}
    if name == "proxqp":  # its default eps_abs (1e-5) leaves visible constraint violations
        return {"eps_abs": 1e-9, "eps_rel": 0.0}
    return {}


def _qpsolvers_solve(name: str, qp: QP, warm_start: np.ndarray | None) -> QPResult:
    import qpsolvers

    G, H, A = qp.G, qp.H, qp.A
    if name not in qpsolvers.sparse_solvers:
        G, H, A = dense(G), dense(H), dense(A)
    problem = qpsolvers.Problem(H, qp.g, G, qp.h, A, qp.b, qp.lb, qp.ub)
    try:
        sol = qpsolvers.solve_problem(problem, solver=name, initvals=warm_start, **_qpsolvers_kwargs(name))
    except Exception as e:  # a backend's own exception on a degenerate problem
        return QPResult(None, f"error: {type(e).__name__}")
    if not sol.found or sol.x is None:
        return QPResult(None, "infeasible or failed")
    z = None if sol.z is None else np.asarray(sol.z, dtype=float)
    y = None if sol.y is None else np.asarray(sol.y, dtype=float)
    z_box = None if sol.z_box is None else np.asarray(sol.z_box, dtype=float)
    return QPResult(np.asarray(sol.x, dtype=float), "solved", z=z, y=y, z_box=z_box)


def _qpsolvers_backend(name: str) -> Backend:
    def solve(qp: QP, warm_start: np.ndarray | None) -> QPResult:
        return _qpsolvers_solve(name, qp, warm_start)

    return solve


class QpsolversWorkspace:
    """Any installed qpsolvers backend behind the workspace contract (no memory kept).

    Args:
        name: A qpsolvers solver name.
    """

    prefers_bounds = False

    def __init__(self, name: str) -> None:
        import qpsolvers

        self.name = name
        self.sparse = name in qpsolvers.sparse_solvers

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves through ``qpsolvers.solve_problem``."""
        return _qpsolvers_solve(self.name, qp, warm_start)


def sparse_solvers() -> list[str]:
    """Installed solvers that take scipy.sparse matrices (for the sparse formulation)."""
    names = []
    for name in available_solvers():
        try:
            if make_workspace(name).sparse:
                names.append(name)
        except Exception:  # a backend that cannot even be made is not offered
            continue
    return names


class FunctionWorkspace:
    """A backend function registered with :func:`register_backend`, behind the workspace contract.

    Nothing is assumed about it (``opaque``): it is handed the QP of the reference path whole, over
    (U, slacks) with every row, once per step, as the reference path does.

    Args:
        name: Its registered name.
        backend: The function.
    """

    prefers_bounds = False
    sparse = False
    opaque = True

    def __init__(self, name: str, backend: Backend) -> None:
        self.name = name
        self._backend = backend

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Calls the function."""
        return self._backend(qp, warm_start)


def make_workspace(name: str, where: str = "") -> Workspace:
    """A workspace for the named solver: the direct one if registered, else the qpsolvers route."""
    check_solver(name, where)
    if name in _DIRECT:
        return FunctionWorkspace(name, _DIRECT[name])
    factory = _WORKSPACES.get(name)
    return factory() if factory is not None else QpsolversWorkspace(name)


def solve_qp(qp: QP, name: str, warm_start: np.ndarray | None = None) -> QPResult:
    """Solves a QP with the named backend; never raises on a numerical failure."""
    backend = _DIRECT.get(name) or _qpsolvers_backend(name)
    return backend(qp, warm_start)
