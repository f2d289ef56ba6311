"""The straightforward constructions the library's controller is checked against.

Each function here builds one piece of the IS-MPC QP the plain way, stage by stage, as the paper
writes it; :class:`ReferenceISMPC` assembles the whole QP from them every step and solves it in one
call. The library has one path (batched evaluations, a builder made once, updated per step); the
tests assert that it computes the same (qpmpc's "update equals rebuild").
"""

from __future__ import annotations

import time

import numpy as np

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC, Plan
from wipmpc.ismpc.cost import arm_cost, heading_jacobian, input_cost
from wipmpc.ismpc.heading import heading_cost, heading_of_step
from wipmpc.ismpc.pitch_cost import pitch_cost
from wipmpc.ismpc.prediction import HorizonModel, Trajectory, auxiliary_trajectory, zoh_discretize
from wipmpc.ismpc.qp import QP, with_soft_rows
from wipmpc.ismpc.stability import TerminalPitch, terminal_pitch
from wipmpc.ismpc.state_limits import limit_rows
from wipmpc.ismpc.trust_region import add_trust_region
from wipmpc.solvers.registry import solve_qp


def linearize_horizon(pitch: PitchDynamics, aux: Trajectory, dt: float) -> HorizonModel:
    """Eq. (9) at every auxiliary sample i = 0..N−1 (the paper's piecewise time-invariant model)."""
    N, n_u = aux.u.shape
    A = np.empty((N, 2, 2))
    B = np.empty((N, 2, n_u))
    f_bar = np.empty((N, 2))
    Psi_inv = np.empty((N, n_u, n_u))
    Psi_inv_alpha = np.empty((N, n_u))
    for i in range(N):
        lin = pitch.linearize(aux.q[i], aux.nu[i], aux.u[i])
        A[i], B[i], f_bar[i] = lin.A, lin.B, lin.f_bar
        Psi_inv[i], Psi_inv_alpha[i] = lin.Psi_inv, lin.Psi_inv_alpha
    Phi, Gamma = zoh_discretize(A, dt)
    return HorizonModel(A=A, B=B, f_bar=f_bar, Phi=Phi, Gamma=Gamma, Psi_inv=Psi_inv, Psi_inv_alpha=Psi_inv_alpha)


def rollout(q0: np.ndarray, nu0: np.ndarray, U: np.ndarray, model: HorizonModel, dt: float) -> Trajectory:
    """Predicted states x^{k+i|k}, i = 0..N, stage by stage.

    v, ω, v_a, q_a follow the double integrator exactly; η follows the discretized eq. (9);
    (x, y, θ) follow eq. (1) with a midpoint rule.
    """
    N = U.shape[0]
    q = np.empty((N + 1, q0.size))
    nu = np.empty((N + 1, nu0.size))
    q[0], nu[0] = q0, nu0
    for i in range(N):
        u = U[i]
        qi, vi = q[i], nu[i]
        nxt_q, nxt_v = q[i + 1], nu[i + 1]
        nxt_v[0] = vi[0] + dt * u[0]
        nxt_v[1] = vi[1] + dt * u[1]
        nxt_v[3:] = vi[3:] + dt * u[2:]
        nxt_q[4:] = qi[4:] + dt * vi[3:] + 0.5 * dt * dt * u[2:]
        nxt_q[2] = qi[2] + dt * vi[1] + 0.5 * dt * dt * u[1]
        v_mid = vi[0] + 0.5 * dt * u[0]
        th_mid = qi[2] + 0.5 * dt * vi[1] + 0.125 * dt * dt * u[1]
        nxt_q[0] = qi[0] + dt * v_mid * np.cos(th_mid)
        nxt_q[1] = qi[1] + dt * v_mid * np.sin(th_mid)
        eta = np.array([qi[3], vi[2]])
        eta_next = model.Phi[i] @ eta + model.Gamma[i] @ (model.B[i] @ u + model.f_bar[i])
        nxt_q[3], nxt_v[2] = eta_next
    return Trajectory(q=q, nu=nu, u=U.copy())


def initial_auxiliary(q: np.ndarray, nu: np.ndarray, N: int) -> Trajectory:
    """First iteration (footnote 2's zero inputs): x^k held at every sample."""
    return Trajectory(q=np.tile(q, (N + 1, 1)), nu=np.tile(nu, (N + 1, 1)), u=np.zeros((N, nu.size - 1)))


def stability_row(model: HorizonModel, eta0: np.ndarray, tail: TerminalPitch) -> tuple[np.ndarray, float]:
    """Eq. (13) as a_s·U = b_s: η^{k+N} = Φ_{N−1}⋯Φ_0 η^k + Σ_i Φ_{N−1}⋯Φ_{i+1} Γ_i (B_i u_i + f̄_i)."""
    N, _, n_u = model.B.shape
    row = np.empty((N, n_u))
    p = tail.w.copy()
    const = 0.0
    for i in range(N - 1, -1, -1):
        pG = p @ model.Gamma[i]
        row[i] = pG @ model.B[i]
        const += pG @ model.f_bar[i]
        p = p @ model.Phi[i]
    const += p @ eta0
    return row.reshape(-1), float(tail.eta_u_target - const)


def torque_limit_rows(model: HorizonModel, tau_limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15) as G U ≤ h: Ψ̄⁻¹ u ≤ Ψ̄⁻¹ᾱ + τ_M and −Ψ̄⁻¹ u ≤ τ_M − Ψ̄⁻¹ᾱ, block-diagonal."""
    N, n_u, _ = model.Psi_inv.shape
    blocks = np.zeros((N, n_u, N, n_u))
    idx = np.arange(N)
    blocks[idx, :, idx, :] = model.Psi_inv
    D = blocks.reshape(N * n_u, N * n_u)
    upper = (model.Psi_inv_alpha + tau_limit).reshape(-1)
    lower = (model.Psi_inv_alpha - tau_limit).reshape(-1)
    return np.vstack([D, -D]), np.concatenate([upper, -lower])


def configuration_torque_rows(
    pitch: PitchDynamics,
    model: HorizonModel,
    aux: Trajectory,
    q: np.ndarray,
    nu: np.ndarray,
    dt: float,
    tau_limit: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``torque_configuration``: the rows of (15) plus ∂τ/∂z (z^{k+i} − z̄^{k+i}), stage by stage.

    z = (q_a, v, ω, v_a) (the columns of φ and v_φ are zero); ∂τ/∂z by central differences of
    ``pitch.torque`` at (x̄^{k+i}, ū^{k+i}); z^{k+i} as an affine function of U built stage by stage:
    ν_lin and q_a by the sums of the held inputs (η by the recursion of (9), unused), for every
    joint (the wheels' too).
    """
    N, n_u, _ = model.Psi_inv.shape
    n_a, nq, nv = n_u - 2, q.size, nu.size
    nz = 1 + n_a + nv
    Zs, z0s = np.zeros((N, nz, N, n_u)), np.zeros((N, nz))
    row_eta, c_eta = np.zeros((2, N, n_u)), np.array([q[3], nu[2]])
    lin = np.r_[0, 1, 3:nv]
    for i in range(N):
        Zs[i, 0], Zs[i, 1 + n_a + 2] = row_eta[0], row_eta[1]
        z0s[i, 0], z0s[i, 1 + n_a + 2] = c_eta
        z0s[i, 1 : 1 + n_a] = q[4:] + i * dt * nu[3:]
        z0s[i, 1 + n_a :] = nu
        for j in range(i):
            for c, k in enumerate(lin):
                Zs[i, 1 + n_a + k, j, c] = dt  # ν_lin^{k+i} = ν_lin^k + δ Σ_{j<i} u_j
            for a in range(n_a):
                Zs[i, 1 + a, j, 2 + a] = dt * dt * (i - j - 0.5)
        row_eta = np.einsum("ab,bju->aju", model.Phi[i], row_eta)
        row_eta[:, i] += model.Gamma[i] @ model.B[i]
        c_eta = model.Phi[i] @ c_eta + model.Gamma[i] @ model.f_bar[i]
    G_blocks = np.zeros((N, n_u, N, n_u))
    upper, lower = np.empty((N, n_u)), np.empty((N, n_u))
    eps = 1e-6
    for i in range(N):
        q_bar, nu_bar, u_bar = aux.q[i], aux.nu[i], aux.u[i]
        D = np.zeros((n_u, nz))
        for c in range(nz):
            dq, dnu = np.zeros(nq), np.zeros(nv)
            if c == 0:
                dq[3] = eps
            elif c <= n_a:
                dq[3 + c] = eps
            else:
                dnu[c - 1 - n_a] = eps
            D[:, c] = (
                pitch.torque(q_bar + dq, nu_bar + dnu, u_bar) - pitch.torque(q_bar - dq, nu_bar - dnu, u_bar)
            ) / (2 * eps)
        D[:, [0, 3 + n_a]] = 0.0  # and z leaves out the pitch (φ, v_φ)
        z_bar = np.r_[q_bar[3], q_bar[4:], nu_bar]
        G_blocks[i, :, i, :] = model.Psi_inv[i]
        G_blocks[i] += np.einsum("uz,zjv->ujv", D, Zs[i])
        offset = D @ (z0s[i] - z_bar)
        upper[i] = model.Psi_inv_alpha[i] - offset + tau_limit
        lower[i] = model.Psi_inv_alpha[i] - offset - tau_limit
    T = G_blocks.reshape(N * n_u, N * n_u)
    return np.vstack([T, -T]), np.concatenate([upper.reshape(-1), -lower.reshape(-1)])


def task_cost(
    J: np.ndarray,
    h: np.ndarray,
    v_phi_bar: np.ndarray,
    r_d: np.ndarray,
    r_d_dot: np.ndarray,
    nu_lin0: np.ndarray,
    cfg: ISMPCConfig,
    heading_lin: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """L_r = Σ_{i=1..N} ‖J(q̄^{k+i}) ν^{k+i} − ṙ_r^{k+i}‖²_{W_r}, ṙ_r = ṙ_d + K (r_d − h(q̄)) (16).

    Built as the stacked least-squares residual A U − b; v_φ is taken from the auxiliary trajectory.
    With ``heading_lin`` = (j_i = ∂(J ν̄)/∂θ, θ̄^{k+i}, θ^k) the stage velocity also has
    j_i (θ^{k+i} − θ̄^{k+i}), θ^{k+i} = θ^k + i δ ω^k + δ² Σ_{j<i} (i − j − ½) ω̇^{k+j}, built entry by entry.
    """
    N, m, nv = J.shape
    lin = np.r_[0, 1, 3:nv]
    J_lin = J[:, :, lin]
    n_u = lin.size
    r_dot_r = r_d_dot + cfg.K * (r_d - h)  # eq. (16)
    b = r_dot_r - np.einsum("imk,k->im", J_lin, nu_lin0) - J[:, :, 2] * v_phi_bar[:, None]
    mask = np.tril(np.ones((N, N)))  # stage i (1..N) depends on u_j for j ≤ i − 1
    A = (cfg.delta_p * mask[:, None, :, None]) * J_lin[:, :, None, :]
    if heading_lin is not None:
        j_th, theta_bar, theta0 = heading_lin
        dt = cfg.delta_p
        for r in range(N):  # stage i = r + 1
            i = r + 1
            b[r] -= j_th[r] * (theta0 + i * dt * nu_lin0[1] - theta_bar[r])
            for jj in range(i):
                A[r, :, jj, 1] += dt * dt * (i - jj - 0.5) * j_th[r]
    A = A.reshape(N * m, N * n_u)
    w = np.tile(cfg.W_r, N)
    Aw = A * w[:, None]
    return A.T @ Aw, -Aw.T @ b.reshape(-1)


def reference_inputs(task, q_bar: np.ndarray, r_d_dot: np.ndarray, cfg: ISMPCConfig) -> np.ndarray:
    """u_r^{k+i}, i = 0..N−1 (``reference_feedforward``), sample by sample.

    ν_b^{k+i} solves J_b(q̄^{k+i}) ν_b = ṙ_d^{k+i} (J_b the (v, ω) columns of J, square for a ground
    task); u_r^{k+i} = ((ν_b^{k+i+1} − ν_b^{k+i}) / δ, 0 for the arms).
    """
    N = q_bar.shape[0] - 1
    nu_b = [np.linalg.solve(task.value_and_jacobian(q_bar[i])[1][:, :2], r_d_dot[i]) for i in range(N + 1)]
    u = np.zeros((N, cfg.W_u.size))
    for i in range(N):
        u[i, :2] = (nu_b[i + 1] - nu_b[i]) / cfg.delta_p
    return u


class ReferenceISMPC(ISMPC):
    """The controller with every step's QP assembled from scratch from the functions above.

    The QP is over (U, slacks) with every row (torque rows (15), the stability row (13), the soft
    state-limit rows), solved in one backend call (``config.solver`` through qpsolvers or a
    direct backend); eq. (17), the fallback, the prediction and the disturbance estimate are the
    library's (the per-sample evaluations of ``self.pitch`` see the same estimate ŵ).
    """

    def _plan(self, t: float, state: RobotState) -> Plan:
        cfg, robot = self.config, self.robot
        N, dt = cfg.horizon, cfg.delta_p
        q, nu = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        c0, t0 = time.thread_time(), time.perf_counter()
        if self.previous is None:
            aux = initial_auxiliary(q, nu, N)  # eq. (8), first iteration
        else:
            aux = auxiliary_trajectory(q, nu, self.previous, cfg.dt / dt)  # eq. (8)
        model = linearize_horizon(self.pitch, aux, dt)  # eq. (9)
        tail = terminal_pitch(self.pitch, aux.q[N])  # eqs. (10)-(12)
        m = self.task.dim
        h = np.empty((N, m))
        J = np.empty((N, m, robot.nv))
        for i in range(1, N + 1):
            h[i - 1], J[i - 1] = self.task.value_and_jacobian(aux.q[i])
        t1 = time.perf_counter()
        r_d, r_d_dot = self.reference.evaluate(t + dt * np.arange(1, N + 1))
        heading = heading_of_step(q, aux, r_d, h, cfg)
        r_d, r_d_dot = self._shaper(r_d, r_d_dot, h, J, nu, heading)  # (16) bounded by what the robot can do
        heading_lin = None
        if cfg.heading_linearization:
            j_theta = heading_jacobian(self.task, aux.q[1:], aux.nu[1:], J, h, cfg.K)
            heading_lin = (j_theta, aux.q[1:, 2], float(q[2]))
        H_r, g_r = task_cost(J, h, aux.nu[1:, 2], r_d, r_d_dot, np.r_[nu[:2], nu[3:]], cfg, heading_lin)
        q_pref = None
        if self.posture is not None:  # the preferred postures of L_a with torque margin (the library's)
            w = self.pitch.w if self.estimator is not None else None
            q_pref = self.posture.update(q, w, t + dt * np.arange(N), self.reference.evaluate)
        H_a, g_a = arm_cost(q[4:], nu[3:], N, robot.n_u, cfg, q_pref)
        if cfg.W_pitch > 0:
            H_p, g_p = pitch_cost(model, np.array([q[3], nu[2]]), tail.eta_star, cfg.W_pitch)
            H_a, g_a = H_a + H_p, g_a + g_p
        if cfg.torque_configuration:
            G, h_in = configuration_torque_rows(self.pitch, model, aux, q, nu, dt, robot.tau_limit)
        else:
            G, h_in = torque_limit_rows(model, robot.tau_limit)  # eq. (15)
        A = b = None
        if cfg.stability_constraint:
            row, rhs = stability_row(model, np.array([q[3], nu[2]]), tail)  # eq. (13)
            A, b = row[None, :], np.array([rhs])
        H, g = input_cost(N, cfg) + H_r + H_a, g_r + g_a
        if cfg.reference_feedforward:  # L_u = Σ ‖u − u_r‖²_{W_u}: the gradient's −W_u u_r
            t_all = t + dt * np.arange(0, N + 1)
            u_r = reference_inputs(self.task, aux.q, self.reference.evaluate(t_all)[1], cfg)
            g = g - np.tile(cfg.W_u, N) * u_r.reshape(-1)
        add_trust_region(H, g, aux.u, cfg.W_u, self._trust.rho)
        if heading is not None:
            H_t, g_t = heading_cost(float(nu[1]), heading[0], heading[1], N, robot.n_u, dt)
            H, g = H + H_t, g + g_t
        qp = QP(H=H, g=g, G=G, h=h_in, A=A, b=b)
        warm = aux.u.reshape(-1)
        n_slack = 0
        if cfg.state_limits is not None:
            rows = limit_rows(cfg.state_limits, q, nu, N, dt, robot.actuated_names)
            qp = with_soft_rows(
                qp, rows.C, rows.P, rows.d, cfg.state_limits.slack_linear, cfg.state_limits.slack_quadratic
            )
            n_slack = rows.n_slack
            warm = np.r_[warm, np.zeros(n_slack)]
        t2 = time.perf_counter()
        result = solve_qp(qp, cfg.solver, warm_start=warm)
        t3 = time.perf_counter()
        if result.ok:
            U, slack = result.x[: N * robot.n_u].reshape(N, robot.n_u), result.x[N * robot.n_u :]
        else:
            U, slack = self._fallback(t, aux, result, n_slack, (model, q, nu, tail))
        return self._finish(
            t, q, nu, U, slack, aux, model, tail, result, (c0, t0, t1, t2, t3),
            qp_factory=lambda: qp, qp_solution=result.x if result.ok else None,
        )  # fmt: skip


def lockstep(problem, configs: dict, steps: int, plant_robot=None) -> dict:
    """Controllers on the same states, the oracle's torques driving the reduced plant; their plans per step.

    ``configs`` maps a name to an ISMPCConfig; the one named "reference" runs :class:`ReferenceISMPC`.
    ``plant_robot``: the plant's robot (e.g. a perturbed copy), default the controllers'.
    """
    from wipmpc.plants.reduced import ReducedModelPlant

    ctrls = {
        k: (ReferenceISMPC if k == "reference" else ISMPC)(problem.robot, problem.task, problem.reference, c)
        for k, c in configs.items()
    }
    plant = ReducedModelPlant(problem.robot if plant_robot is None else plant_robot)
    plant.reset(problem.initial_state)
    state = plant.state
    plans: dict = {k: [] for k in ctrls}
    for k in range(steps):
        for name, c in ctrls.items():
            plans[name].append(c.plan(k * problem.config.dt, state))
        state = plant.step(plans["reference"][-1].tau, problem.config.dt)
    return plans
