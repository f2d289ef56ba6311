"""A time budget per controller step, and the fallback that keeps the stability constraint.

Each step of :class:`~wipmpc.ismpc.controller.ISMPC` has a budget (``ISMPCConfig.step_budget_ms``,
default δ/2). The QP solver gets an iteration limit (``solver_iterations``), which bounds its
work. The budget is measured on the step's CPU time (``time.thread_time``): what the controller
itself computed, without the preemption of a loaded machine, which no controller can prevent.
With ``hard``, if the budget is spent before the solve (linearization and build took it) the
solve is skipped and the step falls back on the previous plan shifted by one sample (eq. 8's auxiliary inputs)
projected on the stability constraint (13), so the applied input still keeps the pitch bounded
(the row holds exactly; torque limits are then only met through the saturation of eq. 17), as
does a failed solve. The work of a solve is bounded deterministically, so that a simulation gives
the same result on a loaded machine: the iteration limit of the backend and the round limit of
constraint generation (:attr:`~wipmpc.solvers.lazy.LazyRowsWorkspace.max_rounds`; past it the
whole QP goes to the solver once). With ``hard`` (for a real-time loop) constraint generation also
starts no new round once the CPU budget is spent. A solve that ends over the budget keeps its
solution. Every step over budget is counted (``ISMPC.overruns``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_SOLVER_ITERATIONS = 500


@dataclass(frozen=True)
class StepBudget:
    """Per-step limits.

    Attributes:
        budget_ms: CPU time a step may take [ms]; inf: no budget.
        solver_iterations: Iteration limit handed to the QP backend (DAQP, PIQP; quadprog has none).
        hard: Skip the solve when the budget is spent before it, and start no new round of
            constraint generation once it is spent (for a real-time loop; off by default so that a
            simulation does not depend on the machine: overruns are then counted, not acted on).
    """

    budget_ms: float = np.inf
    solver_iterations: int = DEFAULT_SOLVER_ITERATIONS
    hard: bool = False

    def spent(self, cpu_start_s: float, cpu_now_s: float) -> bool:
        """Whether the step that started at ``cpu_start_s`` has used its budget."""
        return 1e3 * (cpu_now_s - cpu_start_s) > self.budget_ms


def set_iteration_limit(workspace: object, iterations: int) -> None:
    """Hands the iteration limit to a workspace and the workspaces it wraps (those that take one)."""
    while workspace is not None:
        if hasattr(workspace, "iteration_limit"):
            workspace.iteration_limit = int(iterations)
        workspace = getattr(workspace, "inner", None)


def stability_projection(u_bar: np.ndarray, row: np.ndarray | None, rhs: float | None, W_u: np.ndarray) -> np.ndarray:
    """The inputs closest to Ū in the W_u metric that meet the stability row a·U = b (13).

    U = Ū + W⁻¹aᵀ (b − a·Ū) / (a W⁻¹ aᵀ), W = diag(W_u) over the horizon.

    Args:
        u_bar: Ū, shape (N, n_u).
        row: a of eq. (13), shape (N n_u,), or None (no stability constraint): Ū is returned.
        rhs: b of eq. (13), or None.
        W_u: Diagonal of W_u, shape (n_u,).
    """
    U = np.array(u_bar, dtype=float)
    if row is None:
        return U
    w_inv = 1.0 / np.tile(np.asarray(W_u, dtype=float), U.shape[0])
    a = np.asarray(row, dtype=float).reshape(-1)
    denom = float(a @ (w_inv * a))
    if not np.isfinite(denom) or denom <= 0:
        return U
    step = (float(rhs) - float(a @ U.reshape(-1))) / denom
    return (U.reshape(-1) + step * w_inv * a).reshape(U.shape)
