"""State constraints (Sect. III, end of IV-D): joint and velocity limits through the prediction model.

Over the horizon i = 1..N, with the input held over each interval (as in :mod:`cost`):
    v^{k+i}, ω^{k+i}, v_a^{k+i} = (value at t_k) + δ Σ_{j<i} u^{k+j}
    q_a^{k+i} = q_a^k + i δ v_a^k + δ² Σ_{j<i} (i − j − ½) u_a^{k+j}
so every limit is a linear row on U. Hard state limits together with the torque limits (15) and the
stability equality (13) can make the QP infeasible, so the state limits are *soft*: each limited
quantity q gets one slack s_q ≥ 0 shared over the horizon (an L∞ slack), penalized by
ρ₁ s + ρ₂ s² in the cost. With ρ₁ larger than the constraint's Lagrange multiplier the penalty is
exact: s = 0 whenever the hard-limited QP is feasible. The torque limits and the stability
constraint are never softened.

Infeasibility behaviour:

* Hard limits can be impossible to meet together with (15) and (13): a joint already beyond its
  limit (the first predicted sample cannot be back inside), a joint moving towards its limit
  faster than the torque limits can stop it, or a stability constraint that needs an arm motion
  the limit forbids. The slacks are unbounded above, so the soft rows can always be met: the QP
  is feasible whenever (15) and (13) are, whatever the state limits. The solution then has
  s_q > 0, the smallest violation (in the L∞ sense over the horizon) worth its cost, and the
  applied torque still meets (14) exactly (15 on the first sample is exact, eq. 17) and the
  stability constraint holds. As soon as the hard-limited QP is feasible again, s = 0 again.
* If the QP still fails (torque and stability rows infeasible together, or a numerical failure
  of the backend), the controller applies the previous solution shifted by one sample (the
  auxiliary inputs of eq. 8; zero inputs at the first step), saturates the resulting torque at
  ±τ_M, sets ``Plan.qp_ok = False`` and counts it in ``ISMPC.qp_failures`` (the ``qp_failures``
  of summary.json).
* The reduced plant has no joint stops: there the limits hold only through the controller (the
  MuJoCo plant has the URDF's limits as stiff stops, ``MujocoSettings.limit_solref``). Each run's
  summary.json reports the largest excursion beyond each limit, measured in the plant
  (``joint_limits``), and joints.png draws the limits dashed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateLimits:
    """Limits enforced along the horizon (±inf disables one).

    Attributes:
        q_a_lower, q_a_upper: Arm joint position limits [rad], shape (n_a,).
        v_a_max: Arm joint speed limits [rad/s], shape (n_a,).
        v_max: Base forward speed limit |v| [m/s].
        omega_max: Yaw rate limit |ω| [rad/s].
        slack_linear: ρ₁, weight of the slack's L1 penalty (exact penalty).
        slack_quadratic: ρ₂, weight of its square (keeps the Hessian positive definite).
    """

    q_a_lower: np.ndarray
    q_a_upper: np.ndarray
    v_a_max: np.ndarray
    v_max: float = np.inf
    omega_max: float = np.inf
    slack_linear: float = 1e4
    slack_quadratic: float = 1e3


@dataclass(frozen=True)
class LimitRows:
    """Soft limits as rows over x = (U, s): C U − P s ≤ d, plus −s ≤ 0.

    Attributes:
        C: Rows over U, shape (n_rows, N n_u).
        P: Slack incidence, shape (n_rows, n_slack) (1 where the row's slack enters).
        d: Right-hand sides, shape (n_rows,).
        names: One name per slack (quantity), for diagnostics.
    """

    C: np.ndarray
    P: np.ndarray
    d: np.ndarray
    names: list[str]

    @property
    def n_slack(self) -> int:
        """Number of slack variables."""
        return self.P.shape[1]


def _sums(N: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(S_v, S_p): row r (stage i = r + 1) weights of u_j in the velocity and the position."""
    r = np.arange(N)[:, None]
    j = np.arange(N)[None, :]
    mask = j <= r
    S_v = np.where(mask, dt, 0.0)
    S_p = np.where(mask, dt * dt * (r + 1 - j - 0.5), 0.0)
    return S_v, S_p


def limit_rows(
    limits: StateLimits, q: np.ndarray, nu: np.ndarray, N: int, dt: float, actuated_names: tuple[str, ...] = ()
) -> LimitRows:
    """The soft state limits at the current state (q, ν) over the next N samples."""
    n_a = q.size - 4
    n_u = 2 + n_a
    S_v, S_p = _sums(N, dt)
    steps = dt * np.arange(1, N + 1)
    rows_C, rows_d, slack_of_row = [], [], []
    names: list[str] = []

    def add(S: np.ndarray, k: int, const: np.ndarray, lower: float, upper: float, name: str) -> None:
        if not (np.isfinite(lower) or np.isfinite(upper)):
            return
        C: np.ndarray = np.zeros((N, N, n_u))
        C[:, :, k] = S
        C = C.reshape(N, N * n_u)
        s = len(names)
        names.append(name)
        if np.isfinite(upper):
            rows_C.append(C)
            rows_d.append(upper - const)
            slack_of_row.extend([s] * N)
        if np.isfinite(lower):
            rows_C.append(-C)
            rows_d.append(const - lower)
            slack_of_row.extend([s] * N)

    label = [actuated_names[i] if i < len(actuated_names) else f"q_a{i}" for i in range(n_a)]
    add(S_v, 0, np.full(N, nu[0]), -limits.v_max, limits.v_max, "v")
    add(S_v, 1, np.full(N, nu[1]), -limits.omega_max, limits.omega_max, "omega")
    for a in range(n_a):
        add(S_v, 2 + a, np.full(N, nu[3 + a]), -limits.v_a_max[a], limits.v_a_max[a], f"{label[a]} velocity")
        add(S_p, 2 + a, q[4 + a] + steps * nu[3 + a], limits.q_a_lower[a], limits.q_a_upper[a], f"{label[a]} position")
    if not names:
        return LimitRows(np.zeros((0, N * n_u)), np.zeros((0, 0)), np.zeros(0), [])
    C = np.vstack(rows_C)
    P = np.zeros((C.shape[0], len(names)))
    P[np.arange(C.shape[0]), slack_of_row] = 1.0
    return LimitRows(C=C, P=P, d=np.concatenate(rows_d), names=names)


class LimitRowsBuilder:
    """:func:`limit_rows` built once: C and P do not depend on the state, d is affine in (q, ν).

    Reads C, P and the affine map of d off :func:`limit_rows` itself (at the zero state and at unit
    states), so the builder follows any change of the rows; a state dependence of C or P
    would be caught here.

    Args:
        limits: The limits.
        N: Horizon.
        dt: δ [s].
        nq, nv: Sizes of q and ν.
        actuated_names: Joint names for the slack names.
    """

    def __init__(
        self, limits: StateLimits, N: int, dt: float, nq: int, nv: int, actuated_names: tuple[str, ...] = ()
    ) -> None:
        self.limits = limits

        def rows(x: np.ndarray) -> LimitRows:
            return limit_rows(limits, x[:nq], x[nq:], N, dt, actuated_names)

        zero = rows(np.zeros(nq + nv))
        self.C, self.P, self.names = zero.C, zero.P, zero.names
        self.C.setflags(write=False)
        self.P.setflags(write=False)
        self._d0 = zero.d
        self._L = np.empty((zero.d.size, nq + nv))
        for k in range(nq + nv):
            e = np.zeros(nq + nv)
            e[k] = 1.0
            other = rows(e)
            if other.C.shape != self.C.shape or np.any(other.C != self.C) or np.any(other.P != self.P):
                raise ValueError("limit_rows: C and P must not depend on the state")
            self._L[:, k] = other.d - zero.d

    @property
    def n_slack(self) -> int:
        """Number of slack variables."""
        return self.P.shape[1]

    def rhs(self, q: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """d at the state (q, ν)."""
        return self._d0 + self._L @ np.concatenate([q, nu])
