"""QP backends behind one contract (:class:`QPBackend` with explicit :class:`Capabilities`).

Direct backends (one file each) register on import; a missing package only removes its backend.
A new backend is one file: a :class:`QPBackend` subclass decorated with
``@wipmpc.solvers.register("name")``.
"""

from wipmpc.solvers.backend import Capabilities, QPBackend, QPResult
from wipmpc.solvers.registry import (
    BACKENDS,
    Workspace,
    available_solvers,
    make_workspace,
    register_workspace,
    solve_qp,
    sparse_solvers,
)

for _module in ("quadprog_direct", "daqp_direct", "piqp_direct"):
    try:
        __import__(f"wipmpc.solvers.{_module}")
    except ImportError:  # the solver package is not installed
        pass

register = register_workspace

__all__ = [
    "BACKENDS",
    "Capabilities",
    "QPBackend",
    "QPResult",
    "Workspace",
    "available_solvers",
    "make_workspace",
    "register",
    "register_workspace",
    "solve_qp",
    "sparse_solvers",
]
