"""A time budget per controller step, and the fallback that keeps the stability constraint.

Each step of :class:`~wipmpc.ismpc.controller.ISMPC` has a budget (``ISMPCConfig.step_budget_ms``,
default δ/2). The QP solver gets an iteration limit (``solver_iterations``), which bounds its
work. The budget is measured on the step's CPU time (``time.thread_time``): what the controller
itself computed, without the preemption of a loaded machine, which no controller can prevent.
With ``hard``, if the budget is spent before the solve (linearization and build took it) the
solve is skipped and the step falls back on the previous plan shifted by one sample (eq. 8's auxiliary inputs)
projected on the stability constraint (13), so the applied input still keeps the pitch bounded,
as does a failed solve. Where that projection's first torque is past its limits, the first input is
the one of the saturated torque the motors give and the later inputs meet the row with it
(:func:`saturated_stability_projection`): the plan is the one carried out. The work of a solve is
bounded deterministically, so that a simulation gives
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


def saturated_stability_projection(
    u_bar: np.ndarray,
    row: np.ndarray,
    rhs: float,
    W_u: np.ndarray,
    Psi_inv0: np.ndarray,
    Psi_inv_alpha0: np.ndarray,
    tau_limit: np.ndarray,
) -> np.ndarray:
    """:func:`stability_projection` with the first input the one the motors give: its torque saturated.

    The projection moves the first inputs most (the row weighs them most), and its torque of eq. (17)
    τ⁰ = Ψ̄₀⁻¹u⁰ − Ψ̄₀⁻¹ᾱ₀ can be far past ±τ_M; the motors then give the saturated torque, and a plan
    that counts on τ⁰ is not the one carried out. Here u⁰ = Ψ̄₀ (sat(τ⁰) + Ψ̄₀⁻¹ᾱ₀), the input of the
    saturated torque, and the later inputs are the ones closest to Ū's that meet a·U = b (13) with it;
    where τ⁰ is within its limits this is :func:`stability_projection` itself.
    """
    U = stability_projection(u_bar, row, rhs, W_u)
    P = np.asarray(Psi_inv0, dtype=float)
    tau0 = P @ U[0] - Psi_inv_alpha0
    limit = np.asarray(tau_limit, dtype=float)
    if not np.any(np.abs(tau0) > limit) or U.shape[0] < 2:
        return U
    u0 = np.linalg.solve(P, np.minimum(np.maximum(tau0, -limit), limit) + Psi_inv_alpha0)
    a = np.asarray(row, dtype=float).reshape(U.shape)
    rest = stability_projection(
        np.asarray(u_bar, dtype=float)[1:], a[1:].reshape(-1), float(rhs) - float(a[0] @ u0), W_u
    )
    out = np.vstack([u0[None, :], rest])
    return out if np.all(np.isfinite(out)) else U
