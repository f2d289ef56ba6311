"""BatchPitchDynamics.linearize_many against the per-sample construction written out in full."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics, PitchDynamics
from wipmpc.robot.description import load_robot
from wipmpc.robot.joint_dynamics import JointFriction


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


def _samples(robot, K: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = np.zeros((K, robot.nq))
    q[:, :3] = rng.normal(0, 1, (K, 3))
    q[:, 3] = rng.normal(0, 0.2, K)
    q[:, 4:] = rng.uniform(-1.0, 1.5, (K, robot.n_a))
    return q, rng.normal(0, 0.5, (K, robot.nv)), rng.normal(0, 1, (K, robot.n_u))


def _friction(robot, damping: float, coulomb: float) -> JointFriction:
    nvp = robot.model.nv
    return JointFriction(np.full(nvp, damping), np.full(nvp, coulomb), {}, modeled=True)


def test_samples_made_at_another_estimate_linearize_as_if_made_now():
    """The preparation's identity: ∂rnea/∂q moved along ∂(M_pin G_φ)/∂q equals the derivatives at the new v̇_φ."""
    robot = load_robot("alter_ego")
    batch = BatchPitchDynamics(robot)
    rng = np.random.default_rng(5)
    q, nu, u = _samples(robot, 6, 11)
    batch.set_disturbance(rng.normal(0, 2, robot.nv), _friction(robot, 0.3, 0.2))
    early = batch.rigid_body_samples(q, nu, u, sensitivity=True)
    batch.set_disturbance(rng.normal(0, 2, robot.nv), _friction(robot, 0.8, 0.5))  # the next estimate
    late = batch.linearize_samples(early, torque_configuration=True, pitch_coupling=True)
    now = batch.linearize_many(q, nu, u, torque_configuration=True, pitch_coupling=True)
    for name in ("A", "B", "f_value", "f_bar", "Psi_inv", "Psi_inv_alpha", "dtau_dqa", "C"):
        np.testing.assert_allclose(getattr(late, name), getattr(now, name), rtol=1e-10, atol=1e-10, err_msg=name)
    # without the move, A_η's pitch row would be the old acceleration's: the test can tell them apart
    stale = dataclasses.replace(early, dq_dvphi=np.zeros_like(early.dq))
    assert np.max(np.abs(batch.linearize_samples(stale).A[:, 1, 0] - now.A[:, 1, 0])) > 1e-6


def test_samples_completed_at_the_current_estimate_and_their_guards():
    """The preparation's shape: rows 1..K−2 made at an old estimate, rows 0 and K−1 completed now."""
    robot = load_robot("alter_ego")
    batch = BatchPitchDynamics(robot)
    q, nu, u = _samples(robot, 5, 2)
    batch.set_disturbance(np.full(robot.nv, 0.5), _friction(robot, 0.4, 0.3))
    placeholder = q.copy(), nu.copy(), u.copy()
    for a in placeholder:
        a[[0, 4]] = 0.0
    early = batch.rigid_body_samples(*placeholder, sensitivity=True, pending=(0, 4))
    batch.set_disturbance(np.full(robot.nv, -0.7), _friction(robot, 0.9, 0.1))
    done = batch.complete_samples(early, (0, 4), q[[0, 4]], nu[[0, 4]], u[[0, 4]])
    joined = batch.linearize_samples(done, torque_configuration=True, pitch_coupling=True)
    now = batch.linearize_many(q, nu, u, torque_configuration=True, pitch_coupling=True)
    for name in ("A", "B", "f_bar", "Psi_inv", "Psi_inv_alpha", "dtau_dqa", "C"):
        np.testing.assert_allclose(getattr(joined, name), getattr(now, name), rtol=1e-10, atol=1e-10, err_msg=name)
    np.testing.assert_array_equal(joined.A[[0, 4]], now.A[[0, 4]])  # the completed rows: made now, as is
    fresh = batch.rigid_body_samples(q, nu, u)
    batch.set_disturbance(np.full(robot.nv, 0.1))
    with pytest.raises(ValueError, match="dq_dvphi"):  # made at another estimate without the sensitivity
        batch.linearize_samples(fresh)
    plain = batch.rigid_body_samples(*placeholder, pending=(0, 4))
    batch.set_disturbance(np.full(robot.nv, 0.2))
    with pytest.raises(ValueError, match="dq_dvphi"):
        batch.complete_samples(plain, (0, 4), q[[0, 4]], nu[[0, 4]], u[[0, 4]])
    batch.model_changed()
    with pytest.raises(ValueError, match="model"):  # an adaptation rewrote the inertias since
        batch.linearize_samples(done)
    with pytest.raises(ValueError, match="model"):
        batch.complete_samples(early, (0, 4), q[[0, 4]], nu[[0, 4]], u[[0, 4]])
