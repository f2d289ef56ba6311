"""BatchPitchDynamics.linearize_many against the per-sample construction written out in full."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics, PitchDynamics
from wipmpc.robot.description import load_robot


def _per_sample(pitch: PitchDynamics, q: np.ndarray, nu: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """Eq. (9), the torque map (15) and ∂τ/∂(φ, q_a, ν) at one sample, from M, c and the RNEA derivatives."""
    robot = pitch.robot
    q_pin, v_pin, M, c = pitch._pin_terms(q, nu)
    a0, b = pitch.pitch_acceleration_affine(M, c)
    a_phi = a0 + b @ u
    nu_dot = np.zeros(robot.nv)
    nu_dot[pitch.rows] = u
    nu_dot[2] = a_phi
    data = robot.model.createData()
    dq, dv, _ = pin.computeRNEADerivatives(robot.model, data, q_pin, v_pin, robot.G_pin @ nu_dot)
    if pitch.friction is not None:
        dv = dv + np.diag(pitch.friction.torque_pin_derivative(v_pin))
    G, nT = robot.G_pin, robot.G_pin @ pitch.n
    g_a = pitch.n @ M[:, 2]
    A = np.array([[0.0, 1.0], [-(nT @ dq[:, robot.pitch_v_index]) / g_a, -(nT @ dv @ G[:, 2]) / g_a]])
    Psi_inv, Psi_inv_alpha = pitch.torque_map(M, c)
    R = np.column_stack([dq[:, robot.pitch_v_index], dq[:, robot.idx_v_a], dv @ G])
    da_phi = (nT @ R) / -g_a
    dtau = pitch.E_pinv @ (G.T @ R + np.outer(M[:, 2], da_phi))
    return A, b, a_phi, Psi_inv, Psi_inv_alpha, dtau


@pytest.mark.parametrize("disturbed", [False, True])
def test_linearize_many_equals_the_per_sample_construction(disturbed: bool):
    robot = load_robot("alter_ego")
    batch = BatchPitchDynamics(robot)
    rng = np.random.default_rng(3)
    K = 7
    q = np.zeros((K, robot.nq))
    q[:, :3] = rng.normal(0, 1, (K, 3))
    q[:, 3] = rng.normal(0, 0.2, K)
    q[:, 4:] = rng.uniform(-1.0, 1.5, (K, robot.n_a))
    nu = rng.normal(0, 0.5, (K, robot.nv))
    u = rng.normal(0, 1, (K, robot.n_u))
    if disturbed:
        batch.set_disturbance(rng.normal(0, 2, robot.nv))
    lin = batch.linearize_many(q, nu, u, torque_configuration=True)
    for k in range(K):
        A, b, a_phi, Psi_inv, Psi_inv_alpha, dtau = _per_sample(batch, q[k], nu[k], u[k])
        np.testing.assert_allclose(lin.A[k], A, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lin.B[k, 1], b, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lin.f_value[k], [nu[k, 2], a_phi], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lin.Psi_inv[k], Psi_inv, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lin.Psi_inv_alpha[k], Psi_inv_alpha, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lin.dtau_dqa[k], dtau, rtol=1e-12, atol=1e-11)
