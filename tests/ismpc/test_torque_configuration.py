"""The torque rows (15) linearized in the state (``torque_configuration``, opt-in)."""

from __future__ import annotations

import dataclasses

import numpy as np

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.problem import build_problem
from wipmpc.robot.description import load_robot
from wipmpc.scenarios.schema import load_scenario


def _tau(lin, u):
    return np.einsum("kij,kj->ki", lin.Psi_inv, u) - lin.Psi_inv_alpha


def test_state_derivative_of_the_torque_map_matches_finite_differences():
    robot = load_robot("alter_ego")
    pitch = BatchPitchDynamics(robot)
    rng = np.random.default_rng(0)
    K = 3
    q = np.zeros((K, robot.nq))
    q[:, 3] = 0.05
    q[:, 4:] = rng.uniform(0, 1.5, (K, robot.n_a))
    nu = rng.normal(0, 0.3, (K, robot.nv))
    u = rng.normal(0, 1, (K, robot.n_u))
    pitch.set_disturbance(rng.normal(0, 1, robot.nv))
    D = pitch.linearize_many(q, nu, u, True).dtau_dqa
    cols = [(0, 3)] + [(0, 4 + a) for a in range(robot.n_a)] + [(1, b) for b in range(robot.nv)]
    assert D.shape == (K, robot.n_u, len(cols))
    e = 1e-6
    for c, (which, idx) in enumerate(cols):
        plus, minus = [q.copy(), nu.copy()], [q.copy(), nu.copy()]
        plus[which][:, idx] += e
        minus[which][:, idx] -= e
        fd = (_tau(pitch.linearize_many(*plus, u), u) - _tau(pitch.linearize_many(*minus, u), u)) / (2 * e)
        np.testing.assert_allclose(D[:, :, c], fd, atol=1e-6)


def test_torque_rows_follow_the_predicted_state():
    """z^{k+i} = Z_i U + z_0 is the roll-out of U, and the rows predict the torque there better than (15)."""
    problem = build_problem(load_scenario("helix"))
    cfg = dataclasses.replace(problem.config, torque_configuration=True)
    controller = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    state = problem.initial_state
    for k in range(30):
        plan = controller.plan(0.02 * k, state)
        state = RobotState(q=plan.prediction.q[1].copy(), nu=plan.prediction.nu[1].copy())
    b = controller._builder
    N, n_u = plan.U.shape
    z = np.einsum("izc,c->iz", b._Z, plan.U.reshape(-1)) + b._z0
    pred = plan.prediction
    np.testing.assert_allclose(z, np.concatenate([pred.q[:N, 3:4], pred.q[:N, 4:], pred.nu[:N]], axis=1), atol=1e-9)
    # the QP's torques (rows of the full QP) against the exact torque map along the prediction
    qp = plan.qp
    n = N * n_u
    G = qp.G.toarray() if hasattr(qp.G, "toarray") else qp.G
    tau_qp = (G[:n, :n] @ plan.U.reshape(-1) - (qp.h[:n] - np.tile(problem.robot.tau_limit, N))).reshape(N, n_u)
    exact = BatchPitchDynamics(problem.robot)
    exact.set_disturbance(controller.pitch.w)
    lin = exact.linearize_many(pred.q[:N], pred.nu[:N], plan.U)
    tau_exact = _tau(lin, plan.U)
    tau_frozen = np.einsum("kij,kj->ki", plan.model.Psi_inv, plan.U) - plan.model.Psi_inv_alpha
    arms = slice(2, None)
    assert np.abs(tau_qp - tau_exact)[:, arms].max() < np.abs(tau_frozen - tau_exact)[:, arms].max()
    # eq. (17): the first stage is the frozen map (q̄^k = q^k)
    np.testing.assert_allclose(tau_qp[0], tau_frozen[0], atol=1e-9)


def test_default_is_off():
    problem = build_problem(load_scenario("helix"))
    assert not problem.config.torque_configuration
