"""QP backends behind one small contract: solve(QP, name) -> QPResult."""

from wipmpc.solvers.registry import QPResult, available_solvers, solve_qp

__all__ = ["QPResult", "available_solvers", "solve_qp"]
