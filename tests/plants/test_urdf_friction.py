"""Joint friction the robot's URDF is right about (``wipmpc run --urdf-friction``, campaigns' ``friction_known``).

The values are written into a copy of the URDF (:func:`wipmpc.run.with_urdf_friction`): the reduced
plant, MuJoCo and the controller's model all read them from there.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wipmpc.cli import main
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.run import run_scenario, with_urdf_friction
from wipmpc.scenarios.schema import load_scenario

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"
VALUES = {"wheel_damping": 1.2, "wheel_friction": 0.6, "arm_damping": 0.12, "arm_friction": 0.06}


def _expected(name: str) -> tuple[float, float]:
    return (1.2, 0.6) if name.endswith("wheel_joint") else (0.12, 0.06)


def test_the_copy_carries_the_friction_for_the_model_and_both_plants(tmp_path):
    """The controller's robot models the values; the reduced plant and MuJoCo apply the same ones."""
    from wipmpc.problem import build_problem
    from wipmpc.simulation import make_plant

    scenario = with_urdf_friction(load_scenario("navigation-sine"), VALUES, tmp_path)
    problem = build_problem(scenario)
    friction = problem.robot.friction
    assert friction is not None and friction.modeled
    for name in problem.robot.actuator_names:
        assert friction.by_joint[name] == _expected(name)
        iv = problem.robot.model.joints[problem.robot.model.getJointId(name)].idx_v
        assert (friction.damping[iv], friction.coulomb[iv]) == _expected(name)
    reduced = make_plant(problem, "reduced")
    assert reduced.robot.friction.by_joint == friction.by_joint
    pytest.importorskip("mujoco")
    mj = make_plant(problem, "mujoco")
    try:
        for name in problem.robot.actuator_names:
            dof = mj.model.joint(name).dofadr[0]
            assert float(mj.model.dof_damping[dof]) == pytest.approx(_expected(name)[0])
            assert float(mj.model.dof_frictionloss[dof]) == pytest.approx(_expected(name)[1])
    finally:
        mj.close()


def test_the_summary_says_plant_and_controller_assume_the_same_friction():
    s = run_scenario("navigation-sine", duration=0.1, urdf_friction=VALUES).summary.to_dict()
    model = s["disturbances"]["model"]
    assert model["plant_joint_friction"] == model["controller_joint_friction"]
    assert model["controller_joint_friction"]["left_wheel_joint"] == {"damping": 1.2, "friction": 0.6}
    assert model["controller_joint_friction"]["right_elbow_joint"] == {"damping": 0.12, "friction": 0.06}


def test_known_friction_tracks_within_the_nominal_bound_and_unknown_does_not():
    """navigation-sine, 1.6 N·m·s/rad and 0.88 N·m per wheel, reduced plant, no estimator: modelled, it tracks.

    The same friction only the plant has (``wheel_damping`` & co.) and no estimator ends far off the
    path; in the URDF the controller's model compensates it (the wheels then need up to their 10 N·m:
    the tracking is not the nominal one, but within the scenario's criterion).
    """
    friction = {"wheel_damping": 1.6, "wheel_friction": 0.88, "arm_damping": 0.16, "arm_friction": 0.088}
    known = run_scenario("navigation-sine", estimator=False, urdf_friction=friction).summary.to_dict()
    unknown = run_scenario("navigation-sine", estimator=False, **friction).summary.to_dict()
    rms = known["tracking_error_m"]["rms_after_transient"]
    print(f"known {known['status']} {rms}; unknown {unknown['status']} {unknown['tracking_error_m']}")
    assert known["status"] == "ok" and rms < 0.015
    assert unknown["status"] != "ok"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("-1,0", "--urdf-friction: wheel_damping out of range: -1"),
        ("1,2000", "--urdf-friction: wheel_friction out of range: 2000"),
        ("1,x", "--urdf-friction: expected DAMPING,COULOMB"),
        ("1,2,3", "--urdf-friction: expected 2 or 4 finite numbers"),
        ("1,nan", "--urdf-friction: expected 2 or 4 finite numbers"),
    ],
)
def test_bad_urdf_friction_is_a_one_line_error(tmp_path, text, expected):
    result = CliRunner().invoke(main, ["run", "navigation-sine", "--urdf-friction", text, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in result.output, result.output
    assert not (tmp_path / "o").exists()  # nothing written before the input is checked


def test_library_errors_name_the_key(tmp_path):
    scenario = load_scenario("navigation-sine")
    with pytest.raises(UnknownNameError, match="wheel_dampng"):
        with_urdf_friction(scenario, {"wheel_dampng": 1.0}, tmp_path)
    with pytest.raises(ConfigError, match="arm_friction out of range: True"):
        with_urdf_friction(scenario, {"arm_friction": True}, tmp_path)


def test_a_campaign_with_friction_known_puts_the_draw_in_the_urdf():
    """offset-free-urdf-friction: run i has run i of offset-free-full's friction, in the URDF (not the plant's only)."""
    from wipmpc.cli.disturbance_options import parse_joint_friction_option
    from wipmpc.experiments.campaign import load_campaign
    from wipmpc.experiments.campaign.sampling import reproduce_command, sample_run

    known = load_campaign(CAMPAIGNS / "offset-free-urdf-friction.toml")
    full = load_campaign(CAMPAIGNS / "offset-free-full.toml")
    base = load_campaign(CAMPAIGNS / "offset-free-robustness-known-latency.toml")
    assert known.friction_known and not full.friction_known
    assert len({known.fingerprint, full.fingerprint, base.fingerprint}) == 3
    for i in range(8):
        a, f, b = sample_run(known, i), sample_run(full, i), sample_run(base, i)
        p = f.disturbances.perturbation
        drawn = {k: getattr(p, k) for k in VALUES}
        assert a.urdf_friction == drawn and f.urdf_friction is None
        assert a.disturbances == b.disturbances  # the plant gets no friction beyond the URDF's
        command = reproduce_command(a)
        assert "--joint-friction" not in command
        assert parse_joint_friction_option(command.split("--urdf-friction ")[1].split()[0]) == drawn


def test_a_campaign_run_records_the_modelled_friction(tmp_path):
    from wipmpc.experiments.campaign import load_campaign
    from wipmpc.experiments.campaign.execute import execute_run
    from wipmpc.experiments.campaign.sampling import sample_run

    text = (CAMPAIGNS / "offset-free-urdf-friction.toml").read_text().replace('plant = "mujoco"', 'plant = "reduced"')
    path = tmp_path / "c.toml"
    path.write_text(text)
    spec = sample_run(load_campaign(path), 0)
    no_push = dataclasses.replace(spec.disturbances, pushes=())
    spec = dataclasses.replace(spec, duration_s=0.2, transient_s=0.0, disturbances=no_push)
    record = json.loads(json.dumps(execute_run(spec)))
    model = record["disturbances"]["model"]
    assert record["status"] in ("ok", "off-track"), record["message"]
    wheel = model["controller_joint_friction"]["right_wheel_joint"]
    assert (wheel["damping"], wheel["friction"]) == pytest.approx(
        (spec.urdf_friction["wheel_damping"], spec.urdf_friction["wheel_friction"])
    )
    assert model["plant_joint_friction"] == model["controller_joint_friction"]


def test_bad_friction_known_is_a_one_line_error(tmp_path):
    text = (
        (CAMPAIGNS / "offset-free-urdf-friction.toml")
        .read_text()
        .replace("friction_known = true", "friction_known = 1")
    )
    path = tmp_path / "c.toml"
    path.write_text(text)
    result = CliRunner().invoke(main, ["campaign", str(path), "--out", str(tmp_path / "o"), "-q"])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "friction_known" in lines[0] and "Traceback" not in result.output, result.output


def test_mesh_paths_of_the_copy_point_at_the_original(tmp_path):
    """A URDF with relative mesh files still finds them from its copy."""
    import xml.etree.ElementTree as ET

    from wipmpc.robot.description import DATA_DIR
    from wipmpc.robot.joint_dynamics import write_with_joint_dynamics

    src = tmp_path / "src"
    src.mkdir()
    tree = ET.parse(DATA_DIR / "alter_ego.urdf")
    link = tree.getroot().find("link")
    visual = ET.SubElement(link, "visual")
    ET.SubElement(ET.SubElement(visual, "geometry"), "mesh", {"filename": "meshes/body.stl"})
    tree.write(src / "alter_ego.urdf")
    text = (DATA_DIR / "alter_ego.toml").read_text() + "\nmodel_joint_friction = false\n"
    (src / "alter_ego.toml").write_text(text)
    copy = write_with_joint_dynamics(src / "alter_ego.toml", tmp_path / "copy", {"right_wheel_joint": (1.0, 0.5)}, True)
    mesh = ET.parse(copy.parent / "alter_ego.urdf").getroot().find("link/visual/geometry/mesh")
    assert mesh.get("filename") == str((src / "meshes" / "body.stl").resolve())
    assert copy.read_text().count("model_joint_friction") == 1 and "model_joint_friction = true" in copy.read_text()


def test_the_held_torque_gets_the_interval_mean_friction(tmp_path):
    """Eq. (17) at x^k, held over δ = 20 ms on the reduced plant with 2 N·m·s/rad on each wheel (in the
    model), the body accelerating at 1 m/s²: the interval's mean accelerations miss u by the damping's
    change b Δq̇ over the interval (through the inertia, the arms' too); with the friction at the
    interval's mean velocity added (:func:`held_torque_friction`) the miss is a fifth or less on every
    row (measured 0.32 → 0.04 m/s² on v̇, 1.5 → 0.2 rad/s² on the elbows), and it vanishes with δ."""
    from wipmpc.dynamics.feedback_linearization import PitchDynamics
    from wipmpc.dynamics.reduced_model import RobotState
    from wipmpc.plants.reduced import ReducedModelPlant
    from wipmpc.problem import build_problem
    from wipmpc.robot.joint_dynamics import held_torque_friction

    robot = build_problem(with_urdf_friction(load_scenario("navigation-sine"), {"wheel_damping": 2.0}, tmp_path)).robot
    pitch = PitchDynamics(robot)
    q = np.zeros(robot.nq)
    q[3] = pitch.equilibrium_pitch(q)
    nu0 = np.zeros(robot.nv)
    nu0[0] = 0.5  # the wheels spin at ~4 rad/s relative to the body
    u = np.zeros(robot.n_u)
    u[0] = 1.0  # v̇; ω̇ and v̇_a = 0
    rows = np.r_[0, 1, 3 : robot.nv]
    joints = np.array([robot.model.joints[robot.model.getJointId(n)].idx_v for n in robot.actuator_names])

    def miss(dt: float, corrected: bool) -> np.ndarray:
        tau = pitch.torque(q, nu0, u)  # eq. (17) at x^k
        if corrected:
            nu_dot = np.zeros(robot.nv)
            nu_dot[rows], nu_dot[2] = u, pitch.f_eta(q, nu0, u)[1]
            tau = tau + held_torque_friction(robot.friction, robot.G_pin, joints, nu0, nu0 + 0.5 * dt * nu_dot)
        plant = ReducedModelPlant(robot, substep_s=0.0005)
        plant.reset(RobotState(q, nu0))
        return np.abs((plant.step(tau, dt).nu - nu0)[rows] / dt - u)

    plain, held = miss(0.02, False), miss(0.02, True)
    print(f"mean acceleration miss over 20 ms: at x^k {plain.round(3)}, at the mean velocity {held.round(3)}")
    assert plain.max() > 0.3  # the damping's change over δ matters ...
    moved = plain > 0.01
    assert np.all(held[moved] < 0.2 * plain[moved]) and np.all(held[~moved] < 0.01)  # ... and is mostly gone
    assert miss(0.002, True).max() < 0.02 * miss(0.002, False).max() + 1e-3  # second order in δ


def test_modelled_friction_costs_navigation_almost_nothing():
    """navigation-sine, reduced plant, 1.6 N·m·s/rad and 0.88 N·m on each wheel (a tenth on the arms) in the
    URDF: within 1 mm of the frictionless run (measured 1.7 against 1.5 mm; 6.4 with eq. (17)'s friction
    at x^k only)."""
    friction = {"wheel_damping": 1.6, "wheel_friction": 0.88, "arm_damping": 0.16, "arm_friction": 0.088}
    nominal = run_scenario("navigation-sine").summary.tracking_error_m.rms_after_transient
    known = run_scenario("navigation-sine", urdf_friction=friction).summary
    print(
        f"nominal {1e3 * nominal:.2f} mm, modelled friction {1e3 * known.tracking_error_m.rms_after_transient:.2f} mm"
    )
    assert known.status == "ok" and known.tracking_error_m.rms_after_transient < nominal + 0.001


def test_modelled_friction_on_an_arm_task_stays_within_the_torque_limits():
    """hand-circle with the issue's largest friction in the URDF (2 N·m·s/rad and 1 N·m per wheel, a tenth on
    the arms), reduced plant: within 2 mm of the frictionless run (measured 9.1 against 8.4 mm; 31.9 with eq.
    (17)'s friction at x^k only) and no commanded torque beyond its limit (the held-interval friction is
    kept within ±τ_M)."""
    friction = {"wheel_damping": 2.0, "wheel_friction": 1.0, "arm_damping": 0.2, "arm_friction": 0.1}
    nominal = run_scenario("hand-circle").summary.tracking_error_m.rms_after_transient
    s = run_scenario("hand-circle", urdf_friction=friction).summary
    rms = s.tracking_error_m.rms_after_transient
    print(f"nominal {1e3 * nominal:.2f} mm, modelled friction {1e3 * rms:.2f} mm, {s.message}")
    assert s.status == "ok" and s.torque_limit_violations == 0 and rms < nominal + 0.002


@pytest.mark.parametrize("friction", [{}, {"wheel_damping": 1.0}], ids=["none", "wheel-damping"])
def test_the_held_torque_gives_the_planned_mean_acceleration(tmp_path, friction):
    """One step of the controller, its torque held for δ = 20 ms on the reduced plant, the arms moving at up to
    0.6 rad/s: eq. (17) at x^k ([mpc] held_torque = "start", the paper's) misses the interval's mean
    accelerations u⁰ of the plan by what Ψ, α, gravity and the friction change over the interval (measured,
    no friction: 1.35 rad/s² on an elbow, 7.9 with 1 N·m·s/rad on each wheel); at the plan's middle state
    (``"midpoint"``) the largest miss is a seventh or less (0.11, 0.63), every row's a fifth or under 0.03."""
    from wipmpc.dynamics.reduced_model import RobotState
    from wipmpc.ismpc.controller import ISMPC
    from wipmpc.plants.reduced import ReducedModelPlant
    from wipmpc.problem import build_problem

    base = load_scenario("navigation-sine")
    if friction:
        base = with_urdf_friction(base, friction, tmp_path)
    misses = {}
    for held in ("start", "midpoint"):
        scenario = base.with_overrides(mpc={"held_torque": held})
        scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, enabled=False))
        problem = build_problem(scenario)
        robot = problem.robot
        q = problem.initial_state.q.copy()
        q[4:] = [0.3, 0.2, 0.0, 0.2]
        nu = np.zeros(robot.nv)
        nu[0], nu[3:] = 0.3, [0.6, -0.3, 0.2, 0.5]
        controller = ISMPC(robot, problem.task, problem.reference, problem.config)
        controller.step(0.0, RobotState(q, nu))
        plan = controller.last_plan
        assert np.all(np.abs(plan.tau) < robot.tau_limit)  # not at a limit: the torque is eq. (17)'s
        plant = ReducedModelPlant(robot, substep_s=0.0005)
        plant.reset(RobotState(q, nu))
        dt = problem.config.dt
        rows = np.r_[0, 1, 3 : robot.nv]
        misses[held] = np.abs((plant.step(plan.tau, dt).nu - nu)[rows] / dt - plan.U[0])
    start, mid = misses["start"], misses["midpoint"]
    print(f"mean acceleration miss over δ: at x^k {start.round(3)}, at the middle state {mid.round(3)}")
    assert start.max() > 0.3  # holding eq. (17) of x^k for δ matters ...
    assert mid.max() < 0.15 * start.max() and np.all(mid < np.maximum(0.2 * start, 0.03))  # ... the midpoint fixes it


@pytest.mark.parametrize(("urdf", "expected"), [(None, "URDF file not found"), ("<robot><link", "unreadable URDF")])
def test_urdf_friction_on_a_broken_robot_is_a_one_line_error(tmp_path, urdf, expected):
    """A joint map whose URDF is missing or malformed: the same one-line error as a run without the option."""
    from wipmpc.robot.description import DATA_DIR

    (tmp_path / "alter_ego.toml").write_text((DATA_DIR / "alter_ego.toml").read_text())
    if urdf is not None:
        (tmp_path / "alter_ego.urdf").write_text(urdf)
    text = (Path(load_scenario("navigation-sine").source)).read_text()
    text = text.replace('description = "alter_ego"', 'description = "alter_ego.toml"')
    (tmp_path / "s.toml").write_text(text)
    args = ["run", str(tmp_path / "s.toml"), "--urdf-friction", "1,0.5", "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in result.output, result.output
