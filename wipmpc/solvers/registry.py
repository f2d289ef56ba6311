"""Registry of QP backends. The default route is qpsolvers; fast direct backends register here too.

Two contracts:

* a *backend function* ``(qp: QP, warm_start: np.ndarray | None) -> QPResult``, stateless, the
  route of the reference controller path (:func:`solve_qp`), registered with :func:`register_backend`;
* a *workspace*, a :class:`~wipmpc.solvers.backend.QPBackend` with explicit
  :class:`~wipmpc.solvers.backend.Capabilities`, made once per controller by :func:`make_workspace`,
  that may keep solver memory between the solves of a closed loop (factorizations, a DAQP model,
  a PIQP KKT structure). Direct workspaces live one file per solver in this package and register
  with :func:`register_workspace` from a guarded import; every other installed qpsolvers backend
  gets a stateless workspace over qpsolvers.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, overload

import numpy as np

from wipmpc.errors import UnknownNameError
from wipmpc.ismpc.qp import QP
from wipmpc.registry import Registry
from wipmpc.solvers.backend import Capabilities, QPBackend, QPResult, check_backend

Backend = Callable[[QP, "np.ndarray | None"], QPResult]
_DIRECT: dict[str, Backend] = {}

Workspace = QPBackend  # the former name of the contract

BACKENDS: Registry[Callable[[], QPBackend]] = Registry("QP solver")
"""Direct workspace factories by solver name (used by :func:`make_workspace` before qpsolvers)."""

F = TypeVar("F", bound=Callable[[], QPBackend])


@overload
def dense(M: None) -> None: ...
@overload
def dense(M: Any) -> np.ndarray: ...
def dense(M: Any) -> np.ndarray | None:
    """A dense array of a matrix that may be scipy.sparse (None stays None)."""
    if M is None:
        return None
    return M.toarray() if hasattr(M, "toarray") else np.asarray(M, dtype=float)


def register_backend(name: str, backend: Backend) -> None:
    """Adds a direct backend (used before the qpsolvers route of the same name)."""
    _DIRECT[name] = backend


@overload
def register_workspace(name: str) -> Callable[[F], F]: ...
@overload
def register_workspace(name: str, factory: F) -> F: ...
def register_workspace(name: str, factory: F | None = None) -> F | Callable[[F], F]:
    """Adds a direct workspace factory (a :class:`QPBackend` class, or a function returning one).

    Used by :func:`make_workspace` before the qpsolvers route. Call it with the factory, or use it
    as a class decorator: ``@register_workspace("name")``.
    """
    if factory is None:
        return BACKENDS.register(name)  # type: ignore[return-value]
    BACKENDS.add(name, factory)
    return factory


def available_solvers() -> list[str]:
    """Names accepted by :func:`solve_qp` and :func:`make_workspace`."""
    import qpsolvers

    return sorted(set(qpsolvers.available_solvers) | set(_DIRECT) | set(BACKENDS))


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


class QpsolversWorkspace(QPBackend):
    """Any installed qpsolvers backend behind the workspace contract (no memory kept).

    Args:
        name: A qpsolvers solver name.
    """

    def __init__(self, name: str) -> None:
        import qpsolvers

        self.name = name
        # qpsolvers' interior-point and ADMM backends take an initial guess
        self.capabilities = Capabilities(sparse=name in qpsolvers.sparse_solvers, warm_start=True)

    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves through ``qpsolvers.solve_problem``."""
        return _qpsolvers_solve(self.name, qp, warm_start)


def sparse_solvers() -> list[str]:
    """Installed solvers that take scipy.sparse matrices (for the sparse formulation)."""
    names = []
    for name in available_solvers():
        try:
            if make_workspace(name).capabilities.sparse:
                names.append(name)
        except Exception:  # a backend that cannot even be made is not offered
            continue
    return names


class FunctionWorkspace(QPBackend):
    """A backend function registered with :func:`register_backend`, behind the workspace contract.

    Nothing is assumed about it (``opaque``): it is handed the step's whole QP, over (U, slacks)
    with every row, once per step.

    Args:
        name: Its registered name.
        backend: The function.
    """

    capabilities = Capabilities(warm_start=True, opaque=True)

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
    factory = BACKENDS.get(name) if name in BACKENDS else None
    return check_backend(factory(), name) if factory is not None else QpsolversWorkspace(name)


def solve_qp(qp: QP, name: str, warm_start: np.ndarray | None = None) -> QPResult:
    """Solves a QP with the named backend; never raises on a numerical failure."""
    backend = _DIRECT.get(name) or _qpsolvers_backend(name)
    return backend(qp, warm_start)
