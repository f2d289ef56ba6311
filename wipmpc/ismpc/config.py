"""Parameters of the IS-MPC (Sect. IV-V), validated once when built from a scenario."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.ismpc.estimator import EstimatorConfig
from wipmpc.ismpc.state_limits import StateLimits

FORMULATIONS = ("condensed", "sparse")
DEFAULT_ESTIMATOR = EstimatorConfig()  # offset-free by default (docs/ROBUSTNESS.md)
DEFAULT_SOLVER = "daqp"  # exact, iteration-limited (quadprog can cycle on degenerate QPs); docs/PERFORMANCE.md


@dataclass(frozen=True)
class ISMPCConfig:
    """IS-MPC parameters.

    Attributes:
        horizon: N, number of control samples [-] (the paper: 25).
        dt: δ, sampling interval [s] (the paper: 0.02).
        K: Diagonal of the gain K of eq. (16), shape (m,).
        W_r: Diagonal of W_r (task velocity tracking), shape (m,).
        W_u: Diagonal of W_u (input regularization), shape (2 + n_a,).
        W_p: Diagonal of W_p (arm position preference), shape (n_a,).
        W_v: Diagonal of W_v (arm velocity preference), shape (n_a,).
        q_a_preferred: Preferred arm posture of L_a [rad], shape (n_a,) (the paper: 0).
        stability_constraint: Whether the stability constraint (13) is in the QP (off for the ablation).
        solver: Name of the QP backend.
        state_limits: Soft joint and velocity limits along the horizon, or None.
        formulation: "condensed" (decision variables: the inputs, or their torque-like image w)
            or "sparse" (inputs and predicted states, a multistage QP for long horizons).
        fast: The fast path (batched linearization, QP built once and updated per step, solver
            workspaces). False selects the straightforward reference path (condensed only), kept
            to check the fast one against.
        lazy_rows: On the fast condensed path, hand inequality rows to the solver lazily
            (constraint generation, :mod:`wipmpc.solvers.lazy`): the same solution, fewer rows.
        W_pitch: Weight of the optional pitch-regulation cost Σ ‖η^{k+i} − η*‖² along the horizon
            (:mod:`wipmpc.ismpc.pitch_cost`); 0, the default, is the paper's cost.
        estimator: The disturbance estimator for offset-free tracking (:mod:`wipmpc.ismpc.estimator`,
            on by default), or None for the model as it is.
    """

    horizon: int = 25
    dt: float = 0.02
    K: np.ndarray = None  # type: ignore[assignment]
    W_r: np.ndarray = None  # type: ignore[assignment]
    W_u: np.ndarray = None  # type: ignore[assignment]
    W_p: np.ndarray = None  # type: ignore[assignment]
    W_v: np.ndarray = None  # type: ignore[assignment]
    q_a_preferred: np.ndarray = None  # type: ignore[assignment]
    stability_constraint: bool = True
    solver: str = DEFAULT_SOLVER
    state_limits: StateLimits | None = None
    W_pitch: float = 0.0
    formulation: str = "condensed"
    fast: bool = True
    lazy_rows: bool = True
    estimator: EstimatorConfig | None = DEFAULT_ESTIMATOR

    def __post_init__(self) -> None:
        if self.formulation not in FORMULATIONS:
            raise ConfigError(
                "ISMPCConfig.formulation", f"'{self.formulation}' is not one of: {', '.join(FORMULATIONS)}"
            )
        if not self.fast and self.formulation != "condensed":
            raise ConfigError(
                "ISMPCConfig.fast", "the reference path (fast = False) has the condensed formulation only"
            )

    @staticmethod
    def make(
        task_dim: int,
        n_a: int,
        horizon: int = 25,
        dt: float = 0.02,
        K: float | list[float] = 1.0,
        W_r: float | list[float] = 1.0,
        W_u: float | list[float] = 1.0,
        W_p: float | list[float] = 1.0,
        W_v: float | list[float] = 1.0,
        q_a_preferred: float | list[float] = 0.0,
        stability_constraint: bool = True,
        solver: str = DEFAULT_SOLVER,
        state_limits: StateLimits | None = None,
        formulation: str = "condensed",
        fast: bool = True,
        lazy_rows: bool = True,
        W_pitch: float = 0.0,
        estimator: EstimatorConfig | None = DEFAULT_ESTIMATOR,
    ) -> ISMPCConfig:
        """Builds a config, broadcasting scalar weights to the diagonal of the right size."""

        def diag(value: float | list[float], size: int) -> np.ndarray:
            arr = np.asarray(value, dtype=float)
            return np.full(size, float(arr)) if arr.ndim == 0 else arr.copy()

        return ISMPCConfig(
            horizon=int(horizon),
            dt=float(dt),
            K=diag(K, task_dim),
            W_r=diag(W_r, task_dim),
            W_u=diag(W_u, 2 + n_a),
            W_p=diag(W_p, n_a),
            W_v=diag(W_v, n_a),
            q_a_preferred=diag(q_a_preferred, n_a),
            stability_constraint=bool(stability_constraint),
            solver=solver,
            state_limits=state_limits,
            formulation=formulation,
            fast=bool(fast),
            lazy_rows=bool(lazy_rows),
            W_pitch=float(W_pitch),
            estimator=estimator,
        )
