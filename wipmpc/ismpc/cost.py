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
from wipmpc.jit import kernel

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
            self._lin = np.r_[0, 1, 3:nv].astype(np.int64)
        H = np.empty_like(self.H_const)
        g = np.empty(self.H_const.shape[0])
        b = np.empty(h.shape)
        v_phi_bar = np.ascontiguousarray(v_phi_bar)  # a column of the auxiliary ν: the kernel's fast layout
        _tracking_terms(
            J, self._lin, v_phi_bar, r_d, r_d_dot, h, cfg.K, cfg.W_r, nu_lin0, cfg.delta_p, self.H_const, H, g, b
        )  # fmt: skip
        q_pref = cfg.q_a_preferred if q_a_preferred is None else q_a_preferred
        if q_pref.ndim == 2:  # stage by stage
            g += self._K_q @ q_a0 - self._M @ q_pref.reshape(-1) + self._K_v @ v_a0
        else:
            g += self._K_q @ (q_a0 - q_pref) + self._K_v @ v_a0
        if heading_lin is not None:
            j_th, dtheta0 = heading_lin
            _heading_terms(J, self._lin, b, j_th, dtheta0, float(nu_lin0[1]), cfg.W_r, cfg.delta_p, self._E_hat, H, g)
        return H, g


@kernel(
    "void(f8[:, :, :], i8[:], f8[:], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:], f8[:], f8, f8[:, :], f8[:, :], f8[:],"
    " f8[:, :])"
)
def _tracking_terms(J, lin, v_phi_bar, r_d, r_d_dot, h, K, W, nu_lin0, dt, H_const, H, g, b):
    """L_r of eq. (16) into H = H_const + H_r and g = g_r; b_r, the stage residual at U = 0, into ``b``.

    Stage r (i = r + 1) has the residual δ J_r Σ_{j ≤ r} u^{k+j} − b_r with J_r = J[r][:, lin] (the
    columns of (v, ω, v_a)) and b_r = ṙ_d + K (r_d − h) − J_r ν_lin^k − J_{r,φ} v̄_φ^{k+i}. So block
    (j, l) of H_r is δ² S_{max(j, l)}, S_j = Σ_{r ≥ j} J_rᵀ W J_r (a reverse cumulative sum), and
    g_r of block j is −δ Σ_{r ≥ j} J_rᵀ W b_r.
    """
    N, m = h.shape
    n_u = lin.size
    S = np.zeros((N + 1, n_u, n_u))  # S[N] = 0
    y = np.zeros((N + 1, n_u))  # Σ_{r ≥ j} J_rᵀ W b_r at row j
    for r in range(N - 1, -1, -1):
        for i in range(m):
            acc = r_d_dot[r, i] + K[i] * (r_d[r, i] - h[r, i]) - J[r, i, 2] * v_phi_bar[r]
            for a in range(n_u):
                acc -= J[r, i, lin[a]] * nu_lin0[a]
            b[r, i] = acc
        for a in range(n_u):
            ya = 0.0
            for i in range(m):
                ya += J[r, i, lin[a]] * W[i] * b[r, i]
            y[r, a] = y[r + 1, a] + ya
            for c in range(a, n_u):
                pa = 0.0
                for i in range(m):
                    pa += J[r, i, lin[a]] * W[i] * J[r, i, lin[c]]
                S[r, a, c] = S[r + 1, a, c] + pa
                S[r, c, a] = S[r, a, c]
    dt2 = dt * dt
    for j in range(N):
        for a in range(n_u):
            row = j * n_u + a
            g[row] = -dt * y[j, a]
            for l in range(N):
                s = j if j > l else l
                for c in range(n_u):
                    col = l * n_u + c
                    H[row, col] = H_const[row, col] + dt2 * S[s, a, c]


@kernel("void(f8[:, :, :], i8[:], f8[:, :], f8[:, :], f8[:], f8, f8[:], f8, f8[:, :], f8[:, :], f8[:])")
def _heading_terms(J, lin, b, j_th, dtheta0, omega0, W, dt, E_hat, H, g):
    """Adds to (H, g) what the heading part j_r (θ^{k+i} − θ̄^{k+i}) of the task velocity brings.

    Stage r (i = r + 1) has the residual A0_r U + E_r U − b'_r: A0_r has δ J_r in the blocks
    j ≤ r (the plain L_r), E_r = j_r ê_rᵀ has Ê[j, r] = δ² (r + ½ − j) in the ω̇ column of block
    j ≤ r (θ^{k+i} of the class docstring), and b'_r = b_r − j_r (θ^k − θ̄^{k+i} + i δ ω^k). E_r
    touches the ω̇ columns only, so the additions A0ᵀWE + EᵀWA0 + EᵀWE are an N × (N n_u) strip
    (strip[j, (l, a)] = δ Σ_{r ≥ max(j, l)} Ê[j, r] (J_rᵀ W j_r)[a]), its transpose, and
    Ê diag(j_rᵀ W j_r) Êᵀ in the ω̇ × ω̇ entries; the gradient gets −A0ᵀW j_r c_r and −Ê (j_rᵀ W b'_r).
    """
    N, m = b.shape
    n_u = lin.size
    v0 = np.empty((N, n_u))  # J_rᵀ W j_r
    s_r = np.empty(N)  # j_rᵀ W j_r
    z = np.empty(N)  # j_rᵀ W b'_r
    c = np.empty(N)  # θ^{k+i} − θ̄^{k+i} at U = 0
    for r in range(N):
        c[r] = dtheta0[r] + (r + 1) * dt * omega0
        sr = 0.0
        zr = 0.0
        for i in range(m):
            wj = j_th[r, i] * W[i]
            sr += j_th[r, i] * wj
            zr += wj * b[r, i]
        s_r[r] = sr
        z[r] = zr - sr * c[r]
        for a in range(n_u):
            acc = 0.0
            for i in range(m):
                acc += J[r, i, lin[a]] * W[i] * j_th[r, i]
            v0[r, a] = acc
    tail = np.empty(n_u)  # Σ_{r ≥ l} Ê[j, r] v0[r, :], for l from N − 1 down to 0
    for j in range(N):
        tail[:] = 0.0
        for l in range(N - 1, -1, -1):
            if l >= j:
                for a in range(n_u):
                    tail[a] += E_hat[j, l] * v0[l, a]
            for a in range(n_u):
                v = dt * tail[a]  # strip[j, (l, a)]: r ≥ max(j, l)
                H[j * n_u + 1, l * n_u + a] += v
                H[l * n_u + a, j * n_u + 1] += v
        for l in range(N):
            acc = 0.0
            for r in range(j if j > l else l, N):
                acc += E_hat[j, r] * s_r[r] * E_hat[l, r]
            H[j * n_u + 1, l * n_u + 1] += acc
        acc = 0.0
        for r in range(j, N):
            acc += E_hat[j, r] * z[r]
        g[j * n_u + 1] -= acc
    for l in range(N):  # −A0ᵀ W j_r c_r: δ Σ_{r ≥ l} c_r v0[r, a] (the sign of b'_r)
        for a in range(n_u):
            acc = 0.0
            for r in range(l, N):
                acc += c[r] * v0[r, a]
            g[l * n_u + a] += dt * acc
