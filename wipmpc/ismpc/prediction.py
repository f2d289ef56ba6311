"""The prediction model of Sect. IV-A: auxiliary trajectory (8), LTV pitch model (9), roll-out.

Over each interval [t_{k+i}, t_{k+i+1}) the input is held, so the linear part of eq. (6) is a
double integrator (exact) and the pitch model (9) is discretized exactly (zero-order hold):
η_{i+1} = Φ_i η_i + Γ_i (B_i u_i + f̄_i), Φ_i = e^{A_i δ}, Γ_i = ∫_0^δ e^{A_i s} ds.

With ``[mpc] pitch_coupling`` (ours, not the paper's) eq. (9) keeps the first-order effect of the
rest of the state z = (q_a, v, ω, v_a) too, which the paper freezes at x̄:

    η̇ = Ā_η η + B̄_η u + f̄_η + C̄ (z − z̄),   C̄ = ∂f_η/∂z at (x̄, ū)   (only v̇_φ depends on z),

with z − z̄ taken at the middle of each stage (the mean of its two ends), where z is the double
integrator's, affine in U (:class:`CouplingMap`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from wipmpc.dynamics.feedback_linearization import StackedLinearization, coupling_coordinates
from wipmpc.jit import kernel


@dataclass
class Trajectory:
    """States x^{k+i} = (q, ν) for i = 0..N (rows), and inputs u^{k+i} for i = 0..N−1.

    ``memory`` holds what the controller carries from the step that planned it to the next one
    besides the prediction (trust-region weight, shaped-reference state), so that restoring a
    previous prediction restores the whole controller memory.
    """

    q: np.ndarray  # (N + 1, 4 + n_a)
    nu: np.ndarray  # (N + 1, 3 + n_a)
    u: np.ndarray  # (N, 2 + n_a)
    memory: dict = field(default_factory=dict, repr=False, compare=False)


@dataclass
class HorizonModel:
    """Eq. (9) along the auxiliary trajectory, discretized, with the torque maps of eq. (15).

    Arrays are stacked over the stages i = 0..N−1.
    """

    A: np.ndarray  # (N, 2, 2)
    B: np.ndarray  # (N, 2, n_u)
    f_bar: np.ndarray  # (N, 2)
    Phi: np.ndarray  # (N, 2, 2)
    Gamma: np.ndarray  # (N, 2, 2)
    Psi_inv: np.ndarray  # (N, n_u, n_u)
    Psi_inv_alpha: np.ndarray  # (N, n_u)
    dtau_dqa: np.ndarray | None = None  # (N, n_u, n_a): ∂τ/∂q_a of the torque rows, or None
    C: np.ndarray | None = None  # (N, n_z): C̄_i = ∂v̇_φ/∂z of the coupled model, or None (the paper's)
    z_bar: np.ndarray | None = None  # (N, n_z): z̄ at the middle of each stage, with C


def coupling_states(q: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """z = (q_a, v, ω, v_a) of a stack of states (rows), shape (K, 2 + 2 n_a) (:func:`coupling_coordinates`)."""
    iq, inu = coupling_coordinates(q.shape[1] - 4)
    return np.concatenate([q[:, iq], nu[:, inu]], axis=1)


class CouplingMap:
    """The stage-middle z of the double integrator as an affine map of U: z_m = Z0(x^k) + Z_u U.

    With V = (v, ω, v_a) and u = (v̇, ω̇, u_a) in the same order, from the roll-out's exact
    integration: V_m,i = V_0 + δ Σ_{j<i} u_j + δ/2 u_i and
    q_a,m,i = q_a,0 + (i + ½) δ v_a,0 + δ² (Σ_{j<i} (i − j) u_a,j + ¼ u_a,i).
    Z_u depends on N, δ_p and n_a only, so it is built once.
    """

    def __init__(self, N: int, dt: float, n_a: int) -> None:
        n_u = 2 + n_a
        self.N, self.dt, self.n_a = N, float(dt), n_a
        Zu = np.zeros((N, 2 + 2 * n_a, N, n_u))
        arm_u = np.arange(2, n_u)
        for i in range(N):
            for j in range(i + 1):
                gain_v = dt * (0.5 if j == i else 1.0)
                gain_q = dt * dt * (0.25 if j == i else float(i - j))
                Zu[i, n_a + np.arange(n_u), j, np.arange(n_u)] = gain_v
                Zu[i, np.arange(n_a), j, arm_u] = gain_q
        self.Zu = Zu.reshape(N * (2 + 2 * n_a), N * n_u)
        self._mid = (np.arange(N) + 0.5) * dt

    def offset(self, q0: np.ndarray, nu0: np.ndarray) -> np.ndarray:
        """Z0: z_m at U = 0 from the current state, shape (N, n_z)."""
        n_a = self.n_a
        Z0 = np.empty((self.N, 2 + 2 * n_a))
        Z0[:, :n_a] = q0[4:] + self._mid[:, None] * nu0[3:]
        Z0[:, n_a : n_a + 2] = nu0[:2]
        Z0[:, n_a + 2 :] = nu0[3:]
        return Z0


def stage_middles(q: np.ndarray, nu: np.ndarray, N: int) -> np.ndarray:
    """z at the middle of stages 0..N−1 of a trajectory of N + 1 samples (the mean of its ends)."""
    z = coupling_states(q[: N + 1], nu[: N + 1])
    return 0.5 * (z[:-1] + z[1:])


def zoh_discretize(A: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) = (e^{A δ}, ∫_0^δ e^{A s} ds) for a stack of 2×2 matrices, by Van Loan's block exponential."""
    n = A.shape[-1]
    Z = np.zeros(A.shape[:-2] + (2 * n, 2 * n))
    Z[..., :n, :n] = A * dt
    Z[..., :n, n:] = np.eye(n) * dt
    E = scipy.linalg.expm(Z)
    return E[..., :n, :n], E[..., :n, n:]


def auxiliary_trajectory(q: np.ndarray, nu: np.ndarray, previous: Trajectory, shift: float = 1.0) -> Trajectory:
    """Eq. (8): the current state, then the previous prediction shifted by one, its last sample repeated.

    ``previous`` holds x^{k−1+j|k−1} for j = 0..N and the previous solution u^{k−1+j|k−1}.
    The auxiliary inputs ū^{k+i} are the previous solution shifted by one, its last sample repeated.

    ``shift`` is the control interval in stages, δ/δ_p ∈ (0, 1] (``ISMPCConfig.stage_dt``): on a
    prediction grid coarser than the control interval the new stage i starts at the previous
    plan's stage i + shift, so the states are interpolated linearly between the previous samples
    (the last held) and each auxiliary input is the previous input in force then (the zero-order
    hold). shift = 1 is the paper's eq. (8) exactly.
    """
    if shift != 1.0:
        return _resampled(q, nu, previous, shift)
    Np1 = previous.q.shape[0]
    aux_q = np.empty_like(previous.q)
    aux_nu = np.empty_like(previous.nu)
    aux_q[0], aux_nu[0] = q, nu
    aux_q[1 : Np1 - 1] = previous.q[2:]
    aux_nu[1 : Np1 - 1] = previous.nu[2:]
    aux_q[-1], aux_nu[-1] = aux_q[-2], aux_nu[-2]
    u = np.empty_like(previous.u)
    u[:-1] = previous.u[1:]
    u[-1] = previous.u[-1]
    return Trajectory(q=aux_q, nu=aux_nu, u=u)


def _resampled(q: np.ndarray, nu: np.ndarray, previous: Trajectory, shift: float) -> Trajectory:
    """:func:`auxiliary_trajectory` for a shift of a fraction of a stage."""
    N = previous.u.shape[0]
    lo, hi, frac, rest, held = _resampling(N, shift)
    aux_q = np.empty_like(previous.q)
    aux_nu = np.empty_like(previous.nu)
    aux_q[0], aux_nu[0] = q, nu
    aux_q[1:] = rest * previous.q.take(lo, axis=0) + frac * previous.q.take(hi, axis=0)
    aux_nu[1:] = rest * previous.nu.take(lo, axis=0) + frac * previous.nu.take(hi, axis=0)
    return Trajectory(q=aux_q, nu=aux_nu, u=previous.u.take(held, axis=0))


@functools.lru_cache(maxsize=16)
def _resampling(N: int, shift: float) -> tuple[np.ndarray, ...]:
    """The indices (lo, lo + 1) and weights (frac, 1 − frac) of :func:`_resampled` and its held inputs.

    They depend on N and the shift only (cached, read-only).
    """
    s = np.minimum(np.arange(1, N + 1) + shift, N)  # sample i of the new plan on the previous grid
    lo = np.minimum(s.astype(int), N - 1)
    frac = (s - lo)[:, None]
    # the input in force at the start of new stage i, previous time i + shift (rounding-safe floor)
    held = np.minimum(np.floor(np.arange(N) + shift + 1e-9).astype(int), N - 1)
    out = (lo, lo + 1, frac, 1.0 - frac, held)
    for a in out:
        a.flags.writeable = False
    return out


# --- Fast path: the same quantities from stacked arrays (see BatchPitchDynamics) -----------------

# Below this value of q = (tr X / 2)² − det X (X = A δ, eigenvalues tr X / 2 ± √q) the closed form
# loses digits to cancellation (or the eigenvalues are complex); those stages use Van Loan's expm.
_Q_MIN = 1e-6


def zoh_closed_form(A: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of :func:`zoh_discretize` for a stack of 2×2 matrices, in closed form.

    With X = A δ, s = tr X / 2, Y = X − s I and Y² = q I (Cayley-Hamilton), for q > 0 (real
    eigenvalues λ± = s ± r, r = √q, the case of the unstable pitch):
    Φ = e^X = e^s (cosh r I + sinh r / r Y), and Γ = δ φ₁(X) with φ₁(z) = (e^z − 1)/z evaluated
    by Newton interpolation on the eigenvalues: φ₁(X) = φ₁(λ₋) I + φ₁[λ₊, λ₋] (X − λ₋ I).
    Stages with q ≤ 1e-6 (complex or nearly repeated eigenvalues) use Van Loan's expm instead.
    """
    A = np.asarray(A, dtype=float)
    Phi = np.empty_like(A)
    Gamma = np.empty_like(A)
    good = np.empty(A.shape[0], dtype=np.bool_)
    _zoh_stages(A, float(dt), _Q_MIN, Phi, Gamma, good)
    if not good.all():
        bad = ~good
        Phi[bad], Gamma[bad] = zoh_discretize(A[bad], dt)
    return Phi, Gamma


@kernel("void(f8[:, :, :], f8, f8, f8[:, :, :], f8[:, :, :], b1[:])")
def _zoh_stages(A, dt, q_min, Phi, Gamma, good):
    """The closed form of :func:`zoh_closed_form` stage by stage; ``good[i]``: q > q_min (else Φ_i, Γ_i unset)."""
    for i in range(A.shape[0]):
        x00, x01, x10, x11 = dt * A[i, 0, 0], dt * A[i, 0, 1], dt * A[i, 1, 0], dt * A[i, 1, 1]
        s = 0.5 * (x00 + x11)
        q = 0.25 * (x00 - x11) ** 2 + x01 * x10  # s² − det X
        good[i] = q > q_min
        if not good[i]:
            continue
        r = math.sqrt(q)
        es = math.exp(s)
        ch = es * math.cosh(r)
        sh = es * math.sinh(r) / r
        Phi[i, 0, 0] = ch + sh * (x00 - s)
        Phi[i, 0, 1] = sh * x01
        Phi[i, 1, 0] = sh * x10
        Phi[i, 1, 1] = ch + sh * (x11 - s)
        lam_m, lam_p = s - r, s + r
        f_m = math.expm1(lam_m) / lam_m if lam_m != 0.0 else 1.0  # φ₁(λ₋), φ₁(0) = 1
        f_p = math.expm1(lam_p) / lam_p if lam_p != 0.0 else 1.0
        dd = (f_p - f_m) / (2.0 * r)
        Gamma[i, 0, 0] = dt * (f_m + dd * (x00 - lam_m))
        Gamma[i, 0, 1] = dt * dd * x01
        Gamma[i, 1, 0] = dt * dd * x10
        Gamma[i, 1, 1] = dt * (f_m + dd * (x11 - lam_m))


def horizon_model(lin: StackedLinearization, dt: float, N: int, aux: Trajectory | None = None) -> HorizonModel:
    """Eq. (9) at the auxiliary samples i = 0..N−1, discretized exactly (zero-order hold).

    The paper's piecewise time-invariant model, from the first N stacked linearizations; with
    ``lin.C`` (``pitch_coupling``) also C̄ and z̄ at the stage middles of the auxiliary trajectory.
    """
    Phi, Gamma = zoh_closed_form(lin.A[:N], dt)
    C = z_bar = None
    if lin.C is not None:
        if aux is None:
            raise ValueError("the coupled pitch model needs the auxiliary trajectory")
        C, z_bar = lin.C[:N], stage_middles(aux.q, aux.nu, N)
    return HorizonModel(
        A=lin.A[:N],
        B=lin.B[:N],
        f_bar=lin.f_bar[:N],
        Phi=Phi,
        Gamma=Gamma,
        Psi_inv=lin.Psi_inv[:N],
        Psi_inv_alpha=lin.Psi_inv_alpha[:N],
        dtau_dqa=None if lin.dtau_dqa is None else lin.dtau_dqa[:N],
        C=C,
        z_bar=z_bar,
    )


def rollout(q0: np.ndarray, nu0: np.ndarray, U: np.ndarray, model: HorizonModel, dt: float) -> Trajectory:
    """Predicted states x^{k+i|k}, i = 0..N, from the current state and inputs U (shape (N, n_u)).

    v, ω, v_a, q_a follow the double integrator exactly; η follows the discretized eq. (9);
    (x, y, θ) follow eq. (1) with a midpoint rule (both as compiled loops over the stages).
    """
    N = U.shape[0]
    q = np.empty((N + 1, q0.size))
    nu = np.empty((N + 1, nu0.size))
    _integrate_kinematics(q0, nu0, U, float(dt), q, nu)
    extra = np.zeros(N)
    if model.C is not None:  # C̄_i (z_m,i − z̄_m,i): z_m from the double integrator just integrated
        extra = np.einsum("kj,kj->k", model.C, stage_middles(q, nu, N) - model.z_bar)
    _integrate_pitch(float(q0[3]), float(nu0[2]), U, model.B, model.f_bar, extra, model.Phi, model.Gamma, q, nu)
    return Trajectory(q=q, nu=nu, u=U.copy())


@kernel("void(f8[:], f8[:], f8[:, :], f8, f8[:, :], f8[:, :])")
def _integrate_kinematics(q0, nu0, U, dt, q, nu):
    """Rows 0..N of q, ν but the pitch: the double integrator and eq. (1).

    (v, ω, v_a) += δ u exactly (u = (v̇, ω̇, u_a)), (θ, q_a) += δ (ω, v_a) + δ²/2 (ω̇, u_a), (x, y)
    by the midpoint rule on eq. (1).
    """
    N, n_u = U.shape
    q[0, :] = q0
    nu[0, :] = nu0
    for i in range(N):
        v, w = nu[i, 0], nu[i, 1]
        u_v, u_w = U[i, 0], U[i, 1]
        th = q[i, 2]
        th_mid = th + 0.5 * dt * w + 0.125 * dt * dt * u_w
        ds = dt * (v + 0.5 * dt * u_v)
        q[i + 1, 0] = q[i, 0] + ds * math.cos(th_mid)
        q[i + 1, 1] = q[i, 1] + ds * math.sin(th_mid)
        q[i + 1, 2] = th + dt * w + 0.5 * dt * dt * u_w
        nu[i + 1, 0] = v + dt * u_v
        nu[i + 1, 1] = w + dt * u_w
        for j in range(2, n_u):  # the arm: q_a at q index j + 2, v_a at ν index j + 1
            va = nu[i, j + 1]
            q[i + 1, j + 2] = q[i, j + 2] + dt * va + 0.5 * dt * dt * U[i, j]
            nu[i + 1, j + 1] = va + dt * U[i, j]


@kernel("void(f8, f8, f8[:, :], f8[:, :, :], f8[:, :], f8[:], f8[:, :, :], f8[:, :, :], f8[:, :], f8[:, :])")
def _integrate_pitch(phi, v_phi, U, B, f_bar, extra, Phi, Gamma, q, nu):
    """Eq. (9) discretized: η_{i+1} = Φ_i η_i + Γ_i (B_i u_i + f̄_i + (0, extra_i)), into q[:, 3], ν[:, 2]."""
    N, n_u = U.shape
    q[0, 3] = phi
    nu[0, 2] = v_phi
    for i in range(N):
        f0, f1 = f_bar[i, 0], f_bar[i, 1] + extra[i]
        for j in range(n_u):
            f0 += B[i, 0, j] * U[i, j]
            f1 += B[i, 1, j] * U[i, j]
        d0 = Gamma[i, 0, 0] * f0 + Gamma[i, 0, 1] * f1
        d1 = Gamma[i, 1, 0] * f0 + Gamma[i, 1, 1] * f1
        phi, v_phi = Phi[i, 0, 0] * phi + Phi[i, 0, 1] * v_phi + d0, Phi[i, 1, 0] * phi + Phi[i, 1, 1] * v_phi + d1
        q[i + 1, 3] = phi
        nu[i + 1, 2] = v_phi
