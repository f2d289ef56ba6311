"""Joint friction only the plant has (``ModelPerturbation.wheel_*``/``arm_*``): both plants, summary, campaigns.

The reduced plant applies it through the smooth Coulomb model of :mod:`wipmpc.robot.joint_dynamics`
(τ_f = −b q̇ − τ_c tanh(q̇/ε), ε = 0.05 rad/s), MuJoCo as joint ``damping`` and ``frictionloss``;
the controller's model keeps none of it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from wipmpc.dynamics.feedback_linearization import PitchDynamics
from wipmpc.dynamics.reduced_model import RobotState, mechanical_energy
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.robustness import model_assumptions

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"
FRICTION = ModelPerturbation(wheel_damping=1.0, wheel_friction=0.5, arm_damping=0.1, arm_friction=0.05)


def _upright(robot) -> np.ndarray:
    q = np.zeros(robot.nq)
    q[3] = PitchDynamics(robot).equilibrium_pitch(q)
    return q


def _joint_rates(robot, nu: np.ndarray) -> np.ndarray:
    """q̇_j of the actuated joints (wheel spin relative to the body, arm rates)."""
    index = [robot.model.joints[robot.model.getJointId(n)].idx_v for n in robot.actuator_names]
    return (robot.G_pin @ nu)[index]


@pytest.mark.parametrize(("damping", "coulomb"), [(1.0, 0.0), (0.0, 0.5), (2.0, 1.0)])
def test_energy_decays_at_the_rate_the_friction_implies(robot, damping, coulomb):
    """No torque, extra wheel friction only: ΔE = −∫ Σ_j (b q̇_j² + τ_c q̇_j tanh(q̇_j/ε)) dt on the reduced plant."""
    plant_robot = perturb_robot(robot, ModelPerturbation(wheel_damping=damping, wheel_friction=coulomb))
    plant = ReducedModelPlant(plant_robot, substep_s=0.0005)
    nu = np.zeros(robot.nv)
    nu[0], nu[1] = 0.6, 0.8  # the wheels spin at ~4.6 and ~6.2 rad/s relative to the body
    data = robot.model.createData()

    def power(nu: np.ndarray) -> float:
        w = _joint_rates(robot, nu)[:2]
        return float(np.sum(damping * w**2 + coulomb * w * np.tanh(w / 0.05)))

    state = RobotState(_upright(robot), nu)
    plant.reset(state)
    e0, lost, h = mechanical_energy(robot, data, state.q, state.nu), 0.0, 0.0005
    p_prev = power(state.nu)
    for _ in range(400):  # 0.2 s: the body tips while the wheels slow down
        s = plant.step(np.zeros(robot.n_u), h)
        p_now = power(s.nu)
        lost += 0.5 * h * (p_prev + p_now)  # trapezoid
        p_prev = p_now
    delta = mechanical_energy(robot, data, s.q, s.nu) - e0
    print(f"b = {damping}, τ_c = {coulomb}: ΔE = {delta:.5f} J, dissipated {lost:.5f} J")
    assert lost > 0.1  # a real loss, not rounding
    assert delta == pytest.approx(-lost, rel=1e-3)  # the trapezoid rule on a 0.5 ms grid (measured ≤ 2e-4)


def test_the_controller_model_keeps_no_friction(robot):
    """The plant's copy carries the extra values on the right joints; the nominal robot and its summary do not."""
    plant_robot = perturb_robot(robot, FRICTION)
    assert robot.friction is None or robot.friction.is_zero
    by_joint = plant_robot.friction.by_joint
    for k, name in enumerate(robot.actuator_names):
        assert by_joint[name] == ((1.0, 0.5) if k < 2 else (0.1, 0.05))
        iv = robot.model.joints[robot.model.getJointId(name)].idx_v
        assert plant_robot.friction.damping[iv] == by_joint[name][0]
    block = model_assumptions(robot, FRICTION, True)
    assert block["controller_joint_friction"] == {}
    assert block["plant_joint_friction"]["left_wheel_joint"] == {"damping": 1.0, "friction": 0.5}
    assert block["plant_joint_friction"]["right_elbow_joint"] == {"damping": 0.1, "friction": 0.05}


def test_extra_friction_adds_to_the_urdf_scaled(tmp_path, robot):
    """URDF friction × friction_scale, then the extra values on top (both plants read the same rule)."""
    from wipmpc.robot.description import DATA_DIR, load_robot
    from wipmpc.robot.joint_dynamics import write_with_joint_dynamics

    values = {name: (0.4, 0.2) for name in robot.actuator_names[:2]}
    urdf_robot = load_robot(str(write_with_joint_dynamics(DATA_DIR / "alter_ego.toml", tmp_path, values)))
    p = dataclasses.replace(FRICTION, friction_scale=0.5)
    plant = perturb_robot(urdf_robot, p).friction
    assert plant.by_joint["right_wheel_joint"] == pytest.approx((0.2 + 1.0, 0.1 + 0.5))
    assert urdf_robot.friction.by_joint["right_wheel_joint"] == (0.4, 0.2)  # the controller's, unchanged


def test_mujoco_spec_gets_the_extra_friction(robot):
    pytest.importorskip("mujoco")
    from wipmpc.plants.mujoco import MujocoPlant

    plant = MujocoPlant(robot, perturbation=FRICTION)
    for k, name in enumerate(robot.actuator_names):
        joint = plant.model.joint(name)
        expected = (1.0, 0.5) if k < 2 else (0.1, 0.05)
        assert float(plant.model.dof_damping[joint.dofadr[0]]) == pytest.approx(expected[0])
        assert float(plant.model.dof_frictionloss[joint.dofadr[0]]) == pytest.approx(expected[1])


def test_both_plants_agree_with_friction(robot):
    """0.5 s coasting from 0.5 m/s without torque against 1 N·m·s/rad and 0.5 N·m per wheel.

    The wheels spin at ~4 rad/s relative to the body, far above ε = 0.05 rad/s, where
    tanh(q̇/ε) ≈ sign(q̇) is MuJoCo's frictionloss; the friction brakes the wheels and tips the
    body forward. Measured: the plants differ by 0.2-0.3 % of the friction's own effect (|Δx|
    4.8e-4 of 0.20 m, |Δφ| 2.2e-3 of 0.68 rad). (MuJoCo ≥ 3.3's joint damping is a polynomial
    b₁ q̇ + b₂ q̇² + b₃ q̇³: adding the viscous value to all three coefficients made MuJoCo brake
    twice as hard; this test caught it.)
    """
    pytest.importorskip("mujoco")
    from wipmpc.plants.mujoco import MujocoPlant

    wheels = ModelPerturbation(wheel_damping=1.0, wheel_friction=0.5)
    nu0 = np.zeros(robot.nv)
    nu0[0] = 0.5
    s0 = RobotState(_upright(robot), nu0)
    runs = []
    for plant in (
        ReducedModelPlant(perturb_robot(robot, wheels), substep_s=0.001),
        MujocoPlant(robot, perturbation=wheels),
        ReducedModelPlant(robot, substep_s=0.001),
    ):
        plant.reset(s0)
        runs.append(np.array([np.r_[plant.step(np.zeros(robot.n_u), 0.02).q] for _ in range(25)]))
    ref, mj, free = runs
    dx, dphi = np.max(np.abs(mj[:, 0] - ref[:, 0])), np.max(np.abs(mj[:, 3] - ref[:, 3]))
    effect_x, effect_phi = np.max(np.abs(free[:, 0] - ref[:, 0])), np.max(np.abs(free[:, 3] - ref[:, 3]))
    print(
        f"coast 0.5 s: |Δx| = {dx:.2e} m, |Δφ| = {dphi:.2e} rad; friction moves x {effect_x:.3f} m, φ {effect_phi:.3f}"
    )
    assert effect_x > 0.01 and effect_phi > 0.05  # the friction matters here ...
    assert dx < 0.02 * effect_x and dphi < 0.02 * effect_phi  # ... and both plants apply the same


def _nav(**overrides):
    from wipmpc.run import run_scenario

    s = run_scenario("navigation-sine", plant="reduced", wheel_damping=1.0, wheel_friction=0.5, **overrides)
    return s.summary.to_dict()


def test_closed_loop_navigation_with_unknown_wheel_friction():
    """navigation-sine, reduced plant, 1 N·m·s/rad and 0.5 N·m per wheel that the model lacks.

    Measured: with the friction estimate 11.6 mm (nominal 10.6 mm), status ok; the constant-w
    estimator alone falls at 4.7 s; without the estimator it ends far off its path.
    """
    with_f = _nav(friction_estimate=True)
    assert with_f["status"] == "ok"
    rms = with_f["tracking_error_m"]["rms_after_transient"]
    assert rms < 0.0106 + 0.005
    assert with_f["disturbances"]["mismatch"]["wheel_damping_nm_s_per_rad"] == 1.0
    blind = _nav(estimator=False)
    assert blind["status"] != "ok"
    assert blind["status"] == "fell" or blind["tracking_error_m"]["rms_after_transient"] > 5 * rms


def test_campaign_draws_friction_after_the_rest():
    """offset-free-full = offset-free-robustness-known-latency + friction: run i keeps every other draw."""
    from wipmpc.cli.disturbance_options import cli_overrides
    from wipmpc.experiments.campaign import load_campaign
    from wipmpc.experiments.campaign.sampling import reproduce_command, sample_run

    full = load_campaign(CAMPAIGNS / "offset-free-full.toml")
    base = load_campaign(CAMPAIGNS / "offset-free-robustness-known-latency.toml")
    assert full.runs == 200 and full.seed == 9 and full.plant == "mujoco" and full.estimate_friction is True
    for i in range(12):
        a, b = sample_run(full, i), sample_run(base, i)
        p = a.disturbances.perturbation
        plain = dataclasses.replace(p, wheel_damping=0.0, wheel_friction=0.0, arm_damping=0.0, arm_friction=0.0)
        assert dataclasses.replace(a.disturbances, perturbation=plain) == b.disturbances
        assert 0 <= p.wheel_damping <= 2 and 0 <= p.wheel_friction <= 1
        assert p.arm_damping == pytest.approx(0.1 * p.wheel_damping)
        assert p.arm_friction == pytest.approx(0.1 * p.wheel_friction)
        assert a.sampled["wheel_damping"] == p.wheel_damping and "wheel_damping" not in b.sampled
        text = reproduce_command(a).split("--joint-friction ")[1].split()[0]
        back = cli_overrides(joint_friction=text)
        assert (back["wheel_damping"], back["arm_friction"]) == (p.wheel_damping, p.arm_friction)
        assert "--friction-estimate" in reproduce_command(a) and "--joint-friction" not in reproduce_command(b)


@pytest.mark.parametrize("name", ["navigation-sine-robustness", "offset-free-robustness", "offset-free-mismatch"])
def test_campaigns_without_friction_keep_their_fingerprint(name):
    """The fingerprint of a campaign without the new keys hashes exactly the fields it hashed before them."""
    from wipmpc.experiments.campaign import load_campaign
    from wipmpc.scenarios.schema import resolve_scenario

    c = load_campaign(CAMPAIGNS / f"{name}.toml")
    assert not c.draws_joint_friction and c.estimate_friction is None
    parts = dataclasses.asdict(dataclasses.replace(c, runs=0, source=Path(), fingerprint="", name=""))
    new = (
        "wheel_damping",
        "wheel_friction",
        "arm_damping",
        "arm_friction",
        "arm_friction_share",
        "estimate_friction",
        "velocity_noise",
        "observer",
        "identify_delay",
        "dropout",
        "friction_known",
        "adaptation",
        "controller_model",
    )
    for key in (*new, *(() if c.latency_known else ("latency_known",))):
        del parts[key]
    texts = [resolve_scenario(s).read_text() for s in c.scenarios]
    blob = json.dumps({"campaign": parts, "scenarios": texts}, sort_keys=True, default=str)
    assert c.fingerprint == hashlib.sha256(blob.encode()).hexdigest()[:16]
