"""The condensed IS-MPC QP of Sect. IV-D: built once per controller, updated per step.

Decision variables are the inputs U = (u^k, ..., u^{k+N−1}), or, for backends with native simple
bounds, the equivalent w_i = Ψ̄_i⁻¹ u_i (so u_i = Ψ̄_i w_i): with the block-diagonal
D = diag(Ψ̄_0, ..., Ψ̄_{N−1}) the QP maps as H_w = DᵀHD, g_w = Dᵀg, A_w = A D, C_w = C D, and the
torque rows (15) become the bounds Ψ̄⁻¹ᾱ − τ_M ≤ w ≤ Ψ̄⁻¹ᾱ + τ_M (w_i − Ψ̄_i⁻¹ᾱ_i is the torque).
The soft state limits (:mod:`state_limits`) are rows over the same variables plus slacks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse

from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.cost import CondensedCost, lower_sum
from wipmpc.ismpc.feedforward import add_reference_inputs
from wipmpc.ismpc.heading import heading_cost
from wipmpc.ismpc.joint_stops import pinned_rows
from wipmpc.ismpc.pitch_cost import pitch_cost
from wipmpc.ismpc.prediction import CouplingMap, HorizonModel
from wipmpc.ismpc.qp import QP, SoftRows, solve_with_soft_rows, with_soft_rows
from wipmpc.ismpc.stability import TerminalPitch, stability_row
from wipmpc.ismpc.state_limits import LimitRowsBuilder
from wipmpc.ismpc.trust_region import add_trust_region
from wipmpc.jit import kernel

if TYPE_CHECKING:
    from wipmpc.solvers.registry import QPResult, Workspace

_NO_ROW = 1e9  # the right-hand side of a dropped torque row [N·m]: never active (a finite number for every backend)


@dataclass(frozen=True)
class StageData:
    """What the QP needs from the linearization and the task, stage by stage.

    Attributes:
        model: Eq. (9) along the auxiliary trajectory.
        tail: Eqs. (10)-(12).
        J, h: Task Jacobians and values at q̄^{k+i}, i = 1..N.
        v_phi_bar: v̄_φ^{k+i}, i = 1..N.
        r_d, r_d_dot: Reference at t_{k+i}, i = 1..N.
        q, nu: The current state x^k.
        u_bar: The auxiliary inputs ū^{k+i} (eq. 8), the centre of the optional trust region.
        rho: Its weight ρ (0: none; :mod:`wipmpc.ismpc.trust_region`).
        heading: (w, ω_r) per stage of the heading-aware term L_θ (:mod:`wipmpc.ismpc.heading`), or None.
        q_bar, nu_bar: x̄^{k+i}, i = 0..N−1, about which ``model.dtau_dqa`` linearizes the torque
            rows in the state (``torque_configuration``), or None.
        J_theta: ∂(J ν̄)/∂θ at (q̄^{k+i}, ν̄^{k+i}), shape (N, m), with ``theta_bar`` = θ̄^{k+i}: the
            heading part of the linearized task velocity (``heading_linearization``), or None.
        u_ref: u_r^{k+i}, i = 0..N−1, the inputs the reference needs, about which L_u is measured
            (``reference_feedforward``, :mod:`wipmpc.ismpc.feedforward`), or None (about zero).
        held: Per arm joint, +1 / −1 while it rests on its lower / upper stop, 0 when free, or None
            (:mod:`wipmpc.ismpc.joint_stops`): its input fixed at zero over the horizon and its
            torque row (15) on the stop's side dropped.
    """

    model: HorizonModel
    tail: TerminalPitch
    J: np.ndarray
    h: np.ndarray
    v_phi_bar: np.ndarray
    r_d: np.ndarray
    r_d_dot: np.ndarray
    q: np.ndarray
    nu: np.ndarray
    u_bar: np.ndarray | None = None
    rho: float = 0.0
    heading: tuple[np.ndarray, np.ndarray] | None = None
    J_theta: np.ndarray | None = None
    theta_bar: np.ndarray | None = None
    q_bar: np.ndarray | None = None
    q_a_preferred: np.ndarray | None = None
    nu_bar: np.ndarray | None = None
    u_ref: np.ndarray | None = None
    held: np.ndarray | None = None


@dataclass(frozen=True)
class _InputsQP:
    """The ingredients of the QP over (U, s), kept to build it only when somebody asks."""

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray | None
    b: np.ndarray | None
    Psi_inv: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    soft: SoftRows | None
    T: np.ndarray | None = None  # the torque rows' map when not block-diagonal: its CSR data (pattern T_pattern)
    T_pattern: tuple[np.ndarray, np.ndarray] | None = None  # (indices, indptr) of T's CSR pattern

    def build(self) -> QP:
        N, n_u, _ = self.Psi_inv.shape
        if self.T is not None:
            D_inv = scipy.sparse.csr_matrix((self.T, *self.T_pattern), shape=(N * n_u, N * n_u)).toarray()
        else:
            D_inv = np.zeros((N, n_u, N, n_u))
            idx = np.arange(N)
            D_inv[idx, :, idx, :] = self.Psi_inv
            D_inv = D_inv.reshape(N * n_u, N * n_u)
        qp = QP(
            H=self.H,
            g=self.g,
            G=np.vstack([D_inv, -D_inv]),
            h=np.concatenate([self.upper, -self.lower]),
            A=self.A,
            b=self.b,
        )
        if self.soft is None:
            return qp
        s = self.soft
        return with_soft_rows(qp, np.asarray(s.C), s.P, s.d, s.rho1, s.rho2)


@dataclass(frozen=True)
class CondensedProblem:
    """One step's condensed QP and how to read the inputs off its solution.

    Attributes:
        qp: The QP with the soft rows made hard (its last rows, from ``m_hard`` on), which is
            what is solved first (see :func:`solve_with_soft_rows`).
        soft: The soft state-limit rows, or None.
        m_hard: Number of rows of ``qp.G`` that are not soft rows.
        Psi: Ψ̄_i per stage when the variables are w (u_i = Ψ̄_i w_i), else None (variables U).
        N, n_u: Horizon and size of u.
    """

    qp: QP
    soft: SoftRows | None
    m_hard: int
    Psi: np.ndarray | None
    N: int
    n_u: int
    inputs_qp: _InputsQP

    def full_qp(self) -> QP:
        """This step's QP over (U, slacks) in the layout of the reference path (built on demand)."""
        return self.inputs_qp.build()

    @property
    def n_slack(self) -> int:
        """Number of slack variables of the soft rows."""
        return 0 if self.soft is None else self.soft.n_slack

    def inputs(self, x: np.ndarray) -> np.ndarray:
        """U (shape (N, n_u)) from the first N·n_u entries of a solution."""
        W = x[: self.N * self.n_u].reshape(self.N, self.n_u)
        if self.Psi is None:
            return W.copy()
        return np.einsum("kij,kj->ki", self.Psi, W)

    def slack(self, x: np.ndarray) -> np.ndarray:
        """The slacks of a solution."""
        return x[self.N * self.n_u :].copy()

    def solve(self, workspace: Workspace, warm_start: np.ndarray | None = None) -> tuple[QPResult, QP]:
        """Solves with the soft rows (see :func:`solve_with_soft_rows`); returns the result and the QP.

        An opaque workspace (a user's backend function) gets :meth:`full_qp`, as on the reference path.
        """
        if workspace.capabilities.opaque:
            full = self.full_qp()
            warm = None if warm_start is None else np.r_[self._in_inputs(warm_start), np.zeros(self.n_slack)]
            return workspace.solve(full, warm), full
        return solve_with_soft_rows(workspace, self.qp, self.soft, self.m_hard, warm_start)

    def warm_start(self, U: np.ndarray) -> np.ndarray:
        """An initial guess in this QP's variables (without slacks) from inputs U (N, n_u)."""
        if self.Psi is None:
            return U.reshape(-1).copy()
        return np.einsum("kij,kj->ki", self.inputs_qp.Psi_inv, U).reshape(-1)

    def _in_inputs(self, x: np.ndarray) -> np.ndarray:
        """The U part of a guess in this QP's variables."""
        return x if self.Psi is None else self.inputs(x).reshape(-1)


class CondensedQPBuilder:
    """Builds the condensed QP; constant parts (L_u, L_a Hessians, state-limit rows) once.

    Args:
        n_u: Size of u.
        nq, nv: Sizes of q and ν.
        tau_limit: τ_M [N·m].
        cfg: The controller configuration.
        bounds: Whether to use the w-variables (torque rows as bounds).
        actuated_names: Joint names (slack names of the state limits).
    """

    def __init__(
        self,
        n_u: int,
        nq: int,
        nv: int,
        tau_limit: np.ndarray,
        cfg: ISMPCConfig,
        bounds: bool,
        actuated_names: tuple[str, ...] = (),
    ) -> None:
        self.cfg = cfg
        self.N, self.n_u = cfg.horizon, n_u
        self.tau_limit = np.asarray(tau_limit, dtype=float)
        self.bounds = bounds
        self.cost = CondensedCost(cfg.horizon, n_u, cfg)
        self.limits = None
        if cfg.state_limits is not None:
            self.limits = LimitRowsBuilder(cfg.state_limits, cfg.horizon, cfg.delta_p, nq, nv, actuated_names)
            if self.limits.n_slack == 0:
                self.limits = None
        idx = np.arange(self.N)
        self._diag = (idx, slice(None), idx, slice(None))
        self._nu_lin = np.r_[0, 1, 3:nv]  # (v, ω, v_a) in ν
        self.coupling = CouplingMap(self.N, cfg.delta_p, n_u - 2) if cfg.pitch_coupling else None
        n = self.N * n_u
        self.torque_configuration = cfg.torque_configuration
        if self.torque_configuration:
            if bounds:
                raise ValueError("torque_configuration needs the torque limits as rows (bounds=False)")
            dt = cfg.delta_p
            N = self.N
            self._Wq = lower_sum(N, dt * dt * (np.arange(N + 1) - 0.5))  # q_a^{k+i} weight of u_a^{k+j}
            n_a = n_u - 2
            nz = 1 + n_a + nv
            Z = np.zeros((N, nz, N, n_u))  # z^{k+i} = Z_i U + z_0^{k+i}, z = (φ, q_a, v, ω, v_φ, v_a)
            S1 = lower_sum(N, np.full(N + 1, dt))  # ν_lin^{k+i} weight of u^{k+j}
            for a in range(n_a):
                Z[:, 1 + a, :, 2 + a] = self._Wq
                Z[:, 1 + n_a + 3 + a, :, 2 + a] = S1
            Z[:, 1 + n_a, :, 0] = S1  # v
            Z[:, 1 + n_a + 1, :, 1] = S1  # ω
            self._Z = Z.reshape(N, nz, N * n_u)
            self._z0 = np.zeros((N, nz))
            self._z_cols = np.array([c for c in range(nz) if c not in (0, 3 + n_a)])  # z without (φ, v_φ)
            self._Z_cols = np.ascontiguousarray(self._Z[:, self._z_cols])  # constant
            mask = np.zeros((N, n_u, N, n_u), dtype=bool)  # T's pattern (see below)
            for i_ in range(N):
                mask[i_, :, i_, :] = True
                mask[i_, :, :i_, :] = True
            # T = D Z + blockdiag(Ψ̄⁻¹) on its pattern, in CSR's data order (row-major over (i, a), (j, b)):
            # entry (i, a, j, b) is D_i[a, ν_b] S1[i, j] + D_i[a, q_{b−2}] Wq[i, j] (Z's two patterns,
            # the second for the arm inputs b ≥ 2 only), Ψ̄_i⁻¹[a, b] in the blocks j = i (Z_i's are zero)
            si, sa, sj, sb = np.unravel_index(np.flatnonzero(mask.reshape(-1)), mask.shape)
            nd = len(self._z_cols)  # D = dtau_dqa[:, :, z_cols]: columns q_a (n_a), then ν_lin (n_u)
            arm = sb >= 2
            self._T_S1 = S1[si, sj]
            self._T_Wq = np.where(arm, self._Wq[si, sj], 0.0)
            self._T_nu = ((si * n_u + sa) * nd + n_a + sb).astype(np.int64)  # flat indices into D
            self._T_q = ((si * n_u + sa) * nd + np.where(arm, sb - 2, 0)).astype(np.int64)
            self._T_diag = np.flatnonzero(si == sj)  # in (i, a, b) order: Ψ̄⁻¹ raveled
            self._stage_i = np.arange(N)
        if not bounds and self.torque_configuration:
            # G = [T; −T; C], T lower block-triangular (row (i, a) holds stages j ≤ i)
            rows_nnz = np.concatenate([np.full(n_u, (i_ + 1) * n_u) for i_ in range(self.N)])
            cols = np.concatenate([np.arange((i_ + 1) * n_u) for i_ in range(self.N) for a in range(n_u)])
            C = None if self.limits is None else scipy.sparse.csr_matrix(self.limits.C)
            indices = [cols, cols] + ([] if C is None else [C.indices])
            counts = [rows_nnz, rows_nnz] + ([] if C is None else [np.diff(C.indptr)])
            nnz_t = int(rows_nnz.sum())
            data = [np.zeros(2 * nnz_t)] + ([] if C is None else [C.data])
            indptr = np.r_[0, np.cumsum(np.concatenate(counts))]
            m = 2 * n + (0 if C is None else C.shape[0])
            self._G = scipy.sparse.csr_matrix((np.concatenate(data), np.concatenate(indices), indptr), shape=(m, n))
            self._nnz_torque = nnz_t
            self._split_rows()
        elif not bounds:
            # G = [D⁻¹; −D⁻¹; C] as CSR with a fixed pattern: D⁻¹'s row (i, a) holds Ψ̄_i⁻¹[a, :] at
            # the columns of stage i, so its data are Ψ̄⁻¹ raveled; the rows C are constant.
            cols = (np.arange(self.N)[:, None, None] * n_u + np.arange(n_u)[None, None, :]).repeat(n_u, 1)
            C = None if self.limits is None else scipy.sparse.csr_matrix(self.limits.C)
            indices = [cols.reshape(-1), cols.reshape(-1)] + ([] if C is None else [C.indices])
            counts = [np.full(2 * n, n_u)] + ([] if C is None else [np.diff(C.indptr)])
            data = [np.zeros(2 * n * n_u)] + ([] if C is None else [C.data])
            indptr = np.r_[0, np.cumsum(np.concatenate(counts))]
            m = 2 * n + (0 if C is None else C.shape[0])
            self._G = scipy.sparse.csr_matrix((np.concatenate(data), np.concatenate(indices), indptr), shape=(m, n))
            self._nnz_torque = n * n_u
            self._split_rows()

    def _split_rows(self) -> None:
        """G's fixed pattern for :meth:`_G_times` (its data are written in place each step)."""
        G = self._G
        self._G_indices = G.indices.astype(np.int64)
        self._G_indptr = G.indptr.astype(np.int64)

    def _G_times(self, x: np.ndarray) -> np.ndarray:
        """G x for G = [T; −T; C], a compiled CSR product on G's own data: T x once, negated for −T."""
        G = self._G
        out = np.empty(G.shape[0])
        _csr_times(G.data, self._G_indices, self._G_indptr, np.asarray(x, dtype=float), G.shape[1], out)
        return out

    def stability_row(
        self, model: HorizonModel, q: np.ndarray, nu: np.ndarray, tail: TerminalPitch
    ) -> tuple[np.ndarray, float]:
        """Eq. (13) on this builder's pitch model (the paper's, or the coupled one)."""
        z_affine = None if self.coupling is None else (self.coupling.offset(q, nu), self.coupling.Zu)
        return stability_row(model, np.array([q[3], nu[2]]), tail, z_affine)

    def build(self, s: StageData) -> CondensedProblem:
        """The QP of this step.

        Its arrays may be the builder's buffers, overwritten by the next call (copy what you keep).
        """
        cfg, N, n_u = self.cfg, self.N, self.n_u
        n = N * n_u
        q, nu = s.q, s.nu
        heading_lin = None if s.J_theta is None else (s.J_theta, q[2] - s.theta_bar)
        H, g = self.cost.update(
            s.J, s.h, s.v_phi_bar, s.r_d, s.r_d_dot, nu[self._nu_lin], q[4:], nu[3:], heading_lin, s.q_a_preferred
        )
        add_trust_region(H, g, s.u_bar, cfg.W_u, s.rho)
        add_reference_inputs(g, s.u_ref, cfg.W_u)  # L_u about u_r (reference_feedforward)
        if s.heading is not None:
            H_t, g_t = heading_cost(float(nu[1]), s.heading[0], s.heading[1], N, n_u, cfg.delta_p)
            H += H_t
            g += g_t
        if cfg.W_pitch > 0:  # optional pitch regulation (a baseline, not the paper's cost)
            H_p, g_p = pitch_cost(s.model, np.array([q[3], nu[2]]), s.tail.eta_star, cfg.W_pitch)
            H += H_p
            g += g_p
        A = b = None
        if cfg.stability_constraint:
            row, rhs = self.stability_row(s.model, q, nu, s.tail)  # eq. (13)
            A, b = row[None, :], np.array([rhs])
        Psi_inv, Psi_inv_alpha = s.model.Psi_inv, s.model.Psi_inv_alpha
        T = None
        if self.torque_configuration and s.model.dtau_dqa is not None:
            T, offset = self._torque_configuration_rows(s)
            Psi_inv_alpha = Psi_inv_alpha - offset  # τ_i = T_i U − (Ψ̄⁻¹ᾱ_i − offset_i)
        upper = (Psi_inv_alpha + self.tau_limit).reshape(-1)  # eq. (15)
        lower = (Psi_inv_alpha - self.tau_limit).reshape(-1)
        if s.held is not None and s.held.any():  # joints on a stop: u_j = 0, no row (15) on the stop's side
            up, low = upper.reshape(N, n_u)[:, 2:], lower.reshape(N, n_u)[:, 2:]  # views
            up[:, s.held > 0] = _NO_ROW  # λ_j ≥ 0 gives the rest (joint_stops)
            low[:, s.held < 0] = -_NO_ROW
            pins = pinned_rows(s.held, N, n_u)
            A = pins if A is None else np.vstack([A, pins])
            b = np.zeros(pins.shape[0]) if b is None else np.concatenate([b, np.zeros(pins.shape[0])])
        soft = None
        d = None
        if self.limits is not None:
            lim = cfg.state_limits
            d = self.limits.rhs(q, nu)
        if not self.bounds:
            # G = [D⁻¹; −D⁻¹; C]: only the data of D⁻¹ change
            G = self._G
            nnz = self._nnz_torque
            G.data[:nnz] = Psi_inv.reshape(-1) if T is None else T
            np.negative(G.data[:nnz], out=G.data[nnz : 2 * nnz])
            h = np.concatenate([upper, -lower] if d is None else [upper, -lower, d])
            if d is not None:
                soft = SoftRows(self.limits.C, self.limits.P, d, lim.slack_linear, lim.slack_quadratic)
            qp = QP(H=H, g=g, G=G, h=h, A=A, b=b, G_times=self._G_times)
            pattern = None if T is None else (G.indices[:nnz], G.indptr[: n + 1])
            inputs_qp = _InputsQP(H, g, A, b, Psi_inv, upper, lower, soft, T, pattern)
            return CondensedProblem(qp=qp, soft=soft, m_hard=2 * n, Psi=None, N=N, n_u=n_u, inputs_qp=inputs_qp)
        # w-variables: u_i = Ψ̄_i w_i
        soft_U = None
        if d is not None:
            soft_U = SoftRows(self.limits.C, self.limits.P, d, lim.slack_linear, lim.slack_quadratic)
        inputs_qp = _InputsQP(H, g, A, b, Psi_inv, upper, lower, soft_U)
        Psi = np.linalg.inv(Psi_inv)
        H4 = H.reshape(N, n_u, N, n_u).transpose(0, 2, 1, 3)  # (i, j) blocks
        H_w = np.matmul(np.matmul(Psi.transpose(0, 2, 1)[:, None], H4), Psi[None, :])
        H_w = H_w.transpose(0, 2, 1, 3).reshape(n, n)
        H_w = 0.5 * (H_w + H_w.T)
        g_w = np.einsum("kji,kj->ki", Psi, g.reshape(N, n_u)).reshape(-1)
        if A is not None:
            A = np.einsum("mkj,kji->mki", A.reshape(-1, N, n_u), Psi).reshape(A.shape[0], -1)
        G = h = None
        if d is not None:
            C = self.limits.C
            G = np.matmul(C.reshape(-1, N, n_u).transpose(1, 0, 2), Psi).transpose(1, 0, 2).reshape(C.shape)
            h = d
            soft = SoftRows(G, self.limits.P, d, lim.slack_linear, lim.slack_quadratic)
        qp = QP(H=H_w, g=g_w, G=G, h=h, A=A, b=b, lb=lower, ub=upper)
        return CondensedProblem(qp=qp, soft=soft, m_hard=0, Psi=Psi, N=N, n_u=n_u, inputs_qp=inputs_qp)

    def _torque_configuration_rows(self, s: StageData) -> tuple[np.ndarray, np.ndarray]:
        """The torque rows (15) linearized in the state too: τ_i = T_i U − Ψ̄⁻¹ᾱ_i + offset_i.

        τ_i ≈ Ψ̄_i⁻¹ u_i − Ψ̄_i⁻¹ᾱ_i + D_i (z^{k+i} − z̄^{k+i}), z = (q_a, v, ω, v_a), D_i = ∂τ/∂z at
        stage i, for every joint: the wheels' rows too, where joint damping makes the torque a
        stage needs depend on the wheel speed the plan gives it (without them, modelled wheel
        damping of 2 N·m·s/rad fell on helix), with z^{k+i} = Z_i U + z_0^{k+i} affine in U through the held inputs
        (q_a^{k+i} = q_a^k + i δ v_a^k + δ² Σ_{j<i} (i − j − ½) u_a^{k+j}, ν_lin^{k+i} = ν_lin^k + δ Σ_{j<i} u^{k+j}).
        Returns T on its pattern (lower block-triangular, CSR data order) and
        offset_i = D_i (z_0^{k+i} − z̄^{k+i}), shape (N, n_u).
        """
        N, n_u = self.N, self.n_u
        n_a = n_u - 2
        m = s.model
        # z without the pitch (φ, v_φ): through (9) its
        # open-loop response grows like the unstable mode along the horizon, and those rows made the
        # QP ill-conditioned (DAQP's solution 4e-3 N·m outside them) for 1-2 mm on helix × 1.3
        cols = self._z_cols
        D = m.dtau_dqa[:, :, cols]  # (N, n_u, nz − 2)
        z0 = self._z0
        i = self._stage_i
        z0[:, 1 : 1 + n_a] = s.q[None, 4:] + (i * self.cfg.delta_p)[:, None] * s.nu[None, 3:]
        z0[:, 1 + n_a :] = s.nu[None, :]
        zbar = np.concatenate([s.q_bar[:, 3:4], s.q_bar[:, 4:], s.nu_bar], axis=1)
        T = np.empty(self._T_nu.size)  # a fresh array: the QP keeps it
        _gather_torque_rows(D.reshape(-1), self._T_nu, self._T_S1, self._T_q, self._T_Wq, T)
        T[self._T_diag] = m.Psi_inv.reshape(-1)
        offset = np.zeros((N, n_u))
        offset[:] = (D @ (z0 - zbar)[:, cols, None])[:, :, 0]
        return T, offset


@kernel("void(f8[:], i8[:], i8[:], f8[:], i8, f8[:])")
def _csr_times(data, indices, indptr, x, n, out):
    """out = G x for G = [T; −T; C] in CSR form (data, indices, indptr), T of n rows."""
    for r in range(n):
        acc = 0.0
        for k in range(indptr[r], indptr[r + 1]):
            acc += data[k] * x[indices[k]]
        out[r] = acc
        out[n + r] = -acc
    for r in range(2 * n, out.size):
        acc = 0.0
        for k in range(indptr[r], indptr[r + 1]):
            acc += data[k] * x[indices[k]]
        out[r] = acc


@kernel("void(f8[:], i8[:], f8[:], i8[:], f8[:], f8[:])")
def _gather_torque_rows(D, i_nu, S1, i_q, Wq, T):
    """T = D[i_nu] S1 + D[i_q] Wq entrywise: the torque rows' data through the held inputs (D raveled)."""
    for k in range(T.size):
        T[k] = D[i_nu[k]] * S1[k] + D[i_q[k]] * Wq[k]
