"""Partial feedback linearization, eqs. (4)-(6), and the linearized pitch dynamics of eq. (9).

Rows (v, ω, v_a) of eq. (2) read (v̇, ω̇, v̇_a) = α(x) + Ψ(x) τ (4); the input transformation
τ = Ψ⁻¹(u − α) (5) makes them u; what is left is the pitch η = (φ, v_φ) with
η̇ = f_η(x, u) = (v_φ, r + S Ψ⁻¹ (u − α)) (6).

Computationally the pitch acceleration follows from the one combination of eq. (2) that no torque
enters: E has a one-dimensional left null space spanned by n (nᵀE = 0; for eq. (3)
n ∝ (R, 0, 1, 0)), so nᵀ(M ν̇ + c) = 0 gives v̇_φ as an affine function of u. Both routes are the
same function (a test checks it); the null-space one needs no inverse of M or Ψ.

Two terms extend eq. (2) to M ν̇ + c + c_f = E τ + w: the URDF's joint damping and friction c_f(ν)
(:mod:`wipmpc.robot.joint_dynamics`, when the joint map models it) and a constant generalized
disturbance force w that the controller's estimator sets every step (:meth:`PitchDynamics.set_disturbance`,
:mod:`wipmpc.ismpc.estimator`). Both enter every evaluation below through c ← c + c_f − w, so
α, f̄_η, φ* and the torque map (15) all compensate them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wipmpc.dynamics.reduced_model import actuation_matrix, dynamics_terms
from wipmpc.jit import kernel
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import JointFriction

#: Largest lean of φ* away from the gravity-only equilibrium that a disturbance estimate may ask for [rad].
MAX_LEAN_RAD = np.pi / 4
_SIN_MAX_LEAN = math.sin(MAX_LEAN_RAD)


@dataclass(frozen=True)
class FLTerms:
    """Terms of eq. (4) and of the pitch field f_η at one state.

    Attributes:
        alpha: α(x), shape (2 + n_a,).
        Psi: Ψ(x), shape (2 + n_a, 2 + n_a).
        r: Drift of the pitch acceleration (row v_φ of −M⁻¹c).
        S: Input row of the pitch acceleration (row v_φ of M⁻¹E), shape (2 + n_a,).
    """

    alpha: np.ndarray
    Psi: np.ndarray
    r: float
    S: np.ndarray


def actuated_rows(n_a: int) -> np.ndarray:
    """Indices of (v, ω, v_a) in ν: the rows that eq. (4) linearizes."""
    return np.r_[0, 1, 3 : 3 + n_a]


def fl_terms(robot: Robot, data: object, q: np.ndarray, nu: np.ndarray) -> FLTerms:
    """α, Ψ, r, S of eqs. (4) and (6), straight from their definition (reference implementation)."""
    M, c = dynamics_terms(robot, data, q, nu)
    E = actuation_matrix(robot)
    Minv = np.linalg.inv(M)
    drift = -Minv @ c
    gain = Minv @ E
    rows = actuated_rows(robot.n_a)
    return FLTerms(alpha=drift[rows], Psi=gain[rows], r=float(drift[2]), S=gain[2])


def torque_from_input(fl: FLTerms, u: np.ndarray) -> np.ndarray:
    """τ = Ψ⁻¹ (u − α), eqs. (5) and (17)."""
    return np.linalg.solve(fl.Psi, u - fl.alpha)


def f_eta(fl: FLTerms, v_phi: float, u: np.ndarray) -> np.ndarray:
    """η̇ = f_η(x, u) = (v_φ, r + S Ψ⁻¹ (u − α)), the pitch field of eq. (6)."""
    return np.array([v_phi, fl.r + fl.S @ np.linalg.solve(fl.Psi, u - fl.alpha)])


@dataclass(frozen=True)
class PitchLinearization:
    """Eq. (9) at one auxiliary sample: η̇ ≈ A_η η + B_η u + f̄_η, and the torque map there.

    Attributes:
        A: ∂f_η/∂η, shape (2, 2).
        B: ∂f_η/∂u, shape (2, 2 + n_a).
        f_value: f_η(x̄, ū), shape (2,).
        f_bar: f̄_η = f_η(x̄, ū) − A η̄ − B ū, shape (2,).
        Psi_inv: Ψ⁻¹(x̄), shape (2 + n_a, 2 + n_a).
        Psi_inv_alpha: Ψ⁻¹(x̄) α(x̄), shape (2 + n_a,) — so τ = Ψ⁻¹ u − Ψ⁻¹ α, eq. (15).
    """

    A: np.ndarray
    B: np.ndarray
    f_value: np.ndarray
    f_bar: np.ndarray
    Psi_inv: np.ndarray
    Psi_inv_alpha: np.ndarray


class PitchDynamics:
    """Evaluates f_η, its Jacobians (eq. 9) and the torque map with Pinocchio.

    Holds its own ``pinocchio.Data`` (one instance per thread).
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.data = robot.model.createData()
        self.E = actuation_matrix(robot)
        # Left null space of E (eq. 3): n with nᵀE = 0, scaled so that its v_φ entry is 1.
        U, _, _ = np.linalg.svd(self.E)
        n = U[:, -1]
        self.n = n / n[2]
        self.E_pinv = np.linalg.pinv(self.E)
        self.rows = actuated_rows(robot.n_a)
        self._G_nT = self.robot.G_pin @ self.n  # so that nᵀ G_pinᵀ x = (G_pin n) · x
        friction = robot.friction
        self.friction = friction if friction is not None and friction.modeled and not friction.is_zero else None
        self._modeled_friction = self.friction
        self.w = np.zeros(robot.nv)
        self._gravity_moment: float | None = None
        self.model_version = 0  # counts the rewrites of the model's inertias (model_changed)
        self.estimate_version = 0  # counts the changes of (w, friction) and of the model

    def set_disturbance(self, w: np.ndarray | None, friction: JointFriction | None = None) -> None:
        """Sets the generalized disturbance force w of M ν̇ + c = E τ + w [N or N·m per ν entry] (None: 0).

        ``friction``: the joint friction of the model (None: the URDF's, as the joint map says).
        """
        self.w = np.zeros(self.robot.nv) if w is None else np.asarray(w, dtype=float).copy()
        if friction is None:
            self.friction = self._modeled_friction
        else:
            self.friction = None if friction.is_zero else friction
        self.estimate_version += 1

    def model_changed(self) -> None:
        """Forgets what was derived from the model's inertias (after an adaptation rewrote them)."""
        self._gravity_moment = None
        self.model_version += 1
        self.estimate_version += 1

    def _extra_c(self, nu: np.ndarray) -> np.ndarray:
        """c_f(ν) − w: what joint friction and the disturbance add to c (eq. 2)."""
        if self.friction is None:
            return -self.w
        return self.robot.G_pin.T @ self.friction.torque_pin(self.robot.G_pin @ nu) - self.w

    def _pin_terms(self, q: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        robot = self.robot
        q_pin = robot.pin_configuration(q)
        v_pin = robot.G_pin @ nu
        M_pin = pin.crba(robot.model, self.data, q_pin)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        c = robot.G_pin.T @ pin.nonLinearEffects(robot.model, self.data, q_pin, v_pin) + self._extra_c(nu)
        M = robot.G_pin.T @ M_pin @ robot.G_pin
        return q_pin, v_pin, M, c

    def pitch_acceleration_affine(self, M: np.ndarray, c: np.ndarray) -> tuple[float, np.ndarray]:
        """(a0, b) with v̇_φ = a0 + b·u, from nᵀ(M ν̇ + c) = 0 (the second row of f_η in eq. 6)."""
        nM = self.n @ M
        return float(-(self.n @ c) / nM[2]), -nM[self.rows] / nM[2]

    def torque_map(self, M: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Ψ⁻¹, Ψ⁻¹α) from M and c: τ = E⁺(M ν̇(u) + c) is exact because nᵀ(M ν̇ + c) = 0."""
        a0, b = self.pitch_acceleration_affine(M, c)
        P = np.zeros((M.shape[0], self.rows.size))
        P[self.rows, np.arange(self.rows.size)] = 1.0
        P[2, :] = b
        Psi_inv = self.E_pinv @ M @ P
        Psi_inv_alpha = -self.E_pinv @ (M[:, 2] * a0 + c)
        return Psi_inv, Psi_inv_alpha

    def linearize(self, q: np.ndarray, nu: np.ndarray, u: np.ndarray) -> PitchLinearization:
        """Eq. (9) at (x̄, ū): A_η = ∂f_η/∂η, B_η = ∂f_η/∂u, f̄_η; and Ψ⁻¹, Ψ⁻¹α for eq. (15)."""
        robot = self.robot
        q_pin, v_pin, M, c = self._pin_terms(q, nu)
        a0, b = self.pitch_acceleration_affine(M, c)
        a_phi = a0 + b @ u
        nu_dot = np.zeros(robot.nv)
        nu_dot[self.rows] = u
        nu_dot[2] = a_phi
        pin.computeRNEADerivatives(robot.model, self.data, q_pin, v_pin, robot.G_pin @ nu_dot)
        # Implicit differentiation of g(φ, v_φ, v̇_φ) = nᵀ G_pinᵀ rnea(q, G_pin ν, G_pin ν̇) = 0.
        g_a = self.n @ M[:, 2]
        g_phi = self._G_nT @ self.data.dtau_dq[:, robot.pitch_v_index]
        dtau_dv = self.data.dtau_dv
        if self.friction is not None:
            dtau_dv = dtau_dv + np.diag(self.friction.torque_pin_derivative(v_pin))
        g_vphi = self._G_nT @ (dtau_dv @ robot.G_pin[:, 2])
        A = np.array([[0.0, 1.0], [-g_phi / g_a, -g_vphi / g_a]])
        B = np.zeros((2, self.rows.size))
        B[1] = b
        f_value = np.array([nu[2], a_phi])
        eta = np.array([q[3], nu[2]])
        Psi_inv, Psi_inv_alpha = self.torque_map(M, c)
        return PitchLinearization(
            A=A,
            B=B,
            f_value=f_value,
            f_bar=f_value - A @ eta - B @ u,
            Psi_inv=Psi_inv,
            Psi_inv_alpha=Psi_inv_alpha,
        )

    def f_eta(self, q: np.ndarray, nu: np.ndarray, u: np.ndarray) -> np.ndarray:
        """η̇ = f_η(x, u) of eq. (6) by the null-space route."""
        _, _, M, c = self._pin_terms(q, nu)
        a0, b = self.pitch_acceleration_affine(M, c)
        return np.array([nu[2], a0 + b @ u])

    def torque(self, q: np.ndarray, nu: np.ndarray, u: np.ndarray) -> np.ndarray:
        """τ = Ψ⁻¹(x)(u − α(x)), eq. (17)."""
        _, _, M, c = self._pin_terms(q, nu)
        Psi_inv, Psi_inv_alpha = self.torque_map(M, c)
        return Psi_inv @ u - Psi_inv_alpha

    def equilibrium_pitch(self, q: np.ndarray) -> float:
        """φ*: the pitch that puts the centre of mass over the wheel axle for the arm posture q_a.

        Only gravity acts at rest, and gravity has no moment about the axle exactly when the CoM
        is above it: φ* = atan2(−c_x, c_z) with c the CoM relative to the axle in the unpitched body.
        """
        robot = self.robot
        q0 = np.array(q, dtype=float).copy()
        q0[:4] = 0.0
        com = pin.centerOfMass(robot.model, self.data, robot.pin_configuration(q0))
        return self._tilted(float(np.arctan2(-com[0], com[2] - robot.R)), com)

    def _tilted(self, phi0: float, com: np.ndarray) -> float:
        """φ* with the disturbance: gravity's moment m g ρ sin(φ0 − φ) about the axle balances nᵀw.

        At rest nᵀ(c(q) − w) = 0 and nᵀc = ∂V/∂φ = m g ρ sin(φ0 − φ), with ρ the CoM's distance
        from the axle; so φ* = φ0 − asin(nᵀw / (m g ρ)). The lean is bounded by MAX_LEAN_RAD: a
        moment that would need more (a push seen by the estimator) is no steady disturbance, and
        near ±π/2 the tail (11) would lose its unstable mode.
        """
        moment = float(self.n @ self.w)
        if moment == 0.0:
            return phi0
        if self._gravity_moment is None:
            self._gravity_moment = self.robot.total_mass * float(np.linalg.norm(self.robot.model.gravity.linear))
        rho = math.hypot(float(com[0]), float(com[2]) - self.robot.R)
        bound = _SIN_MAX_LEAN
        return phi0 - math.asin(min(max(moment / (self._gravity_moment * rho), -bound), bound))  # on floats


def pin_configurations(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Pinocchio configurations of a stack of reduced configurations, shape (K, model.nq).

    The batched form of :meth:`Robot.pin_configuration` (same layout, one array operation per field).
    """
    q = np.asarray(q, dtype=float)
    out = np.empty((q.shape[0], robot.q_pin_reference.size))
    out[:] = robot.q_pin_reference
    out[:, :2] = q[:, :2]
    np.cos(q[:, 2], out=out[:, 2])
    np.sin(q[:, 2], out=out[:, 3])
    out[:, 4] = q[:, 3]
    out[:, robot.idx_q_a] = q[:, 4:]
    return out


@dataclass(frozen=True)
class StackedLinearization:
    """:class:`PitchLinearization` at K samples at once; every array has a leading axis of size K."""

    A: np.ndarray  # (K, 2, 2)
    B: np.ndarray  # (K, 2, n_u)
    f_value: np.ndarray  # (K, 2)
    f_bar: np.ndarray  # (K, 2)
    Psi_inv: np.ndarray  # (K, n_u, n_u)
    Psi_inv_alpha: np.ndarray  # (K, n_u)
    dtau_dqa: np.ndarray | None = None  # (K, n_u, 1 + n_a + nv): ∂τ/∂(φ, q_a, ν) at (x̄, ū)
    C: np.ndarray | None = None  # (K, 2 + 2 n_a): ∂v̇_φ/∂z, z = (q_a, v, ω, v_a), at (x̄, ū)


@dataclass(frozen=True)
class RigidBodySamples:
    """Pinocchio's terms of eq. (9) at K samples (x̄_k, ū_k), made before the estimate they serve.

    Everything :meth:`BatchPitchDynamics.linearize_samples` takes from the rigid-body model: M_pin
    and h_pin (CRBA, bias forces) and the RNEA derivatives. None of them depends on the disturbance
    w or the joint friction but ∂rnea/∂q, through the acceleration G_pin ν̇ with ν̇ = (u, v̇_φ) and
    v̇_φ = a0(w, friction) + b·u. rnea is affine in the acceleration, so with
    ``dq_dvphi`` = ∂(∂rnea/∂q)/∂v̇_φ = ∂(M_pin G_φ)/∂q the derivatives move exactly to the v̇_φ of a
    later estimate: ∂rnea/∂q(v̇_φ') = ``dq`` + (v̇_φ' − ``v_phi_dot``) ``dq_dvphi`` (the real-time
    iteration's preparation, :meth:`wipmpc.ismpc.controller.ISMPC.prepare`).

    Attributes:
        q, nu, u: The samples, shapes (K, 4 + n_a), (K, 3 + n_a), (K, n_u).
        q_pin, v_pin: Their Pinocchio configurations and velocities G_pin ν.
        M_pin: CRBA's mass matrices (upper triangles), (K, nv_pin, nv_pin).
        h_pin: Pinocchio's bias forces, (K, nv_pin).
        dq: ∂rnea/∂q at the acceleration of ``v_phi_dot``.
        dv: ∂rnea/∂v (the rigid bodies only: the joint friction's derivative is added later).
        v_phi_dot: The v̇_φ of each sample when ``dq`` was evaluated, (K,).
        dq_dvphi: ∂(M_pin G_φ)/∂q, or None where ``dq`` is only used at ``v_phi_dot`` (zero in the
            rows :meth:`BatchPitchDynamics.complete_samples` made at the current estimate).
        model_version: :attr:`PitchDynamics.model_version` when made (an adaptation voids them).
        estimate_version: :attr:`PitchDynamics.estimate_version` when made; while it holds, the
            pass-one results below are those of the current estimate.
        pass_one: (B, Ψ⁻¹, Ψ⁻¹α, E⁺M_{:,φ}, scalars) of :func:`_pass_one` at that estimate.
    """

    q: np.ndarray
    nu: np.ndarray
    u: np.ndarray
    q_pin: np.ndarray
    v_pin: np.ndarray
    M_pin: np.ndarray
    h_pin: np.ndarray
    dq: np.ndarray
    dv: np.ndarray
    v_phi_dot: np.ndarray
    dq_dvphi: np.ndarray | None
    model_version: int
    estimate_version: int | None
    pass_one: tuple[np.ndarray, ...] | None = None

    @property
    def size(self) -> int:
        """K, the number of samples."""
        return int(self.q.shape[0])


def coupling_coordinates(n_a: int) -> tuple[np.ndarray, np.ndarray]:
    """The coordinates z = (q_a, v, ω, v_a) of the coupled pitch model: (indices in q, in ν).

    Everything f_η depends on besides η and u: the base pose (x, y, θ) does not enter it (gravity
    is invariant to it), so these are all of the state the paper's eq. (9) holds at x̄.
    """
    return np.arange(4, 4 + n_a), np.r_[0, 1, np.arange(3, 3 + n_a)]


class BatchPitchDynamics(PitchDynamics):
    """:meth:`PitchDynamics.linearize` over many samples with two Pinocchio passes per sample.

    Pass 1 is CRBA and the bias forces (M, c); everything that is algebra on them (v̇_φ, Ψ⁻¹, Ψ⁻¹α)
    runs in one compiled loop over the samples (:func:`_pass_one`). Pass 2 is one
    ``computeRNEADerivatives`` per sample at the acceleration of the linearization point (it needs
    v̇_φ from pass 1, since ∂rnea/∂q depends on the acceleration), then :func:`_pass_two`.
    The result is the same function as the per-sample route (a test checks it).

    The passes can be made ahead of the estimate they serve (:meth:`rigid_body_samples` with
    ``sensitivity``, then :meth:`linearize_samples`): the controller's preparation of the next step.
    """

    def __init__(self, robot: Robot) -> None:
        super().__init__(robot)
        G = robot.G_pin
        self._G = G
        self._GT = np.ascontiguousarray(G.T)
        self._G2 = G[:, 2].copy()
        self._nv_pin = robot.model.nv
        self._E_pinv_T_neg = -np.ascontiguousarray(self.E_pinv.T)
        self._diag_pin = np.arange(self._nv_pin)
        self._data_upper = robot.model.createData()  # CRBA and bias forces only (see linearize_many)
        self._q_pin_rest = pin_configurations(robot, np.zeros((1, robot.nq)))[0]  # (x, y, θ, φ) = 0
        self._rows = np.asarray(self.rows, dtype=np.int64)
        self._idx_v_a = np.asarray(robot.idx_v_a, dtype=np.int64)
        self._dq_cols = np.r_[robot.pitch_v_index, self._idx_v_a].astype(np.int64)  # ∂rnea/∂(φ, q_a) in ∂rnea/∂q
        self._all_nu = np.arange(robot.nv, dtype=np.int64)
        self._G_cols = np.ascontiguousarray(
            np.column_stack([G[:, self.rows], self._G2, G @ self.n])
        )  # M_pin times these
        self._W = self.E_pinv @ self._GT  # E⁺ G_pinᵀ

    def linearize_many(
        self,
        q: np.ndarray,
        nu: np.ndarray,
        u: np.ndarray,
        torque_configuration: bool = False,
        pitch_coupling: bool = False,
    ) -> StackedLinearization:
        """Eq. (9) and the torque map of eq. (15) at K samples (x̄_k, ū_k): q (K, 4 + n_a), ν, u.

        ``torque_configuration``: also ∂τ/∂q_a of τ(q, u) = Ψ⁻¹(q)(u − α(q)) at fixed u (the torque
        rows (15) linearized in the arm posture too), from the same RNEA derivatives: with
        ν̇ = (u, v̇_φ(q, u)), τ = E⁺ G_pinᵀ rnea(q, G_pin ν, G_pin ν̇), so
        ∂τ/∂q_a = E⁺ (G_pinᵀ ∂rnea/∂q_a + M_{:,φ} ∂v̇_φ/∂q_a), ∂v̇_φ/∂q_a = −nᵀG_pinᵀ ∂rnea/∂q_a / nᵀM_{:,φ}.

        ``pitch_coupling``: also C = ∂v̇_φ/∂z for the rest of the state z = (q_a, v, ω, v_a)
        (:func:`coupling_coordinates`), by the same implicit differentiation as A_η: what eq. (9)
        freezes at x̄ (joint damping makes ∂v̇_φ/∂v large; arm motion moves the pitch equilibrium).
        """
        return self.linearize_samples(self.rigid_body_samples(q, nu, u), torque_configuration, pitch_coupling)

    def rigid_body_samples(
        self,
        q: np.ndarray,
        nu: np.ndarray,
        u: np.ndarray,
        sensitivity: bool = False,
        pending: tuple[int, ...] = (),
    ) -> RigidBodySamples:
        """Pinocchio's passes at K samples (x̄_k, ū_k) for :meth:`linearize_samples`, at the current estimate.

        ``sensitivity``: also ∂(∂rnea/∂q)/∂v̇_φ (one more RNEA derivative per sample, at the
        acceleration moved by G_φ), so that the samples serve a later estimate exactly.
        ``pending``: rows left to :meth:`complete_samples` (their q, ν, u are placeholders).
        """
        K, nvp = q.shape[0], self._nv_pin
        q = np.array(q, dtype=float)
        nu = np.array(nu, dtype=float)
        u = np.array(u, dtype=float)
        q_pin, v_pin = pin_configurations(self.robot, q), nu @ self._GT
        M_pin = np.empty((K, nvp, nvp))  # its upper triangle is read (Pinocchio 3 fills only that)
        h_pin = np.empty((K, nvp))
        dq = np.empty((K, nvp, nvp))
        dv = np.empty((K, nvp, nvp))
        v_phi_dot = np.zeros(K)
        rows = np.setdiff1d(np.arange(K), pending) if pending else np.arange(K)
        self._bias_passes(q_pin, v_pin, M_pin, h_pin, rows)
        if pending:
            first = self._pass_one(M_pin[rows], h_pin[rows], v_pin[rows], u[rows])
        else:
            first = self._pass_one(M_pin, h_pin, v_pin, u)
        v_phi_dot[rows] = first[-2][3]
        self._derivative_passes(q_pin, v_pin, first[-1], dq, dv, rows)
        dq_dvphi = None
        if sensitivity:  # rnea is affine in the acceleration: the difference is ∂(M_pin G_φ)/∂q exactly
            dq_dvphi = np.zeros((K, nvp, nvp))
            derivatives, model, data = pin.computeRNEADerivatives, self.robot.model, self.data
            for i, a_i in zip(rows, first[-1] + self._G2):
                dq_dvphi[i] = derivatives(model, data, q_pin[i], v_pin[i], a_i)[0]
                dq_dvphi[i] -= dq[i]
        return RigidBodySamples(
            q=q,
            nu=nu,
            u=u,
            q_pin=q_pin,
            v_pin=v_pin,
            M_pin=M_pin,
            h_pin=h_pin,
            dq=dq,
            dv=dv,
            v_phi_dot=v_phi_dot,
            dq_dvphi=dq_dvphi,
            model_version=self.model_version,
            estimate_version=self.estimate_version,
            pass_one=None if pending else first[:-1],  # with pending rows, pass one runs again at completion
        )

    def complete_samples(
        self, samples: RigidBodySamples, rows: tuple[int, ...], q: np.ndarray, nu: np.ndarray, u: np.ndarray
    ) -> RigidBodySamples:
        """``samples`` with its pending ``rows`` made at the current estimate from (q, ν, u) of those rows.

        Pass one then runs on all rows at this estimate (its results kept for :meth:`linearize_samples`),
        the other rows keep the passes they were made with. The arrays are filled in place.
        """
        if samples.model_version != self.model_version:
            raise ValueError("complete_samples: the samples were made before the model's inertias changed")
        if samples.dq_dvphi is None and samples.estimate_version != self.estimate_version:
            raise ValueError("complete_samples: samples of another estimate need their dq_dvphi")
        index = list(rows)
        samples.q[index] = q
        samples.nu[index] = nu
        samples.u[index] = u
        samples.q_pin[index] = pin_configurations(self.robot, np.asarray(q, dtype=float))
        samples.v_pin[index] = np.asarray(nu, dtype=float) @ self._GT
        self._bias_passes(samples.q_pin, samples.v_pin, samples.M_pin, samples.h_pin, index)
        first = self._pass_one(samples.M_pin, samples.h_pin, samples.v_pin, samples.u)
        scalars = first[-2]
        samples.v_phi_dot[index] = scalars[3][index]  # these rows: the derivatives at this estimate's v̇_φ
        self._derivative_passes(samples.q_pin, samples.v_pin, first[-1][index], samples.dq, samples.dv, index)
        if samples.dq_dvphi is not None:
            samples.dq_dvphi[index] = 0.0
        return dataclasses.replace(samples, estimate_version=self.estimate_version, pass_one=first[:-1])

    def _bias_passes(
        self, q_pin: np.ndarray, v_pin: np.ndarray, M_pin: np.ndarray, h_pin: np.ndarray, rows: Iterable[int]
    ) -> None:
        """M_pin (CRBA) and h_pin (the bias forces) of ``rows``, in place."""
        crba, nle, model, data = pin.crba, pin.nonLinearEffects, self.robot.model, self._data_upper
        for i in rows:
            M_pin[i] = crba(model, data, q_pin[i])
            h_pin[i] = nle(model, data, q_pin[i], v_pin[i])

    def _derivative_passes(
        self,
        q_pin: np.ndarray,
        v_pin: np.ndarray,
        a_pin: np.ndarray,
        dq: np.ndarray,
        dv: np.ndarray,
        rows: Iterable[int],
    ) -> None:
        """∂rnea/∂q and ∂rnea/∂v of ``rows`` at the accelerations ``a_pin`` (one row each), in place."""
        derivatives, model, data = pin.computeRNEADerivatives, self.robot.model, self.data
        for i, a_i in zip(rows, a_pin):
            dq[i], dv[i], _ = derivatives(model, data, q_pin[i], v_pin[i], a_i)

    def _pass_one(self, M_pin: np.ndarray, h_pin: np.ndarray, v_pin: np.ndarray, u: np.ndarray) -> tuple:
        """(B, Ψ⁻¹, Ψ⁻¹α, E⁺M_{:,φ}, scalars, G_pin ν̇) of :func:`_pass_one` at the current estimate."""
        K, n_u = M_pin.shape[0], self.rows.size
        friction = self.friction
        c_extra = np.zeros((K, self.n.size)) if friction is None else friction.torque_pin(v_pin) @ self._G
        # v̇_φ = a0 + b·u, Ψ⁻¹, Ψ⁻¹α, G_pin ν̇ of every sample (pass 1's algebra, compiled)
        B = np.zeros((K, 2, n_u))
        Psi_inv = np.empty((K, n_u, n_u))
        Psi_inv_alpha = np.empty((K, n_u))
        EM_phi = np.empty((K, n_u))
        a_pin = np.empty((K, self._nv_pin))
        scalars = np.empty((4, K))  # rows: inv_g, a0, b·u, v̇_φ
        _pass_one(
            M_pin, h_pin, c_extra, u, self.w, self._G, self._G_cols, self.n, self._rows,
            self._W, self._E_pinv_T_neg, B, Psi_inv, Psi_inv_alpha, EM_phi, a_pin, scalars,
        )  # fmt: skip
        return B, Psi_inv, Psi_inv_alpha, EM_phi, scalars, a_pin

    def linearize_samples(
        self, samples: RigidBodySamples, torque_configuration: bool = False, pitch_coupling: bool = False
    ) -> StackedLinearization:
        """:meth:`linearize_many` from Pinocchio's passes made earlier, at the current (w, friction).

        The samples must come from the current model (:attr:`model_version`); made at another
        estimate, their ∂rnea/∂q is moved to the current v̇_φ through ``dq_dvphi`` (which they must
        then have).
        """
        if samples.model_version != self.model_version:
            raise ValueError("linearize_samples: the samples were made before the model's inertias changed")
        robot = self.robot
        K, n_u = samples.size, self.rows.size
        if samples.estimate_version == self.estimate_version and samples.pass_one is not None:
            B, Psi_inv, Psi_inv_alpha, EM_phi, scalars = samples.pass_one
        else:
            B, Psi_inv, Psi_inv_alpha, EM_phi, scalars, _ = self._pass_one(
                samples.M_pin, samples.h_pin, samples.v_pin, samples.u
            )
        dq = samples.dq
        if samples.dq_dvphi is not None:  # ∂rnea/∂q at this estimate's v̇_φ (rnea is affine in ν̇)
            dq = np.empty_like(samples.dq)
            _moved_derivatives(samples.dq, samples.dq_dvphi, scalars[3], samples.v_phi_dot, dq)
        elif samples.estimate_version != self.estimate_version and not np.array_equal(scalars[3], samples.v_phi_dot):
            raise ValueError("linearize_samples: samples of another estimate need their dq_dvphi")
        inv_g = scalars[0]
        dv = samples.dv
        friction = self.friction
        if friction is not None:
            dv = dv.copy()
            dv[:, self._diag_pin, self._diag_pin] += friction.torque_pin_derivative(samples.v_pin)
        A = np.empty((K, 2, 2))
        f_value = np.empty((K, 2))
        f_bar = np.empty((K, 2))
        _pass_two(
            dq, dv, self._G_nT, self._G2, self.robot.pitch_v_index, samples.q, samples.nu, scalars, A, f_value, f_bar
        )  # fmt: skip
        dtau_dqa = None
        if torque_configuration:
            # columns: φ, q_a (Pinocchio's tangent), then ν through G_pin: R = [∂rnea/∂q | ∂rnea/∂v G_pin]
            R, da_phi = _rnea_columns(dq, dv, self._G, self._dq_cols, self._all_nu, self._G_nT, inv_g)
            dtau_dqa = np.empty((K, n_u, R.shape[2]))
            _torque_columns(self._W, R, EM_phi, da_phi, dtau_dqa)  # E⁺(G_pinᵀ R + M_{:,φ} ∂v̇_φ)
        C = None
        if pitch_coupling:
            _, z_nu = coupling_coordinates(robot.n_a)
            _, C = _rnea_columns(dq, dv, self._G, self._idx_v_a, z_nu.astype(np.int64), self._G_nT, inv_g)
        return StackedLinearization(
            A=A,
            B=B,
            f_value=f_value,
            f_bar=f_bar,
            Psi_inv=Psi_inv,
            Psi_inv_alpha=Psi_inv_alpha,
            dtau_dqa=dtau_dqa,
            C=C,
        )

    def equilibrium_pitch_fast(self, q: np.ndarray) -> float:
        """:meth:`PitchDynamics.equilibrium_pitch` without the per-call copies.

        The configuration (x, y, θ, φ) = 0 with q's arm posture, written into a buffer that holds
        the rest of :func:`pin_configurations` of it (cos θ = 1, sin θ = 0).
        """
        q_pin = self._q_pin_rest
        q_pin[self.robot.idx_q_a] = q[4:]
        com = pin.centerOfMass(self.robot.model, self.data, q_pin)
        return self._tilted(math.atan2(-float(com[0]), float(com[2]) - self.robot.R), com)


@kernel(
    "void(f8[:, :, :], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:, :], f8[:, :], f8[:], i8[:], f8[:, :], f8[:, :],"
    " f8[:, :, :], f8[:, :, :], f8[:, :], f8[:, :], f8[:, :], f8[:, :])"
)
def _pass_one(
    M_pin, h_pin, c_extra, u, w, G, G_cols, n, rows, W, E_pinv_T_neg, B, Psi_inv, Psi_inv_alpha, EM_phi, a_pin, scalars
):
    """The algebra on (M_pin, h_pin) of :meth:`BatchPitchDynamics.linearize_many`, sample by sample.

    M = G_pinᵀ M_pin G_pin and c = G_pinᵀ h_pin − w (+ friction) of eq. (2) as far as they are used:
    X = M_pin [G_rows | G_φ | G_pin n] (M_pin from its upper triangle), nᵀM = (M_pin G_pin n)ᵀ G_pin;
    v̇_φ = a0 + b·u from nᵀ(M ν̇ + c) = 0 (B's second row is b); Ψ⁻¹ = E⁺ M P and
    Ψ⁻¹α = −E⁺(M_{:,φ} a0 + c) of eq. (5) with E⁺M = W X (W = E⁺ G_pinᵀ); G_pin ν̇ with ν̇ = (u, v̇_φ).
    ``scalars[:, k]`` = (−1 / nᵀM_{:,φ}, a0, b·u, v̇_φ).
    """
    K, nvp = h_pin.shape
    nv, n_u, n_c = G.shape[1], rows.size, G_cols.shape[1]
    X = np.empty((nvp, n_c))
    nM = np.empty(nv)
    c = np.empty(nv)
    for k in range(K):
        for i in range(nvp):
            for j in range(n_c):
                acc = 0.0
                for m in range(nvp):
                    acc += (M_pin[k, i, m] if i <= m else M_pin[k, m, i]) * G_cols[m, j]
                X[i, j] = acc
        for j in range(nv):
            acc_m = 0.0
            acc_c = 0.0
            for i in range(nvp):
                acc_m += X[i, n_c - 1] * G[i, j]
                acc_c += h_pin[k, i] * G[i, j]
            nM[j] = acc_m
            c[j] = acc_c - w[j] + c_extra[k, j]
        inv_g = -1.0 / nM[2]
        cn = 0.0
        for j in range(nv):
            cn += c[j] * n[j]
        a0 = cn * inv_g
        bu = 0.0
        for j in range(n_u):
            b_j = nM[rows[j]] * inv_g
            B[k, 1, j] = b_j
            bu += b_j * u[k, j]
        a_phi = a0 + bu
        for i in range(nvp):
            acc = a_phi * G[i, 2]
            for j in range(n_u):
                acc += G[i, rows[j]] * u[k, j]
            a_pin[k, i] = acc
        for r in range(n_u):
            em = 0.0
            for i in range(nvp):
                em += W[r, i] * X[i, n_u]
            EM_phi[k, r] = em
            for j in range(n_u):
                acc = 0.0
                for i in range(nvp):
                    acc += W[r, i] * X[i, j]
                Psi_inv[k, r, j] = acc + em * B[k, 1, j]
            acc = 0.0
            for i in range(nv):
                acc += c[i] * E_pinv_T_neg[i, r]
            Psi_inv_alpha[k, r] = acc - em * a0
        scalars[0, k] = inv_g
        scalars[1, k] = a0
        scalars[2, k] = bu
        scalars[3, k] = a_phi


@kernel(
    "void(f8[:, :, :], f8[:, :, :], f8[:], f8[:], i8, f8[:, :], f8[:, :], f8[:, :], f8[:, :, :], f8[:, :], f8[:, :])"
)
def _pass_two(dq, dv, G_n, G_phi, pitch, q, nu, scalars, A, f_value, f_bar):
    """Eq. (9) from the RNEA derivatives, sample by sample.

    A_η by implicit differentiation of nᵀ G_pinᵀ rnea(q, G_pin ν, G_pin ν̇) = 0, f = (v_φ, v̇_φ) and
    f̄ = f − A η̄ − B ū (A's first row (0, 1), B's first row 0).
    """
    K, nvp = dq.shape[0], dq.shape[1]
    for k in range(K):
        inv_g, bu, a_phi = scalars[0, k], scalars[2, k], scalars[3, k]
        g_phi = 0.0
        g_v = 0.0
        for i in range(nvp):
            g_phi += G_n[i] * dq[k, i, pitch]
            acc = 0.0
            for j in range(nvp):
                acc += dv[k, i, j] * G_phi[j]
            g_v += G_n[i] * acc
        a10, a11 = g_phi * inv_g, g_v * inv_g
        A[k, 0, 0] = 0.0
        A[k, 0, 1] = 1.0
        A[k, 1, 0] = a10
        A[k, 1, 1] = a11
        f_value[k, 0] = nu[k, 2]
        f_value[k, 1] = a_phi
        f_bar[k, 0] = 0.0
        f_bar[k, 1] = a_phi - a10 * q[k, 3] - a11 * nu[k, 2] - bu


@kernel("Tuple((f8[:, :, :], f8[:, :]))(f8[:, :, :], f8[:, :, :], f8[:, :], i8[:], i8[:], f8[:], f8[:])")
def _rnea_columns(dq, dv, G, q_cols, nu_cols, G_n, inv_g):
    """R = [∂rnea/∂q[:, q_cols] | ∂rnea/∂v G_pin[:, nu_cols]] per sample and ∂v̇_φ along its columns.

    ∂v̇_φ = −nᵀG_pinᵀ R / nᵀM_{:,φ} (the implicit differentiation of nᵀ G_pinᵀ rnea = 0), ``inv_g``
    holding −1 / nᵀM_{:,φ}. Returns (R, ∂v̇_φ), shapes (K, nvp, c) and (K, c).
    """
    K, nvp = dq.shape[0], dq.shape[1]
    nq, nn = q_cols.size, nu_cols.size
    R = np.empty((K, nvp, nq + nn))
    da = np.empty((K, nq + nn))
    for k in range(K):
        for i in range(nvp):
            for j in range(nq):
                R[k, i, j] = dq[k, i, q_cols[j]]
            for j in range(nn):
                acc = 0.0
                for m in range(nvp):
                    acc += dv[k, i, m] * G[m, nu_cols[j]]
                R[k, i, nq + j] = acc
        for j in range(nq + nn):
            acc = 0.0
            for i in range(nvp):
                acc += G_n[i] * R[k, i, j]
            da[k, j] = acc * inv_g[k]
    return R, da


@kernel("void(f8[:, :, :], f8[:, :, :], f8[:], f8[:], f8[:, :, :])")
def _moved_derivatives(dq, dq_dvphi, v_phi_dot, v_phi_dot_then, out):
    """∂rnea/∂q at v̇_φ from its value at v̇_φ then: dq + (v̇_φ − v̇_φ then) ∂(M_pin G_φ)/∂q, per sample."""
    K, nvp = dq.shape[0], dq.shape[1]
    for k in range(K):
        d = v_phi_dot[k] - v_phi_dot_then[k]
        for i in range(nvp):
            for j in range(nvp):
                out[k, i, j] = dq[k, i, j] + d * dq_dvphi[k, i, j]


@kernel("void(f8[:, :], f8[:, :, :], f8[:, :], f8[:, :], f8[:, :, :])")
def _torque_columns(W, R, EM_phi, da_phi, out):
    """∂τ/∂(φ, q_a, ν) = E⁺(G_pinᵀ R + M_{:,φ} ∂v̇_φ) = W R + (E⁺M_{:,φ}) ∂v̇_φ per sample, into ``out``."""
    K, nvp, c = R.shape
    n_u = W.shape[0]
    for k in range(K):
        for r in range(n_u):
            for j in range(c):
                acc = 0.0
                for i in range(nvp):
                    acc += W[r, i] * R[k, i, j]
                out[k, r, j] = acc + EM_phi[k, r] * da_phi[k, j]
