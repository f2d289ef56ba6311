"""The QP cost of Sect. IV-D: L_r + L_u + L_a, as ½ Uᵀ H U + gᵀ U (constants dropped).

Every term is Σ ‖A U − b‖²_W, returned as H = AᵀWA, g = −AᵀWb (the QP objective is then half
the cost, which has the same minimizer). U = (u^k, ..., u^{k+N−1}); u = (v̇, ω̇, v̇_a).
With the input held over each interval,
ν_lin^{k+i} = ν_lin^k + δ Σ_{j<i} u^{k+j} for ν_lin = (v, ω, v_a), and
q_a^{k+i} = q_a^k + i δ v_a^k + δ² Σ_{j<i} (i − j − ½) u_a^{k+j}.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wipmpc.ismpc.config import ISMPCConfig

if TYPE_CHECKING:
    from wipmpc.tasks.task import Task


def lower_sum(N: int, weights: np.ndarray) -> np.ndarray:
    """(N, N) matrix S with S[i, j] = weights[i − j] for j < i, else 0 (row i is stage i)."""
    S = np.zeros((N, N))
    for i in range(1, N):
        S[i, :i] = weights[i - np.arange(i)]
    return S


def input_cost(N: int, cfg: ISMPCConfig) -> np.ndarray:
    """L_u = Σ_{i=0..N−1} ‖u^{k+i}‖²_{W_u}: a constant diagonal H."""
    return np.diag(np.tile(cfg.W_u, N))


def arm_maps(N: int, n_u: int, n_a: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_p, A_v): q_a^{k+i} and v_a^{k+i} (i = 0..N−1) as A U plus their values at U = 0, each (N n_a, N n_u)."""
    pos_w = dt * dt * (np.arange(N + 1) - 0.5)  # weight of u_j in q_a^i is δ²(i − j − ½)
    Sp = lower_sum(N, pos_w)
    Sv = lower_sum(N, np.full(N + 1, dt))
    sel = np.zeros((n_a, n_u))
    sel[:, 2:] = np.eye(n_a)
    return np.kron(Sp, sel), np.kron(Sv, sel)


def arm_cost(
    q_a0: np.ndarray, v_a0: np.ndarray, N: int, n_u: int, cfg: ISMPCConfig, q_pref: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """L_a = Σ_{i=0..N−1} ‖q_a^{k+i} − q_pref,i‖²_{W_p} + ‖v_a^{k+i}‖²_{W_v} (the i = 0 term is constant).

    q_pref: shape (n_a,) for every stage or (N, n_a) stage by stage; None: ``cfg.q_a_preferred``.
    """
    n_a = q_a0.size
    if n_a == 0:
        return np.zeros((N * n_u, N * n_u)), np.zeros(N * n_u)
    dt = cfg.delta_p
    Ap, Av = arm_maps(N, n_u, n_a, dt)
    i = np.arange(N)[:, None]
    q_pref = np.broadcast_to(cfg.q_a_preferred if q_pref is None else q_pref, (N, n_a))
    bp = -(q_a0[None, :] + i * dt * v_a0[None, :] - q_pref).reshape(-1)
    bv = -np.tile(v_a0, N)
    wp = np.tile(cfg.W_p, N)
    wv = np.tile(cfg.W_v, N)
    H = Ap.T @ (Ap * wp[:, None]) + Av.T @ (Av * wv[:, None])
    g = -Ap.T @ (wp * bp) - Av.T @ (wv * bv)
    return H, g


def heading_jacobian(
    task: Task, q: np.ndarray, nu: np.ndarray, J: np.ndarray, h: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """j_i of the heading part j_i (θ^{k+i} − θ̄^{k+i}) of L_r's residual, at the auxiliary samples.

    The residual J(q)ν − ṙ_d − K (r_d − h(q)) of eqs. (16) linearized in θ about (q̄, ν̄):
    j = ∂(J ν̄)/∂θ + K ∂h/∂θ (``heading_linearization``, docs/LARGE_MOTIONS.md).

    Args:
        task: The task (its ``heading_derivative`` and ``heading_position_derivative``).
        q: q̄^{k+i}, shape (N, nq).
        nu: ν̄^{k+i}, shape (N, nv).
        J: J(q̄^{k+i}), shape (N, m, nv).
        h: h(q̄^{k+i}), shape (N, m).
        K: Diagonal of K, shape (m,).
    """
    return task.heading_derivative(q, nu, J) + K[None, :] * task.heading_position_derivative(q, h)


class CondensedCost:
    """L_r + L_u + L_a over U, built once per controller and updated per step.

    L_u and L_a have a constant Hessian (built here once); L_a's gradient is affine in (q_a^k, v_a^k).
    L_r's Hessian has the structure δ² Σ_{r ≥ max(j, l)} J_rᵀ W_r J_r in block (j, l), so a reverse
    cumulative sum over the stages gives every block at once. The result equals
    ``input_cost + arm_cost`` plus the stage-by-stage L_r of ``tests/oracles.py`` (a test checks it).

    Args:
        N: Horizon.
        n_u: Size of u.
        cfg: Weights.
    """

    def __init__(self, N: int, n_u: int, cfg: ISMPCConfig) -> None:
        self.N, self.n_u, self.cfg = N, n_u, cfg
        n_a = n_u - 2
        H_a, _ = arm_cost(np.zeros(n_a), np.zeros(n_a), N, n_u, cfg)
        self.H_const = input_cost(N, cfg) + H_a
        # g_a = K_q (q_a^k − q_pref) + K_v v_a^k: arm_cost's gradient is affine, read it off once
        self._K_q = np.zeros((N * n_u, n_a))
        self._K_v = np.zeros((N * n_u, n_a))
        for a in range(n_a):
            e = np.zeros(n_a)
            e[a] = 1.0
            self._K_q[:, a] = arm_cost(e + cfg.q_a_preferred, np.zeros(n_a), N, n_u, cfg)[1]
            self._K_v[:, a] = arm_cost(cfg.q_a_preferred, e, N, n_u, cfg)[1]
        # a q_pref per stage: g_a = K_q q_a^k + K_v v_a^k − M vec(q_pref,i), M = A_pᵀ W_p (arm_cost's
        # gradient −A_pᵀ W_p b_p has q_pref in b_p with the sign +)
        A_p, _ = arm_maps(N, n_u, n_a, cfg.delta_p)
        self._M = A_p.T * np.tile(cfg.W_p, N)[None, :] if n_a else np.zeros((N * n_u, 0))
        # H_r[(j, a), (l, b)] = δ² S[max(j, l), a, b]: one gather from the stacked S, which update
        # holds in reverse stage order (S_j at row N − 1 − j, as the reverse cumulative sum leaves it)
        stage = np.repeat(np.arange(N), n_u)
        comp = np.tile(np.arange(n_u), N)
        self._gather = ((N - 1 - np.maximum.outer(stage, stage)) * n_u + comp[:, None]) * n_u + comp[None, :]
        # the heading terms' stage indices (:meth:`_add_heading_terms`), fixed by N and n_u
        r = np.arange(N)
        self._c_steps = (r + 1) * cfg.delta_p  # i δ, i = r + 1
        # Ê[j, r] = δ² (r + ½ − j) for j ≤ r: θ^{k+r+1}'s weight of ω̇^{k+j}; L[l, r] = 1 for l ≤ r
        dt = cfg.delta_p
        upper = r[:, None] <= r[None, :]
        self._E_hat = np.where(upper, dt * dt * (r[None, :] + 0.5 - r[:, None]), 0.0)
        self._V_mask = np.repeat(upper.T.astype(float), n_u, axis=1)  # [r, (l, a)]: l ≤ r
        self._V_cols = np.tile(np.arange(n_u), N)  # column (l, a) of V reads entry a
        self._L_dt = dt * upper.astype(float)
        self._lin = None

    def update(
        self,
        J: np.ndarray,
        h: np.ndarray,
        v_phi_bar: np.ndarray,
        r_d: np.ndarray,
        r_d_dot: np.ndarray,
        nu_lin0: np.ndarray,
        q_a0: np.ndarray,
        v_a0: np.ndarray,
        heading_lin: tuple[np.ndarray, np.ndarray] | None = None,
        q_a_preferred: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(H, g) of the whole cost.

        Args:
            J: Task Jacobians at q̄^{k+i}, i = 1..N, shape (N, m, 3 + n_a).
            h: Task values at q̄^{k+i}, shape (N, m).
            v_phi_bar: v̄_φ^{k+i}, shape (N,) (v_φ is not linear in U: taken from the auxiliary trajectory).
            r_d: Reference at t_{k+i}, shape (N, m).
            r_d_dot: Its derivative, shape (N, m).
            nu_lin0: (v, ω, v_a) at t_k.
            q_a0: Arm posture at t_k.
            v_a0: Arm speeds at t_k.
            heading_lin: (∂(J ν̄)/∂θ per stage, shape (N, m); θ^k − θ̄^{k+i}, shape (N,)), or None.
                With it the stage residual is J_r ν^{k+i} + j_r (θ^{k+i} − θ̄^{k+i}) − ṙ_r, where
                θ^{k+i} = θ^k + i δ ω^k + δ² Σ_{j<i} (i − j − ½) ω̇^{k+j} (see the class docstring).
            q_a_preferred: q_pref of L_a for this step (:mod:`wipmpc.ismpc.posture`), shape (n_a,)
                or per stage (N, n_a), or None for the configured one.
        """
        cfg = self.cfg
        nv = J.shape[2]
        if self._lin is None:
            self._lin = np.r_[0, 1, 3:nv]
        J_lin = J[:, :, self._lin]  # (N, m, n_u)
        W = cfg.W_r
        r_dot_r = r_d_dot + cfg.K * (r_d - h)  # eq. (16)
        b = r_dot_r - J_lin @ nu_lin0 - J[:, :, 2] * v_phi_bar[:, None]
        WJ = J_lin * W[None, :, None]
        P = np.matmul(J_lin.transpose(0, 2, 1), WJ)  # J_rᵀ W_r J_r, (N, n_u, n_u)
        S = np.add.accumulate(P[::-1], axis=0)  # S_j = Σ_{r ≥ j} P_r at row N − 1 − j
        S *= cfg.delta_p * cfg.delta_p  # before the gather: N n_u² products instead of (N n_u)²
        H = np.take(S, self._gather)
        H += self.H_const
        y = np.einsum("rmk,rm->rk", WJ, b)  # J_rᵀ W_r b_r
        g_r = -cfg.delta_p * np.add.accumulate(y[::-1], axis=0)[::-1].reshape(-1)
        q_pref = cfg.q_a_preferred if q_a_preferred is None else q_a_preferred
        if q_pref.ndim == 2:  # stage by stage
            g = g_r + self._K_q @ q_a0 - self._M @ q_pref.reshape(-1) + self._K_v @ v_a0
        else:
            g = g_r + self._K_q @ (q_a0 - q_pref) + self._K_v @ v_a0
        if heading_lin is not None:
            self._add_heading_terms(H, g, J_lin, b, heading_lin, float(nu_lin0[1]))
        return H, g

    def _add_heading_terms(
        self,
        H: np.ndarray,
        g: np.ndarray,
        J_lin: np.ndarray,
        b: np.ndarray,
        heading_lin: tuple[np.ndarray, np.ndarray],
        omega0: float,
    ) -> None:
        """Adds to (H, g) what the heading part j_r (θ^{k+i} − θ̄^{k+i}) of the task velocity brings.

        Stage r (i = r + 1) has the residual A0_r U + E_r U − b'_r: A0_r has δ J_r in the blocks
        j ≤ r (the plain L_r), E_r = j_r ê_rᵀ has Ê[j, r] = δ² (r + ½ − j) in the ω̇ column of block
        j ≤ r (θ^{k+i} of the class docstring), and b'_r = b_r − j_r (θ^k − θ̄^{k+i} + i δ ω^k). E_r
        touches the ω̇ columns only, so the additions A0ᵀWE + EᵀWA0 + EᵀWE are an N × (N n_u) strip
        Ê V (V[r, (l, a)] = δ [l ≤ r] (J_rᵀ W j_r)[a]), its transpose, and Ê diag(j_rᵀ W j_r) Êᵀ in
        the ω̇ × ω̇ entries; the gradient gets −A0ᵀW j_r c_r and −Ê (j_rᵀ W b'_r).
        """
        N, n_u = self.N, self.n_u
        j_th, dtheta0 = heading_lin
        E_hat = self._E_hat
        c = dtheta0 + self._c_steps * omega0  # θ^{k+i} − θ̄^{k+i} at U = 0
        Wj = j_th * self.cfg.W_r
        v0 = np.einsum("rmk,rm->rk", J_lin, Wj)  # J_rᵀ W j_r, (N, n_u)
        s_r = np.einsum("rm,rm->r", j_th, Wj)  # j_rᵀ W j_r
        z = np.einsum("rm,rm->r", Wj, b) - s_r * c  # j_rᵀ W b'_r
        V = v0.take(self._V_cols, axis=1)
        V *= self._V_mask  # V / δ
        strip = E_hat @ V  # Ê V / δ: rows ω̇^{k+j}, columns (l, a)
        strip *= self.cfg.delta_p
        H[1::n_u] += strip  # the rows of ω̇^{k+j} (a view)
        H4 = H.reshape(N, n_u, N, n_u)  # a view (H is the fresh C-contiguous array of update)
        H4[:, :, :, 1] += strip.reshape(N, N, n_u).transpose(1, 2, 0)  # H[:, w] += stripᵀ
        H4[:, 1, :, 1] += (E_hat * s_r) @ E_hat.T
        g += (self._L_dt @ (c[:, None] * v0)).reshape(-1)
        g[1::n_u] -= E_hat @ z
