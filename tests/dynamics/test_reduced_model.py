"""The reduced nonholonomic model, eqs. (1)-(3), and the partial feedback linearization (4)-(6)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from tests.conftest import random_state
from wipmpc.dynamics.feedback_linearization import PitchDynamics, f_eta, fl_terms, torque_from_input
from wipmpc.dynamics.reduced_model import (
    RobotState,
    actuation_matrix,
    dynamics_terms,
    forward_dynamics,
    kinematic_map,
    mechanical_energy,
    q_dot,
)
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.robot.description import DATA_DIR, build_robot, load_joint_map


def test_paper_numbers(robot):
    assert robot.total_mass == pytest.approx(21.32, abs=1e-9)
    assert robot.R == pytest.approx(0.13)
    assert robot.a == pytest.approx(0.248)
    assert robot.n_a == 4
    np.testing.assert_allclose(robot.tau_limit, [10, 10, 6, 1.1, 6, 1.1])


def test_E_is_eq3(robot):
    R, a, n_a = robot.R, robot.a, robot.n_a
    expected = np.zeros((3 + n_a, 2 + n_a))
    expected[0, :2] = 1 / R
    expected[1, :2] = (a / R, -a / R)
    expected[2, :2] = -1
    expected[3:, 2:] = np.eye(n_a)
    np.testing.assert_array_equal(actuation_matrix(robot), expected)


def test_rolling_without_slipping(robot):
    """G_pin makes both wheel contact points still, whatever (q, ν)."""
    rng = np.random.default_rng(0)
    model, data = robot.model, robot.model.createData()
    for _ in range(20):
        q, nu = random_state(rng, robot)
        q[3] = 0.0 if rng.random() < 0.3 else q[3]
        pin.forwardKinematics(model, data, robot.pin_configuration(q), robot.pin_velocity(nu))
        for jid in robot.wheel_joint_ids:
            v = pin.getVelocity(model, data, jid, pin.LOCAL_WORLD_ALIGNED)
            contact = v.linear + np.cross(v.angular, np.array([0.0, 0.0, -robot.R]))
            np.testing.assert_allclose(contact, 0.0, atol=1e-12)


def test_kinematic_map_matches_q_dot(robot):
    rng = np.random.default_rng(1)
    q, nu = random_state(rng, robot)
    np.testing.assert_allclose(kinematic_map(q) @ nu, q_dot(q, nu))


def _energy_drift(robot, substep_s: float) -> tuple[float, float, float]:
    plant = ReducedModelPlant(robot, substep_s=substep_s)
    q = np.r_[0.0, 0.0, 0.3, 0.1, 0.4, 0.8, -0.3, 0.5]
    nu = np.r_[0.2, 0.3, 0.0, 0.5, -0.5, 0.3, 0.0]
    plant.reset(RobotState(q, nu))
    data = robot.model.createData()
    e0 = mechanical_energy(robot, data, q, nu)
    drift, max_pitch = 0.0, 0.0
    for _ in range(100):  # 2 s: the unactuated body falls over and the arms swing
        s = plant.step(np.zeros(robot.n_u), 0.02)
        drift = max(drift, abs(mechanical_energy(robot, data, s.q, s.nu) - e0))
        max_pitch = max(max_pitch, abs(s.q[3]))
    return drift, e0, max_pitch


def test_energy_conserved_without_torques(robot):
    """No torque, no friction, ideal rolling: mechanical energy is constant over free motion.

    What drift remains is the integrator's: it shrinks by ~2⁴ when the RK4 step is halved.
    """
    drift_fine, e0, max_pitch = _energy_drift(robot, 0.0005)
    drift_coarse, _, _ = _energy_drift(robot, 0.001)
    assert max_pitch > 1.0  # it really moved
    assert drift_fine < 1e-6 * abs(e0)
    assert drift_coarse / drift_fine > 8.0


def test_torque_of_eq5_gives_u(robot):
    """τ = Ψ⁻¹(u − α) applied in eq. (2) yields (v̇, ω̇, q̈_a) = u."""
    rng = np.random.default_rng(2)
    data = robot.model.createData()
    pitch = PitchDynamics(robot)
    for _ in range(20):
        q, nu = random_state(rng, robot)
        u = rng.normal(0, 2, robot.n_u)
        fl = fl_terms(robot, data, q, nu)
        tau = torque_from_input(fl, u)
        nu_dot = forward_dynamics(robot, data, q, nu, tau)
        np.testing.assert_allclose(nu_dot[np.r_[0, 1, 3 : robot.nv]], u, atol=1e-9)
        # and the pitch acceleration is f_η's second row, by both routes
        np.testing.assert_allclose(nu_dot[2], f_eta(fl, nu[2], u)[1], atol=1e-9)
        np.testing.assert_allclose(pitch.f_eta(q, nu, u), f_eta(fl, nu[2], u), atol=1e-9)
        np.testing.assert_allclose(pitch.torque(q, nu, u), tau, atol=1e-9)


def test_psi_invertible(robot):
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    for _ in range(50):
        q, nu = random_state(rng, robot, scale=1.0)
        fl = fl_terms(robot, data, q, nu)
        assert np.linalg.cond(fl.Psi) < 1e6


def test_pitch_jacobians_match_finite_differences(robot):
    rng = np.random.default_rng(4)
    pitch = PitchDynamics(robot)
    eps = 1e-6
    for _ in range(10):
        q, nu = random_state(rng, robot)
        u = rng.normal(0, 1, robot.n_u)
        lin = pitch.linearize(q, nu, u)
        A_fd = np.zeros((2, 2))
        for k, (dq, dv) in enumerate([(1.0, 0.0), (0.0, 1.0)]):
            qp, qm, vp, vm = q.copy(), q.copy(), nu.copy(), nu.copy()
            qp[3] += eps * dq
            qm[3] -= eps * dq
            vp[2] += eps * dv
            vm[2] -= eps * dv
            A_fd[:, k] = (pitch.f_eta(qp, vp, u) - pitch.f_eta(qm, vm, u)) / (2 * eps)
        B_fd = np.column_stack(
            [(pitch.f_eta(q, nu, u + eps * e) - pitch.f_eta(q, nu, u - eps * e)) / (2 * eps) for e in np.eye(robot.n_u)]
        )
        np.testing.assert_allclose(lin.A, A_fd, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(lin.B, B_fd, rtol=1e-5, atol=1e-6)
        eta = np.array([q[3], nu[2]])
        np.testing.assert_allclose(lin.f_bar, lin.f_value - lin.A @ eta - lin.B @ u)


def test_equilibrium_pitch_has_one_unstable_mode(robot):
    """φ* is a static equilibrium with u = 0, and the pitch linearization there is a saddle."""
    rng = np.random.default_rng(5)
    pitch = PitchDynamics(robot)
    for _ in range(10):
        q = np.r_[rng.uniform(-1, 1, 3), 0.0, rng.uniform(-0.5, 2.0, robot.n_a)]
        q[3] = pitch.equilibrium_pitch(q)
        zero_nu = np.zeros(robot.nv)
        np.testing.assert_allclose(pitch.f_eta(q, zero_nu, np.zeros(robot.n_u)), 0.0, atol=1e-10)
        eig = np.linalg.eigvals(pitch.linearize(q, zero_nu, np.zeros(robot.n_u)).A)
        assert np.sum(eig.real > 1e-9) == 1
        assert np.sum(eig.real < -1e-9) == 1


def test_body_frame_origin_does_not_matter(tmp_path: Path, robot):
    """The same robot with its URDF root link origin 0.1 m below the axle has identical dynamics."""
    text = (DATA_DIR / "alter_ego.urdf").read_text()
    dz = 0.1

    def shift(match: re.Match) -> str:
        x, y, z = (float(v) for v in match.group(2).split())
        return f'{match.group(1)}"{x} {y} {z + dz}"'

    # every origin expressed in the torso frame: joints whose parent is the torso, and its inertial
    blocks = text.split("<joint ")
    for i, block in enumerate(blocks[1:], start=1):
        if '<parent link="torso"/>' in block:
            blocks[i] = re.sub(r'(<origin xyz=)"([^"]+)"', shift, block, count=1)
    text2 = "<joint ".join(blocks)
    head, _, rest = text2.partition('<link name="torso">')
    rest = re.sub(r'(<origin xyz=)"([^"]+)"', shift, rest, count=1)  # the torso's inertial origin
    (tmp_path / "shifted.urdf").write_text(head + '<link name="torso">' + rest)
    map_text = (DATA_DIR / "alter_ego.toml").read_text().replace('urdf = "alter_ego.urdf"', 'urdf = "shifted.urdf"')
    (tmp_path / "shifted.toml").write_text(map_text)
    shifted = build_robot(load_joint_map(tmp_path / "shifted.toml"))
    rng = np.random.default_rng(6)
    d1, d2 = robot.model.createData(), shifted.model.createData()
    for _ in range(5):
        q, nu = random_state(rng, robot)
        M1, c1 = dynamics_terms(robot, d1, q, nu)
        M2, c2 = dynamics_terms(shifted, d2, q, nu)
        np.testing.assert_allclose(M1, M2, atol=1e-12)
        np.testing.assert_allclose(c1, c2, atol=1e-10)
