"""The MuJoCo plant against the reduced model (1)-(2): same URDF, same physics where both apply.

MuJoCo's wheels roll by contact (soft, so a little creep), the reduced model by constraint; over
0.5 s of free fall, drive or turn the two agree to ~1e-5 (measured figures in docs/MUJOCO.md).
The bounds below leave about a factor 10 above the measurement. Run with ``-s`` to see the figures.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mujoco")

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import UnknownNameError
from wipmpc.plants.mujoco import MujocoPlant
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.robot.description import build_robot, load_joint_map, load_robot, resolve_robot_file
from wipmpc.robot.perturbation import ModelPerturbation

DT = 0.02  # the controller's sampling period δ [s]


@pytest.fixture(scope="module")
def robot():
    return load_robot("alter_ego")


@pytest.fixture(scope="module")
def upright(robot) -> np.ndarray:
    """q at rest with the arms hanging and the pitch at the static equilibrium φ*."""
    q = np.zeros(robot.nq)
    q[3] = PitchDynamics(robot).equilibrium_pitch(q)
    return q


def trajectories(robot, s0: RobotState, tau: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(q, ν) stacked every δ on both plants from s0 under constant τ: (reduced, MuJoCo)."""
    out = []
    for plant in (ReducedModelPlant(robot, substep_s=0.001), MujocoPlant(robot)):
        plant.reset(s0)
        rows = [np.r_[plant.state.q, plant.state.nu]]
        for _ in range(round(duration_s / DT)):
            s = plant.step(tau, DT)
            rows.append(np.r_[s.q, s.nu])
        out.append(np.array(rows))
    return out[0], out[1]


def test_free_fall_pitch_agrees(robot, upright):
    """Zero torque from φ* + 0.05 rad: the robot falls forward (to ~0.6 rad in 0.5 s), both alike."""
    q0 = upright.copy()
    q0[3] += 0.05
    ref, mj = trajectories(robot, RobotState(q=q0, nu=np.zeros(robot.nv)), np.zeros(robot.n_u), 0.5)
    dphi = np.max(np.abs(mj[:, 3] - ref[:, 3]))
    print(f"free fall 0.5 s: max |Δφ| = {dphi:.2e} rad (final φ {ref[-1, 3]:.3f} rad)")
    assert ref[-1, 3] > 0.5  # it really fell
    assert dphi < 1e-4  # measured 2.1e-6


def test_drive_position_and_pitch_agree(robot, upright):
    """0.3 N·m on both wheels for 0.5 s: the base drives forward while the body pitches back.

    The torque is small enough that the free-swinging arms stay inside their joint limits (MuJoCo
    enforces them, eq. (2) does not; at 0.5 N·m the elbows reach −0.2 rad near 0.5 s).
    """
    tau = np.r_[0.3, 0.3, np.zeros(robot.n_a)]
    ref, mj = trajectories(robot, RobotState(q=upright.copy(), nu=np.zeros(robot.nv)), tau, 0.5)
    dx = np.max(np.abs(mj[:, 0] - ref[:, 0]))
    dphi = np.max(np.abs(mj[:, 3] - ref[:, 3]))
    dv = np.max(np.abs(mj[:, robot.nq] - ref[:, robot.nq]))
    print(f"drive 0.5 s: max |Δx| = {dx:.2e} m, |Δφ| = {dphi:.2e} rad, |Δv| = {dv:.2e} m/s")
    assert ref[-1, 0] > 0.1 and ref[-1, 3] < -0.3  # it really drove and pitched
    assert dx < 1e-4  # measured 2.7e-6 (contact creep ~3e-6 m/s at this load)
    assert dphi < 1e-4  # measured 8.6e-6
    assert dv < 1e-3


def test_turn_yaw_agrees(robot, upright):
    """Opposite wheel torques (±0.5 N·m): the robot turns in place to the left."""
    tau = np.r_[0.5, -0.5, np.zeros(robot.n_a)]
    ref, mj = trajectories(robot, RobotState(q=upright.copy(), nu=np.zeros(robot.nv)), tau, 0.5)
    dtheta = np.max(np.abs(mj[:, 2] - ref[:, 2]))
    dxy = np.max(np.linalg.norm(mj[:, :2] - ref[:, :2], axis=1))
    print(f"turn 0.5 s: max |Δθ| = {dtheta:.2e} rad, |Δ(x, y)| = {dxy:.2e} m (final θ {ref[-1, 2]:.3f} rad)")
    assert ref[-1, 2] > 0.3
    assert dtheta < 1e-4  # measured 2.6e-6
    assert dxy < 1e-4


def test_reset_state_round_trip(robot):
    """The state read back equals the state set, also with θ beyond π and every velocity nonzero."""
    plant = MujocoPlant(robot)
    rng = np.random.default_rng(0)
    for theta in (0.0, 2.0, 4.0, -7.5):
        q = np.r_[rng.uniform(-1, 1, 2), theta, rng.uniform(-0.4, 0.4), rng.uniform(-0.15, 0.8, robot.n_a)]
        nu = rng.uniform(-1, 1, robot.nv)
        plant.reset(RobotState(q=q, nu=nu))
        s = plant.state
        np.testing.assert_allclose(s.q, q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.nu, nu, rtol=0, atol=1e-9)
        assert abs(plant.roll) < 1e-12


@pytest.mark.parametrize("wheel_radius_scale", [1.0, 1.05])
def test_reset_rolls_without_slipping(robot, wheel_radius_scale):
    """After reset the wheel contact points are at rest on the floor and the axle is R above it."""
    import mujoco

    plant = MujocoPlant(robot, perturbation=ModelPerturbation(wheel_radius_scale=wheel_radius_scale))
    state = RobotState(q=np.r_[0.3, -0.1, 0.7, 0.2, 0.1, 0.2, 0.3, 0.4], nu=np.r_[0.4, 0.6, -0.5, 0.0, 0, 0, 0])
    plant.reset(state)
    m, d = plant.model, plant.data
    radius = robot.R * wheel_radius_scale
    for side in ("right", "left"):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wip_{side}_wheel_contact")
        point = d.geom_xpos[gid] - np.array([0.0, 0.0, radius])
        jac = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jac, None, point, m.geom_bodyid[gid])
        assert abs(d.geom_xpos[gid][2] - radius) < 1e-12
        assert m.geom_size[gid][0] == pytest.approx(radius)
        np.testing.assert_allclose(jac @ d.qvel, 0.0, atol=1e-12)
    np.testing.assert_allclose(plant.state.nu, state.nu, atol=1e-12)


def test_root_link_away_from_the_axle(tmp_path):
    """A URDF whose root-link origin is 0.1 m above the axle: same round trip and same free fall."""
    urdf = (resolve_robot_file("alter_ego").parent / "alter_ego.urdf").read_text()
    for y in ("-0.248", "0.248"):
        urdf = urdf.replace(
            f'<origin xyz="0.0 {y} 0.0" rpy="-1.5707963267948966 0 0"/>',
            f'<origin xyz="0.0 {y} -0.1" rpy="-1.5707963267948966 0 0"/>',
        )
    assert urdf.count(' -0.1" rpy') == 2
    (tmp_path / "high.urdf").write_text(urdf)
    jm = load_joint_map(resolve_robot_file("alter_ego"))
    high = build_robot(dataclasses.replace(jm, urdf_path=tmp_path / "high.urdf"))
    plant = MujocoPlant(high)
    np.testing.assert_allclose(plant.axle_in_body, [0.0, 0.0, -0.1], atol=1e-12)
    state = RobotState(q=np.r_[0.3, -0.2, 2.5, 0.3, 0.1, 0.2, 0.3, 0.4], nu=np.r_[0.4, -0.6, 0.5, 0.1, 0.2, 0.3, 0.4])
    plant.reset(state)
    np.testing.assert_allclose(plant.state.q, state.q, atol=1e-9)
    np.testing.assert_allclose(plant.state.nu, state.nu, atol=1e-9)
    q0 = np.zeros(high.nq)
    q0[3] = PitchDynamics(high).equilibrium_pitch(q0) + 0.05
    ref, mj = trajectories(high, RobotState(q=q0, nu=np.zeros(high.nv)), np.zeros(high.n_u), 0.5)
    dphi, dx = np.max(np.abs(mj[:, 3] - ref[:, 3])), np.max(np.abs(mj[:, 0] - ref[:, 0]))
    print(f"root 0.1 m above the axle, free fall 0.5 s: max |Δφ| = {dphi:.1e} rad, |Δx| = {dx:.1e} m")
    assert dphi < 1e-4
    assert dx < 1e-4


def test_theta_is_continuous_across_pi(robot, upright):
    """Spinning through θ = π keeps θ continuous (the helix turns the robot more than once)."""
    plant = MujocoPlant(robot)
    q = upright.copy()
    q[2] = np.pi - 0.05
    plant.reset(RobotState(q=q, nu=np.r_[0.0, 1.0, np.zeros(robot.nv - 2)]))
    s = plant.step(np.zeros(robot.n_u), 0.1)
    assert np.pi < s.q[2] < np.pi + 0.1


def test_mass_and_com_equal_pinocchio(robot):
    """Total mass and centre of mass (at a pitched posture with the arms raised) equal Pinocchio's."""
    import mujoco

    plant = MujocoPlant(robot)
    q = np.r_[0.2, -0.3, 0.6, 0.15, 0.5, 0.3, -0.2, 1.0]
    plant.reset(RobotState(q=q, nu=np.zeros(robot.nv)))
    data = robot.model.createData()
    com_pin = pin.centerOfMass(robot.model, data, robot.pin_configuration(q))
    com_mj = plant.data.subtree_com[plant.model.body("torso").id]
    mass_mj = float(np.sum(plant.model.body_mass))
    print(
        f"mass {mass_mj:.6f} kg (Pinocchio {robot.total_mass:.6f}); |Δ CoM| = {np.linalg.norm(com_mj - com_pin):.1e} m"
    )
    assert mass_mj == pytest.approx(robot.total_mass, abs=1e-12)
    np.testing.assert_allclose(com_mj, com_pin, atol=1e-12)
    assert com_mj[2] == pytest.approx(com_pin[2], abs=1e-12)
    pin.framesForwardKinematics(robot.model, data, robot.pin_configuration(q))
    for frame in robot.hands.values():  # hands kept as bodies, where the controller has them
        bid = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, frame)
        np.testing.assert_allclose(plant.data.xpos[bid], data.oMf[robot.frame_id(frame)].translation, atol=1e-12)


def test_locked_joint_stays_at_its_value(robot):
    """A joint locked at 0.3 rad is no MuJoCo joint and its link stays there, as in Pinocchio."""
    jm = load_joint_map(resolve_robot_file("alter_ego"))
    locked_robot = build_robot(dataclasses.replace(jm, locked={"neck_yaw_joint": 0.3}))
    plant = MujocoPlant(locked_robot)
    assert "neck_yaw_joint" not in [plant.model.joint(i).name for i in range(plant.model.njnt)]
    q = np.r_[0.0, 0.0, 0.4, 0.05, 0.0, 0.0, 0.0, 0.0]
    plant.reset(RobotState(q=q, nu=np.zeros(locked_robot.nv)))
    head, torso = plant.model.body("head").id, plant.model.body("torso").id
    for _ in range(10):
        plant.step(np.r_[0.5, -0.5, 2.0, 0.5, -2.0, -0.5], DT)
        rel = plant.data.xmat[torso].reshape(3, 3).T @ plant.data.xmat[head].reshape(3, 3)
        assert np.arctan2(rel[1, 0], rel[0, 0]) == pytest.approx(0.3, abs=1e-9)
    # And the head sits where Pinocchio puts it.
    s = plant.state
    data = locked_robot.model.createData()
    pin.framesForwardKinematics(locked_robot.model, data, locked_robot.pin_configuration(s.q))
    oMf = data.oMf[locked_robot.frame_id("head")]
    np.testing.assert_allclose(plant.data.xmat[head].reshape(3, 3), oMf.rotation, atol=1e-6)
    np.testing.assert_allclose(plant.data.xpos[head], oMf.translation, atol=1e-5)  # 1e-5: contact depth


def test_external_force_at_hand_agrees(robot, upright):
    """A 5 N forward push at the right hand for 0.3 s: same pitch and base motion in both plants."""
    s0 = RobotState(q=upright.copy(), nu=np.zeros(robot.nv))
    plants = [ReducedModelPlant(robot, substep_s=0.001), MujocoPlant(robot)]
    for plant in plants:
        plant.reset(s0)
        plant.set_external_force("right", np.array([5.0, 0.0, 0.0]))
        for _ in range(15):
            plant.step(np.zeros(robot.n_u), DT)
    a, b = (p.state for p in plants)
    print(
        f"push 0.3 s: |Δφ| = {abs(a.q[3] - b.q[3]):.1e} rad, |Δx| = {abs(a.q[0] - b.q[0]):.1e} m, "
        f"|Δθ| = {abs(a.q[2] - b.q[2]):.1e} rad (moved {a.q[:4] - upright[:4]})"
    )
    assert abs(a.q[2] - upright[2]) > 1e-3  # the off-centre push turned the robot
    np.testing.assert_allclose(b.q[:4], a.q[:4], rtol=0, atol=1e-6)  # measured 3e-8 rad on φ
    np.testing.assert_allclose(b.q[4:], a.q[4:], rtol=0, atol=3e-5)  # the arm swings 0.5 rad: 3e-6
    plants[1].set_external_force("right_hand", np.zeros(3))
    assert not plants[1].external_forces
    with pytest.raises(UnknownNameError, match="valid"):
        plants[1].set_external_force("no_such_frame", np.ones(3))


def test_first_force_keeps_the_state(robot, upright):
    """The first force on a frame recompiles the model; the state carries over unchanged."""
    plant = MujocoPlant(robot)
    plant.reset(RobotState(q=upright.copy(), nu=np.r_[0.2, 0.1, 0.0, np.zeros(robot.n_a)]))
    plant.step(np.r_[0.3, 0.2, 0.0, 0.1, 0.0, 0.1], 0.1)
    before = plant.state
    plant.set_external_force("left_forearm", np.array([0.0, 0.0, -3.0]))
    after = plant.state
    np.testing.assert_array_equal(before.q, after.q)
    np.testing.assert_array_equal(before.nu, after.nu)
    assert set(plant.external_forces) == {"left_forearm"}


def test_torque_saturates(robot, upright):
    """τ beyond ±τ_M acts as τ_M: the same motion as the limit itself."""
    s0 = RobotState(q=upright.copy(), nu=np.zeros(robot.nv))
    states = []
    for tau in (np.r_[50.0, 50.0, 0, 0, 0, 0], np.r_[10.0, 10.0, 0, 0, 0, 0]):
        plant = MujocoPlant(robot)
        plant.reset(s0)
        states.append(plant.step(tau, 0.05))
    np.testing.assert_array_equal(states[0].q, states[1].q)


def test_payload_sits_at_the_hand(robot):
    """A payload point mass at the right hand moves the CoM exactly as Pinocchio predicts."""
    plant = MujocoPlant(robot, perturbation=ModelPerturbation(payload_mass=2.0, payload_frame="right"))
    q = np.r_[0.1, 0.2, 0.3, 0.1, 1.2, 0.6, 0.0, 0.0]
    plant.reset(RobotState(q=q, nu=np.zeros(robot.nv)))
    data = robot.model.createData()
    q_pin = robot.pin_configuration(q)
    com = pin.centerOfMass(robot.model, data, q_pin)
    pin.framesForwardKinematics(robot.model, data, q_pin)
    hand = data.oMf[robot.frame_id("right_hand")].translation
    expected = (robot.total_mass * com + 2.0 * hand) / (robot.total_mass + 2.0)
    np.testing.assert_allclose(plant.data.subtree_com[plant.model.body("torso").id], expected, atol=1e-12)


def test_perturbation_on_the_spec(robot):
    """Mass scale, payload and wheel radius reach the compiled MuJoCo model."""
    pert = ModelPerturbation(mass_scale=1.1, wheel_radius_scale=1.05, payload_mass=0.5, payload_frame="right")
    plant = MujocoPlant(robot, perturbation=pert)
    assert float(np.sum(plant.model.body_mass)) == pytest.approx(1.1 * robot.total_mass + 0.5, abs=1e-9)
    assert plant.model.body("wip_payload").parentid == plant.model.body("right_hand").id
    q = np.r_[0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
    plant.reset(RobotState(q=q, nu=np.r_[0.3, 0.0, 0.0, 0, 0, 0, 0]))
    assert plant.wheel_radius == pytest.approx(1.05 * robot.R)
    np.testing.assert_allclose(plant.state.q, q, atol=1e-9)


def test_closed_loop_navigation_on_mujoco():
    """IS-MPC on MuJoCo, 4 s of navigation-sine: balanced, and the same run as on the reduced plant.

    Measured: both end with status ok; the tracking errors differ by at most 0.34 mm, the
    configurations by at most 3.5e-4 (m or rad), the torques by 1e-3 N·m.
    """
    from wipmpc.problem import build_problem
    from wipmpc.scenarios.schema import load_scenario
    from wipmpc.simulation import make_plant, simulate

    scenario = load_scenario("navigation-sine").with_overrides(simulation={"duration": 4.0})
    problem = build_problem(scenario)
    runs = {name: simulate(problem, plant=make_plant(problem, name)) for name in ("reduced", "mujoco")}
    mj, ref = runs["mujoco"], runs["reduced"]
    assert mj.status == "ok" and mj.plant == "mujoco" and mj.qp_failures == 0
    assert ref.status == "ok"
    err_mj = np.linalg.norm(mj.log.r - mj.log.r_d, axis=1)
    err_ref = np.linalg.norm(ref.log.r - ref.log.r_d, axis=1)
    print(
        f"closed loop 4 s: max |Δ error| = {np.max(np.abs(err_mj - err_ref)) * 1e3:.2f} mm, "
        f"final error {err_mj[-1] * 1e3:.1f} mm (reduced {err_ref[-1] * 1e3:.1f} mm)"
    )
    assert err_mj.size == err_ref.size == 201
    assert np.max(np.abs(err_mj - err_ref)) < 2e-3
    assert err_mj[-1] < 1e-2
    assert np.max(np.abs(mj.log.q[:, 3])) < 0.2


def test_joint_stops_are_the_mujoco_plants_only(robot):
    """``joint_stops``: the arm raised forward straight, its elbow on the lower limit, no torque.

    The forearm's weight presses the elbow into its limit. MuJoCo's limit constraint holds it there
    (a soft stop: a little penetration); the reduced plant has no stop, and the elbow passes its limit.
    """
    assert MujocoPlant.joint_stops is True and ReducedModelPlant.joint_stops is False
    names = list(robot.actuated_names)
    shoulder, elbow = names.index("right_shoulder_pitch_joint"), names.index("right_elbow_joint")
    q0 = np.zeros(robot.nq)
    q0[4 + shoulder], q0[4 + elbow] = 1.2, robot.q_a_lower[elbow]
    q0[3] = PitchDynamics(robot).equilibrium_pitch(q0)
    tau = np.zeros(robot.n_u)
    tau[2 + shoulder] = float(robot.tau_limit[2 + shoulder])  # hold the upper arm up, nothing on the elbow
    ref, mj = trajectories(robot, RobotState(q=q0, nu=np.zeros(robot.nv)), tau, 0.2)
    lower = robot.q_a_lower[elbow]
    print(f"elbow after 0.2 s: reduced {ref[-1, 4 + elbow]:.4f}, MuJoCo {mj[-1, 4 + elbow]:.4f} (limit {lower})")
    assert np.min(mj[:, 4 + elbow]) > lower - 0.02  # held by the stop
    assert ref[-1, 4 + elbow] < lower - 0.1  # no stop: the forearm falls through
