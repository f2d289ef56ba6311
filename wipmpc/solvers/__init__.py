"""QP backends behind one small contract: solve(QP, name) -> QPResult, or a reusable workspace.

Direct backends (one file each) register on import; a missing package only removes its backend.
"""

from wipmpc.solvers.registry import (
    QPResult,
    Workspace,
    available_solvers,
    make_workspace,
    solve_qp,
    sparse_solvers,
)

for _module in ("quadprog_direct", "daqp_direct", "piqp_direct"):
    try:
        __import__(f"wipmpc.solvers.{_module}")
    except ImportError:  # the solver package is not installed
        pass

__all__ = ["QPResult", "Workspace", "available_solvers", "make_workspace", "solve_qp", "sparse_solvers"]
