"""The non-condensed (sparse, multistage) IS-MPC QP: inputs and predicted states are both variables.

Condensing substitutes the prediction model into the cost and constraints, so the QP is dense in
U, its size N·n_u, and the stability row (13) carries the products Φ_{N−1}⋯Φ_{i+1} of the unstable
pitch model, which grow like e^{λ_u (N−i) δ}. Here the states stay variables and the prediction
model is a set of equality rows, stage by stage, so every matrix is block-banded and a
structure-exploiting solver (PIQP's multistage KKT backend) works in O(N).

Variables, in stage order (what PIQP's multistage detection expects): w_0, (x_1, w_1), ...,
(x_{N−1}, w_{N−1}), x_N, then the slacks s of the soft state limits (global variables), with
x_i = (ν_lin, q_a, η, θ) at t_{k+i}, ν_lin = (v, ω, v_a), η = (φ, v_φ), and w_i = Ψ̄_i⁻¹ u_i (so
u_i = Ψ̄_i w_i and the torque limits (15) are bounds on w_i). Prediction model, exact for inputs
held over each interval (as in :mod:`cost` and :mod:`prediction`):

    ν_lin_{i+1} = ν_lin_i + δ u_i,   q_a_{i+1} = q_a_i + δ v_a_i + δ²/2 u_a_i,
    θ_{i+1} = θ_i + δ ω_i + δ²/2 ω̇_i,
    η_{i+1} = Φ_i η_i + Γ_i (B_i u_i + f̄_i)                                          (9)

Cost (the same L_r + L_u + L_a as the condensed QP, ½ of it as objective): ‖Ψ̄_i w_i [− u_r,i]‖²_{W_u}
(the bracket with ``reference_feedforward``),
‖J_lin ν_lin_i [+ j_i θ_i] − (ṙ_r − J_φ v̄_φ [+ j_i θ̄_i])‖²_{W_r} (i = 1..N; the bracketed heading
part with ``heading_linearization``), ‖q_a_i − q_pref‖²_{W_p} + ‖v_a_i‖²_{W_v}
(i = 1..N−1), and the optional ‖η_i − η*‖²_{W_pitch} (i = 1..N) of :mod:`pitch_cost`.
Stability (13): wᵀη_N = −f_u*/λ_u*. State limits on x_1..x_N: as bounds on the
states when the slacks are fixed at zero, as rows x − s ≤ upper, −x − s ≤ −lower otherwise (see
:func:`~wipmpc.ismpc.qp.solve_with_soft_rows` for why the first is tried first and when it is exact).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse

from wipmpc.ismpc.condensed import StageData
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.prediction import HorizonModel
from wipmpc.ismpc.qp import QP
from wipmpc.ismpc.stability import TerminalPitch, stability_row
from wipmpc.robot.description import Robot

if TYPE_CHECKING:
    from wipmpc.solvers.registry import QPResult, Workspace


class _Pattern:
    """A sparse matrix assembled from blocks: pattern fixed once, values scattered per step.

    Blocks are added in a fixed order; :meth:`finish` builds the CSC matrix and the permutation
    from the order of the values to the order of ``csc.data``.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self.size = 0

    def add(self, rows: np.ndarray, cols: np.ndarray) -> slice:
        """Adds entries (broadcast together); returns their slice in the value vector."""
        rows, cols = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
        start = self.size
        self._rows.append(rows.reshape(-1))
        self._cols.append(cols.reshape(-1))
        self.size += rows.size
        return slice(start, self.size)

    def finish(self) -> tuple[scipy.sparse.csc_matrix, np.ndarray]:
        """The CSC matrix (zeros in the pattern) and the permutation ``data = values[perm]``."""
        rows = np.concatenate(self._rows) if self._rows else np.zeros(0, dtype=int)
        cols = np.concatenate(self._cols) if self._cols else np.zeros(0, dtype=int)
        slot = np.arange(1, rows.size + 1, dtype=float)
        coo = scipy.sparse.coo_matrix((slot, (rows, cols)), shape=self.shape)
        csc = coo.tocsc()
        if csc.nnz != rows.size:
            raise ValueError("sparse pattern: an entry was added twice")
        perm = csc.data.astype(np.int64) - 1
        csc.data[:] = 0.0
        return csc, perm


@dataclass(frozen=True)
class _Limit:
    """One limited quantity: its slack, the state entry it bounds, and its bounds."""

    name: str
    entry: int  # index in x_i
    lower: float
    upper: float


class _Variant:
    """The fixed structure of one sparse QP variant (slacks fixed at zero, or slacks free)."""

    def __init__(self, builder: SparseQPBuilder, soft: bool) -> None:
        b = builder
        N, n_u, n_x, n_a = b.N, b.n_u, b.n_x, b.n_a
        ns = len(b.limits) if soft else 0
        self.soft = soft
        self.n = b.n_stage_vars + ns
        n = self.n
        w_idx, x_idx = b.w_idx, b.x_idx  # x_idx[i - 1] is x_i
        blk = np.meshgrid(np.arange(n_u), np.arange(n_u), indexing="ij")
        tri = (blk[0].reshape(-1), blk[1].reshape(-1))  # full n_u × n_u blocks (H stays symmetric)
        # --- P ---
        P = _Pattern((n, n))
        self.P_ww = P.add(w_idx[:, None] + tri[0][None], w_idx[:, None] + tri[1][None])
        self.P_nn = P.add(x_idx[:, None] + tri[0][None], x_idx[:, None] + tri[1][None])
        qa = n_u + np.arange(n_a)
        self.P_qq = P.add(x_idx[:, None] + qa[None], x_idx[:, None] + qa[None])
        eta = n_u + n_a + np.arange(2)
        self.P_ee = P.add(x_idx[:, None] + eta[None], x_idx[:, None] + eta[None])  # optional W_pitch
        th = b.theta
        nu_c = np.arange(n_u)
        self.P_nt = P.add(x_idx[:, None] + nu_c[None], x_idx[:, None] + th)  # (ν_lin, θ) and (θ, ν_lin)
        self.P_tn = P.add(x_idx[:, None] + th, x_idx[:, None] + nu_c[None])
        self.P_tt = P.add(x_idx + th, x_idx + th)
        self.P_ss = P.add(b.n_stage_vars + np.arange(ns), b.n_stage_vars + np.arange(ns))
        self.P, self.P_perm = P.finish()
        self._P_tri = tri
        # --- A: dynamics rows i*n_x + k (i = 0..N−1) and the stability row ---
        m_eq = N * n_x + (1 if b.cfg.stability_constraint else 0)
        A = _Pattern((m_eq, n))
        rows = np.arange(N)[:, None] * n_x
        self.A_next = A.add(rows + np.arange(n_x)[None], x_idx[:, None] + np.arange(n_x)[None])  # +x_{i+1}
        # −A_d x_i for i ≥ 1: ν_lin and q_a identities, q_a ← δ v_a, η ← Φ_i
        r1 = rows[1:]
        xi = x_idx[:-1, None]
        self.A_nu = A.add(r1 + np.arange(n_u)[None], xi + np.arange(n_u)[None])
        self.A_qa = A.add(r1 + qa[None], xi + qa[None])
        self.A_qv = A.add(r1 + qa[None], xi + (2 + np.arange(n_a))[None])
        self.A_tt = A.add(r1 + th, xi + th)  # θ ← θ + δ ω
        self.A_tw = A.add(r1 + th, xi + 1)
        eta_r, eta_c = np.meshgrid(n_u + n_a + np.arange(2), n_u + n_a + np.arange(2), indexing="ij")
        self.A_eta = A.add(
            r1[:, :, None] + eta_r.reshape(-1)[None, None], xi[:, :, None] + eta_c.reshape(-1)[None, None]
        )
        # −(B_d Ψ̄_i) w_i: dense n_x × n_u
        br, bc = np.meshgrid(np.arange(n_x), np.arange(n_u), indexing="ij")
        self.A_w = A.add(
            rows[:, :, None] + br.reshape(-1)[None, None], w_idx[:, None, None] + bc.reshape(-1)[None, None]
        )
        if b.cfg.stability_constraint:
            self.A_stab = A.add(np.full(2, N * n_x), x_idx[-1] + n_u + n_a + np.arange(2))
        self.A, self.A_perm = A.finish()
        self.m_eq = m_eq
        # --- G (soft variant): x_{i,e} − s_q ≤ upper, −x_{i,e} − s_q ≤ −lower, i = 1..N ---
        self.G = None
        self.h_const = np.zeros(0)
        if soft and ns:
            G = _Pattern((0, n))
            g_rows, g_cols, g_vals, h = [], [], [], []
            r = 0
            for q, lim in enumerate(b.limits):
                for sign, bound in ((1.0, lim.upper), (-1.0, -lim.lower)):
                    if not np.isfinite(bound):
                        continue
                    stage_rows = r + np.arange(N)
                    g_rows += [stage_rows, stage_rows]
                    g_cols += [x_idx + lim.entry, np.full(N, b.n_stage_vars + q)]
                    g_vals += [np.full(N, sign), np.full(N, -1.0)]
                    h.append(np.full(N, bound))
                    r += N
            G.shape = (r, n)
            for rr, cc in zip(g_rows, g_cols):
                G.add(rr, cc)
            self.G, perm = G.finish()
            self.G.data[:] = np.concatenate(g_vals)[perm]
            self.h_const = np.concatenate(h)
        # --- bounds ---
        self.lb = np.full(n, -np.inf)
        self.ub = np.full(n, np.inf)
        if soft:
            self.lb[b.n_stage_vars :] = 0.0
        else:
            for lim in b.limits:
                self.lb[x_idx + lim.entry] = lim.lower
                self.ub[x_idx + lim.entry] = lim.upper


@dataclass(frozen=True)
class SparseProblem:
    """One step's sparse QP (hard variant, and the soft one built on demand) and how to read it.

    Attributes:
        qp: The QP with the slacks fixed at zero (state limits as bounds on the states).
        N, n_u: Horizon and size of u.
        Psi: Ψ̄_i per stage (u_i = Ψ̄_i w_i).
    """

    qp: QP
    N: int
    n_u: int
    Psi: np.ndarray
    builder: SparseQPBuilder
    values: dict

    @property
    def n_slack(self) -> int:
        """Number of slack variables of the soft state limits."""
        return len(self.builder.limits)

    @property
    def full_qp_size(self) -> int:
        """Number of variables of :meth:`full_qp`."""
        return self.builder.n_stage_vars + self.n_slack

    def full_qp(self) -> QP:
        """This step's QP with the slack variables (its own copy, built on demand)."""
        b = self.builder
        return b.qp_for(b.soft_variant or b.hard_variant, self.values, copy=True)

    def warm_start(self, U: np.ndarray) -> None:
        """No initial guess (PIQP is an interior-point method: it has no use for one)."""
        return None

    def inputs(self, x: np.ndarray) -> np.ndarray:
        """U (shape (N, n_u)) from a solution."""
        W = x[self.builder.w_idx[:, None] + np.arange(self.n_u)[None]]
        return np.einsum("kij,kj->ki", self.Psi, W)

    def slack(self, x: np.ndarray) -> np.ndarray:
        """The slacks of a solution (zeros when the hard variant was the answer)."""
        n0 = self.builder.n_stage_vars
        return x[n0:].copy() if x.size > n0 else np.zeros(self.n_slack)

    def solve(self, workspace: Workspace, warm_start: np.ndarray | None = None) -> tuple[QPResult, QP]:
        """Hard variant first; the soft one if a limit binds harder than its penalty allows.

        The bound multipliers of every quantity's rows (both sides, all stages) must sum to at
        most ρ₁: then (x*, s = 0) solves the soft QP (same argument as for the condensed QP).
        """
        b = self.builder
        result = workspace.solve(self.qp)
        if not b.limits:
            return result, self.qp
        if result.ok and result.z_box is not None:
            lam = np.abs(result.z_box)
            total = np.array([lam[b.x_idx + lim.entry].sum() for lim in b.limits])
            if np.all(total <= b.rho1):
                return type(result)(np.r_[result.x, np.zeros(len(b.limits))], result.status, y=result.y), self.qp
        soft = b.qp_for(b.soft_variant, self.values)
        return workspace.solve(soft), soft


class SparseQPBuilder:
    """Builds the sparse QP: the patterns once per variant, the values per step.

    Args:
        robot: The robot model.
        cfg: The controller configuration.
    """

    def __init__(self, robot: Robot, cfg: ISMPCConfig) -> None:
        self.cfg = cfg
        self.N = N = cfg.horizon
        self.n_u = n_u = robot.n_u
        self.n_a = n_a = robot.n_a
        self.n_x = n_x = n_u + n_a + 3
        self.theta = n_u + n_a + 2  # index of θ in x_i
        self.tau_limit = np.asarray(robot.tau_limit, dtype=float)
        self.n_stage_vars = N * (n_u + n_x)
        self.w_idx = np.r_[0, n_u + np.arange(N - 1) * (n_x + n_u) + n_x]
        self.x_idx = n_u + np.arange(N) * (n_x + n_u)  # x_i for i = 1..N
        self.limits = self._limits(robot, cfg)
        lim = cfg.state_limits
        self.rho1 = np.inf if lim is None else lim.slack_linear
        self.rho2 = 0.0 if lim is None else lim.slack_quadratic
        self.hard_variant = _Variant(self, soft=False)
        self.soft_variant = _Variant(self, soft=True) if self.limits else None
        self._lin = np.r_[0, 1, 3 : robot.nv]

    @staticmethod
    def _limits(robot: Robot, cfg: ISMPCConfig) -> list[_Limit]:
        """The limited quantities in the order of :func:`~wipmpc.ismpc.state_limits.limit_rows`."""
        lim = cfg.state_limits
        if lim is None:
            return []
        n_u = robot.n_u
        items = [("v", 0, -lim.v_max, lim.v_max), ("omega", 1, -lim.omega_max, lim.omega_max)]
        names = robot.actuated_names
        for a in range(robot.n_a):
            label = names[a] if a < len(names) else f"q_a{a}"
            items.append((f"{label} velocity", 2 + a, -lim.v_a_max[a], lim.v_a_max[a]))
            items.append((f"{label} position", n_u + a, lim.q_a_lower[a], lim.q_a_upper[a]))
        return [_Limit(n, e, float(lo), float(hi)) for n, e, lo, hi in items if np.isfinite(lo) or np.isfinite(hi)]

    def stability_row(
        self, model: HorizonModel, q: np.ndarray, nu: np.ndarray, tail: TerminalPitch
    ) -> tuple[np.ndarray, float]:
        """Eq. (13) over U on the paper's pitch model (the fallback's projection; the QP keeps it as a state row)."""
        return stability_row(model, np.array([q[3], nu[2]]), tail)

    def build(self, s: StageData) -> SparseProblem:
        """The QP of this step (hard variant).

        Its arrays may be the builder's buffers, overwritten by the next call (copy what you keep).
        """
        cfg, N, n_u, n_a, n_x = self.cfg, self.N, self.n_u, self.n_a, self.n_x
        dt = cfg.delta_p
        m = s.model
        q, nu = s.q, s.nu
        Psi = np.linalg.inv(m.Psi_inv)
        W_u = cfg.W_u
        values: dict[str, np.ndarray] = {"Psi": Psi}
        # cost: ‖Ψ w‖²_{W_u}
        values["P_ww"] = np.matmul(Psi.transpose(0, 2, 1), Psi * W_u[None, :, None])
        if s.rho > 0 and s.u_bar is not None:  # trust region ρ ‖Ψ w − ū‖²_{W_u} (:mod:`trust_region`)
            values["c_w"] = -s.rho * np.einsum("kji,kj->ki", Psi, W_u * s.u_bar)
            values["P_ww"] *= 1.0 + s.rho
        if s.u_ref is not None:  # L_u about u_r, ‖Ψ w − u_r‖²_{W_u} (``reference_feedforward``, :mod:`feedforward`)
            c_ref = -np.einsum("kji,kj->ki", Psi, W_u * s.u_ref)
            values["c_w"] = values["c_w"] + c_ref if "c_w" in values else c_ref
        # L_r on ν_lin_i (i = 1..N), plus W_v on v_a (i = 1..N−1)
        J = s.J
        J_lin = J[:, :, self._lin]
        W = cfg.W_r
        WJ = J_lin * W[None, :, None]
        P_nn = np.matmul(J_lin.transpose(0, 2, 1), WJ)
        va = 2 + np.arange(n_a)
        P_nn[:-1, va, va] += cfg.W_v
        values["P_nn"] = P_nn
        values["P_qq"] = np.vstack([np.tile(cfg.W_p, (N - 1, 1)), np.zeros((1, n_a))])
        b_r = s.r_d_dot + cfg.K * (s.r_d - s.h) - J[:, :, 2] * s.v_phi_bar[:, None]  # eq. (16), v_φ from aux
        c_nu = -np.einsum("rmk,rm->rk", WJ, b_r)
        if s.heading is not None:  # L_θ on ω_i (:mod:`heading`)
            P_nn[:, 1, 1] += s.heading[0]
            c_nu[:, 1] -= s.heading[0] * s.heading[1]
        c_qa = np.vstack([np.tile(-cfg.W_p * cfg.q_a_preferred, (N - 1, 1)), np.zeros((1, n_a))])
        if s.J_theta is not None:  # heading part j_i (θ_i − θ̄_i) of the task velocity
            Wj = s.J_theta * W[None, :]
            b_r = b_r + s.J_theta * s.theta_bar[:, None]
            c_nu = -np.einsum("rmk,rm->rk", WJ, b_r)
            values["P_nt"] = np.einsum("rmk,rm->rk", J_lin, Wj)
            values["P_tt"] = np.einsum("rm,rm->r", s.J_theta, Wj)
            c_th = -np.einsum("rm,rm->r", Wj, b_r)
            if s.heading is not None:
                c_nu[:, 1] -= s.heading[0] * s.heading[1]
        else:
            values["P_nt"] = np.zeros((N, n_u))
            values["P_tt"] = np.zeros(N)
            c_th = np.zeros(N)
        # optional pitch regulation ‖η_i − η*‖²_{W_pitch}, i = 1..N (a baseline, not the paper's cost)
        w_eta = np.broadcast_to(np.asarray(cfg.W_pitch, dtype=float), (2,))
        values["P_ee"] = np.tile(w_eta, (N, 1))
        c_eta = np.tile(-w_eta * s.tail.eta_star, (N, 1))
        values["c_x"] = np.hstack([c_nu, c_qa, c_eta, c_th[:, None]])
        # dynamics: B_d Ψ̄_i with B_d = [δ I; δ²/2 (0 | I); Γ_i B_i]
        Bd = np.zeros((N, n_x, n_u))
        Bd[:, np.arange(n_u), np.arange(n_u)] = dt
        Bd[:, n_u + np.arange(n_a), 2 + np.arange(n_a)] = 0.5 * dt * dt
        Bd[:, n_u + n_a : n_u + n_a + 2, :] = m.Gamma @ m.B
        Bd[:, self.theta, 1] = 0.5 * dt * dt
        values["BdPsi"] = Bd @ Psi
        values["Phi"] = m.Phi
        # right-hand sides: Γ_i f̄_i, and A_d x_0 for i = 0
        rhs = np.zeros((N, n_x))
        rhs[:, n_u + n_a : n_u + n_a + 2] = np.einsum("kij,kj->ki", m.Gamma, m.f_bar)
        nu_lin0 = np.r_[nu[:2], nu[3:]]
        rhs[0, :n_u] += nu_lin0
        rhs[0, n_u : n_u + n_a] += q[4:] + dt * nu[3:]
        rhs[0, n_u + n_a : n_u + n_a + 2] += m.Phi[0] @ np.array([q[3], nu[2]])
        rhs[0, self.theta] += q[2] + dt * nu[1]
        b_eq = rhs.reshape(-1)
        if cfg.stability_constraint:
            b_eq = np.r_[b_eq, s.tail.eta_u_target]  # eq. (13)
        values["b_eq"] = b_eq
        values["w_tail"] = s.tail.w
        values["lb_w"] = (m.Psi_inv_alpha - self.tau_limit).reshape(-1)  # eq. (15)
        values["ub_w"] = (m.Psi_inv_alpha + self.tau_limit).reshape(-1)
        qp = self.qp_for(self.hard_variant, values)
        return SparseProblem(qp=qp, N=N, n_u=n_u, Psi=Psi, builder=self, values=values)

    def qp_for(self, v: _Variant, values: dict, copy: bool = False) -> QP:
        """Scatters the step's values into a variant's patterns (into new matrices if ``copy``)."""
        N, n_u = self.N, self.n_u
        tri = v._P_tri
        ns = v.n - self.n_stage_vars
        pv = np.empty(v.P_perm.size)
        pv[v.P_ww] = values["P_ww"][:, tri[0], tri[1]].reshape(-1)
        pv[v.P_nn] = values["P_nn"][:, tri[0], tri[1]].reshape(-1)
        pv[v.P_qq] = values["P_qq"].reshape(-1)
        pv[v.P_ee] = values["P_ee"].reshape(-1)
        pv[v.P_nt] = values["P_nt"].reshape(-1)
        pv[v.P_tn] = values["P_nt"].reshape(-1)
        pv[v.P_tt] = values["P_tt"]
        pv[v.P_ss] = 2.0 * self.rho2
        P = v.P.copy() if copy else v.P
        P.data[:] = pv[v.P_perm]
        av = np.empty(v.A_perm.size)
        av[v.A_next] = 1.0
        av[v.A_nu] = -1.0
        av[v.A_qa] = -1.0
        av[v.A_qv] = -self.cfg.delta_p
        av[v.A_tt] = -1.0
        av[v.A_tw] = -self.cfg.delta_p
        av[v.A_eta] = -values["Phi"][1:].reshape(-1)
        av[v.A_w] = -values["BdPsi"].reshape(-1)
        if self.cfg.stability_constraint:
            av[v.A_stab] = values["w_tail"]
        A = v.A.copy() if copy else v.A
        A.data[:] = av[v.A_perm]
        c = np.zeros(v.n)
        c[self.x_idx[:, None] + np.arange(self.n_x)[None]] = values["c_x"]
        if ns:
            c[self.n_stage_vars :] = self.rho1
        lb, ub = v.lb.copy(), v.ub.copy()
        w_cols = self.w_idx[:, None] + np.arange(n_u)[None]
        if "c_w" in values:
            c[w_cols] = values["c_w"]
        lb[w_cols] = values["lb_w"].reshape(N, n_u)
        ub[w_cols] = values["ub_w"].reshape(N, n_u)
        return QP(
            H=P,
            g=c,
            G=v.G,
            h=None if v.G is None else v.h_const,
            A=A,
            b=values["b_eq"],
            lb=lb,
            ub=ub,
        )
