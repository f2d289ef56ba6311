"""Disturbances: pushes, model mismatch and payload, sensor noise and delay, [disturbances] errors."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner

from wipmpc.cli.disturbance_options import parse_push_option
from wipmpc.cli.main import main
from wipmpc.disturbances import Disturbances, Push, SensorNoise
from wipmpc.dynamics.reduced_model import dynamics_terms
from wipmpc.errors import ConfigError
from wipmpc.plants.mujoco import MujocoPlant
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.robot.description import load_robot
from wipmpc.robot.perturb import perturb_robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario
from wipmpc.simulation import make_plant, simulate

HAVE_MUJOCO = importlib.util.find_spec("mujoco") is not None
PUSH_AT = 1.0
DURATION = 2.6  # [s] 1.6 s after the push: a fall shows well before


def _scenario(disturbances: Disturbances | None = None, duration: float = DURATION):
    scenario = load_scenario("navigation-sine").with_overrides(simulation={"duration": duration, "transient": 0.0})
    return dataclasses.replace(scenario, disturbances=disturbances or Disturbances())


def _run(disturbances: Disturbances | None = None, duration: float = DURATION, plant: str = "reduced"):
    problem = build_problem(_scenario(disturbances, duration))
    with np.errstate(all="ignore"):  # a falling run diverges
        return simulate(problem, plant=make_plant(problem, plant))


PLANTS = ["reduced", pytest.param("mujoco", marks=pytest.mark.skipif(not HAVE_MUJOCO, reason="no mujoco"))]


@pytest.fixture(scope="module")
def baselines():
    return {}


def _baseline(baselines, plant="reduced"):
    if plant not in baselines:
        baselines[plant] = _run(plant=plant)
    return baselines[plant]


@pytest.fixture(scope="module")
def baseline(baselines):
    return _baseline(baselines)


@pytest.fixture(scope="module")
def robot():
    return load_robot("alter_ego")


# --- pushes -------------------------------------------------------------------------------------


@pytest.mark.parametrize("plant", PLANTS)
def test_moderate_push_changes_the_trajectory_and_is_survived(baselines, plant):
    baseline = _baseline(baselines, plant)
    push = Push(time_s=PUSH_AT, force_n=30.0, duration_s=0.1, direction="forward", body="torso")
    result = _run(Disturbances(pushes=(push,)), plant=plant)
    assert result.status == "ok", result.message
    before = baseline.log.t < PUSH_AT - 1e-9
    np.testing.assert_array_equal(result.log.q[before], baseline.log.q[before])  # nothing before the push
    after = baseline.log.t > PUSH_AT + 0.3
    assert np.max(np.abs(result.log.q[after] - baseline.log.q[after])) > 5e-3
    # a forward push drives the robot forward of where it would be (until the tracking brings it back)
    during = (baseline.log.t > PUSH_AT) & (baseline.log.t <= PUSH_AT + 0.5)
    assert result.log.q[during, 0].mean() > baseline.log.q[during, 0].mean()
    entry = result.disturbances["pushes"][0]
    assert entry["impulse_ns"] == push.force_n * push.duration_s
    assert entry["applied_impulse_ns"] == pytest.approx(3.0, abs=1e-9)
    assert entry["force_world_n"] == [30.0, 0.0, 0.0]
    assert result.disturbances["total_impulse_ns"] == push.impulse_ns


@pytest.mark.parametrize("plant", PLANTS)
def test_huge_push_makes_the_robot_fall(plant):
    push = Push(time_s=PUSH_AT, force_n=1000.0, duration_s=0.1, direction="backward", body="head")
    result = _run(Disturbances(pushes=(push,)), plant=plant)
    assert result.status == "fell", result.message
    assert result.log.t[-1] < DURATION - 0.5
    assert result.disturbances["pushes"][0]["impulse_ns"] == 100.0


def test_push_between_control_instants_applies_the_whole_impulse():
    # starts and ends inside control intervals (δ = 0.02 s): the intervals are cut at its ends
    push = Push(time_s=0.013, force_n=7.0, duration_s=0.0333, direction=(0.0, 2.0), body="right")
    result = _run(Disturbances(pushes=(push,)), duration=0.2)
    entry = result.disturbances["pushes"][0]
    assert entry["applied_impulse_ns"] == pytest.approx(7.0 * 0.0333, abs=1e-12)
    assert entry["force_world_n"] == pytest.approx([0.0, 7.0, 0.0])


def test_push_direction_follows_the_initial_heading():
    push = Push(0.0, 10.0, 0.1, "left")
    np.testing.assert_allclose(push.force_world(np.pi / 2), [-10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(Push(0.0, 10.0, 0.1, "backward").force_world(0.0), [-10.0, 0.0, 0.0])


def test_push_option_parsing():
    assert parse_push_option("3:40:0.1") == Push(3.0, 40.0, 0.1, "forward", "body")
    assert parse_push_option("3:-40:0.1:head") == Push(3.0, 40.0, 0.1, "backward", "head")
    assert parse_push_option("3:-40:0.1:head:left") == Push(3.0, 40.0, 0.1, "right", "head")
    assert parse_push_option("1:0,20:0.2").direction == (0.0, 20.0)
    for bad in ("3:40", "x:40:0.1", "3:40:0", "3:40:0.1:torso:up", "3:0:0.1"):
        with pytest.raises(ConfigError):
            parse_push_option(bad)


def test_unknown_push_body_is_one_line_error(tmp_path):
    result = CliRunner().invoke(
        main,
        [
            "run",
            "navigation-sine",
            "--duration",
            "0.1",
            "--transient",
            "0",
            "-q",
            "--out",
            str(tmp_path),
            "--push",
            "0:5:0.1:nose",
        ],
    )
    assert result.exit_code == 2
    assert "Traceback" not in result.output
    assert "unknown frame 'nose'" in result.output


# --- model mismatch and payload -----------------------------------------------------------------


def _random_states(robot, n=3, seed=0):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-0.5, 0.5, robot.nq), rng.uniform(-1.0, 1.0, robot.nv)) for _ in range(n)]


def test_identity_perturbation_keeps_the_dynamics(robot):
    same = perturb_robot(robot, ModelPerturbation(mass_scale=1.0))
    # the copy path too: a scale of 1 on masses and inertias changes nothing
    copy = perturb_robot(
        robot, ModelPerturbation(mass_scale=1.0, com_offset=(0.0, 0.0, 0.0), payload_mass=0.0, inertia_scale=1.0 + 0.0)
    )
    forced_copy = dataclasses.replace(robot, model=pin.Model(robot.model))
    for other in (same, copy, forced_copy):
        d0, d1 = robot.model.createData(), other.model.createData()
        for q, nu in _random_states(robot):
            M0, c0 = dynamics_terms(robot, d0, q, nu)
            M1, c1 = dynamics_terms(other, d1, q, nu)
            np.testing.assert_array_equal(M0, M1)
            np.testing.assert_array_equal(c0, c1)


def test_mass_scale_scales_total_mass_and_leaves_the_nominal_robot(robot):
    m0 = robot.total_mass
    heavy = perturb_robot(robot, ModelPerturbation(mass_scale=1.2, inertia_scale=0.8))
    assert heavy.total_mass == pytest.approx(1.2 * m0, rel=1e-12)
    assert robot.total_mass == m0
    d0, d1 = robot.model.createData(), heavy.model.createData()
    q, nu = _random_states(robot, 1)[0]
    M0, _ = dynamics_terms(robot, d0, q, nu)
    M1, _ = dynamics_terms(heavy, d1, q, nu)
    assert not np.allclose(M0, M1)
    # gravity only (ν = 0, φ = 0): scales with the mass
    q0 = np.zeros(robot.nq)
    _, g0 = dynamics_terms(robot, d0, q0, np.zeros(robot.nv))
    _, g1 = dynamics_terms(heavy, d1, q0, np.zeros(robot.nv))
    np.testing.assert_allclose(g1, 1.2 * g0, atol=1e-12)


def test_payload_raises_mass_and_moves_com_toward_the_hand(robot):
    loaded = perturb_robot(robot, ModelPerturbation(payload_mass=1.0, payload_frame="right"))
    assert loaded.total_mass == pytest.approx(robot.total_mass + 1.0)
    q = robot.pin_configuration(np.r_[0.0, 0.0, 0.0, 0.0, 1.2, 0.3, 0.0, 0.0])  # right arm raised forward
    hand = robot.frame_id("right_hand")
    coms = []
    for r in (robot, loaded):
        data = r.model.createData()
        coms.append(pin.centerOfMass(r.model, data, q))
        pin.framesForwardKinematics(r.model, data, q)
        p_hand = data.oMf[hand].translation.copy()
    c0, c1 = coms
    assert np.linalg.norm(c1 - p_hand) < np.linalg.norm(c0 - p_hand) - 0.01
    # the mass-weighted mean: c1 = (M c0 + m p_hand) / (M + m)
    np.testing.assert_allclose(c1, (robot.total_mass * c0 + p_hand) / (robot.total_mass + 1.0), atol=1e-12)


def test_com_offset_moves_the_body_com(robot):
    shifted = perturb_robot(robot, ModelPerturbation(com_offset=(0.02, 0.0, 0.0)))
    q = robot.pin_configuration(np.zeros(robot.nq))
    c0 = pin.centerOfMass(robot.model, robot.model.createData(), q)
    c1 = pin.centerOfMass(shifted.model, shifted.model.createData(), q)
    body_mass = robot.model.frames[robot.frame_id("torso")].inertia.mass  # the root link alone
    assert c1[0] - c0[0] == pytest.approx(0.02 * body_mass / robot.total_mass, rel=1e-9)


def test_wheel_radius_scale_rebuilds_with_the_new_radius(robot):
    bigger = perturb_robot(robot, ModelPerturbation(wheel_radius_scale=1.1))
    assert bigger.R == pytest.approx(1.1 * robot.R)
    iv = bigger.model.joints[bigger.wheel_joint_ids[0]].idx_v
    assert abs(bigger.G_pin[iv, 0]) == pytest.approx(1.0 / bigger.R)
    assert bigger.total_mass == pytest.approx(robot.total_mass)


def test_reduced_plant_runs_on_the_perturbed_robot(robot):
    problem = build_problem(_scenario(Disturbances(perturbation=ModelPerturbation(mass_scale=1.2))))
    plant = make_plant(problem)
    assert isinstance(plant, ReducedModelPlant)
    assert plant.robot.total_mass == pytest.approx(1.2 * problem.robot.total_mass)
    assert problem.robot.total_mass == pytest.approx(robot.total_mass)  # the controller keeps the nominal model


@pytest.mark.skipif(not HAVE_MUJOCO, reason="no mujoco")
def test_mujoco_plant_receives_the_perturbation():
    perturbation = ModelPerturbation(mass_scale=1.2, payload_mass=0.5)
    problem = build_problem(_scenario(Disturbances(perturbation=perturbation)))
    plant = make_plant(problem, "mujoco")
    try:
        assert plant.perturbation == perturbation
        assert plant.model.body_mass.sum() == pytest.approx(1.2 * problem.robot.total_mass + 0.5, rel=1e-9)
    finally:
        plant.close()


def test_mismatch_and_payload_survive(baseline):
    mismatch = ModelPerturbation(mass_scale=1.2, inertia_scale=0.8, payload_mass=0.5)
    result = _run(Disturbances(perturbation=mismatch), duration=1.5)
    assert result.status == "ok", result.message
    assert not np.array_equal(result.log.q, baseline.log.q[: result.log.q.shape[0]])
    assert result.disturbances["mismatch"]["mass_scale"] == 1.2
    assert result.disturbances["payload"] == {"mass_kg": 0.5, "frame": "right"}


# --- sensing ------------------------------------------------------------------------------------


class _Recorder:
    """Wraps the controller and keeps the states it is given."""

    def __init__(self, controller):
        self.controller = controller
        self.seen = []

    def plan(self, t, state):
        self.seen.append(np.r_[state.q, state.nu])
        return self.controller.plan(t, state)

    @property
    def qp_failures(self):
        return self.controller.qp_failures


SHORT = 0.6


@pytest.fixture(scope="module")
def short_baseline():
    return _run(duration=SHORT)


def test_zero_noise_and_zero_delay_reproduce_the_undisturbed_run(short_baseline):
    result = _run(Disturbances(noise=SensorNoise(scale=0.0), delay_steps=0, seed=123), duration=SHORT)
    np.testing.assert_array_equal(result.log.q, short_baseline.log.q)
    np.testing.assert_array_equal(result.log.tau, short_baseline.log.tau)
    explicit = _run(Disturbances(noise=SensorNoise(q_std=0.0, nu_std=0.0)), duration=SHORT)
    np.testing.assert_array_equal(explicit.log.tau, short_baseline.log.tau)


def test_delay_shifts_what_the_controller_sees(short_baseline):
    from wipmpc.ismpc.controller import ISMPC

    k = 3
    problem = build_problem(_scenario(Disturbances(delay_steps=k), duration=SHORT))
    recorder = _Recorder(ISMPC(problem.robot, problem.task, problem.reference, problem.config))
    result = simulate(problem, controller=recorder, plant=make_plant(problem))
    true = np.c_[result.log.q, result.log.nu]
    seen = np.array(recorder.seen)
    np.testing.assert_array_equal(seen[k:], true[:-k])
    np.testing.assert_array_equal(seen[:k], np.repeat(true[:1], k, axis=0))
    np.testing.assert_array_equal(np.c_[result.log.extra["q_measured"], result.log.extra["nu_measured"]], seen)
    assert not np.array_equal(result.log.tau, short_baseline.log.tau)
    assert result.disturbances["delay_s"] == pytest.approx(k * problem.config.dt)


def test_noise_is_seeded_and_has_the_requested_spread():
    noisy = Disturbances(noise=SensorNoise(scale=1.0), seed=5)
    a, b = _run(noisy, duration=SHORT), _run(noisy, duration=SHORT)
    np.testing.assert_array_equal(a.log.extra["q_measured"], b.log.extra["q_measured"])
    other = _run(dataclasses.replace(noisy, seed=6), duration=SHORT)
    assert not np.array_equal(other.log.extra["q_measured"], a.log.extra["q_measured"])
    error = a.log.extra["q_measured"] - a.log.q
    q_std, _ = noisy.noise.std(4)
    np.testing.assert_allclose(error.std(axis=0), q_std, rtol=0.5)
    assert a.status == "ok"


# --- the [disturbances] section -----------------------------------------------------------------

GOOD = """
[disturbances]
seed = 3
delay_steps = 1
noise = { q = 0.001, nu = [0.01, 0.01, 0.01, 0.0, 0.0, 0.0, 0.0] }

[disturbances.mismatch]
mass_scale = 1.1
com_offset = [0.01, 0.0, 0.0]

[disturbances.payload]
mass = 0.3
frame = "left"

[[disturbances.push]]
time = 0.5
impulse = 2.0
duration = 0.05
direction = [0.0, -1.0]
body = "head"
"""


def _scenario_file(tmp_path: Path, extra: str) -> Path:
    text = (SCENARIO_DIR / "navigation-sine.toml").read_text() + extra
    path = tmp_path / "scen.toml"
    path.write_text(text)
    return path


def test_disturbances_section_is_parsed(tmp_path):
    d = load_scenario(str(_scenario_file(tmp_path, GOOD))).disturbances
    assert d.seed == 3 and d.delay_steps == 1
    assert d.perturbation == ModelPerturbation(
        mass_scale=1.1, com_offset=(0.01, 0.0, 0.0), payload_mass=0.3, payload_frame="left"
    )
    assert d.pushes == (Push(0.5, 40.0, 0.05, (0.0, -1.0), "head"),)
    q_std, nu_std = d.noise.std(4)
    assert q_std.tolist() == [0.001] * 8 and nu_std[0] == 0.01


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        ("[disturbances]\nsede = 1\n", "[disturbances] sede: unknown key"),
        ("[disturbances.mismatch]\nmass_scale = -1.0\n", "[disturbances.mismatch] mass_scale: must be > 0"),
        ("[disturbances.mismatch]\ncom_offset = [0.1]\n", "[disturbances.mismatch] com_offset: needs 3 entries"),
        ("[disturbances]\ndelay_steps = 1.5\n", "[disturbances] delay_steps: must be a whole number"),
        ("[[disturbances.push]]\ntime = 1.0\n", "[disturbances.push[0]] force: give exactly one of force"),
        ('[[disturbances.push]]\ntime = 1\nforce = 5\ndirection = "up"\n', "direction: 'up' is not one of"),
        ("[[disturbances.push]]\ntime = 1\nforce = 5\nwhen = 2\n", "[disturbances.push[0]] when: unknown key"),
        ('[disturbances.payload]\nmass = "heavy"\n', "[disturbances.payload] mass: must be a number"),
    ],
)
def test_bad_disturbances_section_is_one_line_error(tmp_path, extra, expected):
    path = _scenario_file(tmp_path, "\n" + extra)
    result = CliRunner().invoke(
        main, ["run", str(path), "--duration", "0.1", "--transient", "0", "-q", "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and expected in lines[0], result.output


@pytest.mark.parametrize(
    "args",
    [
        ["--mass-scale", "0"],
        ["--payload", "x"],
        ["--noise", "-1"],
        ["--delay", "-2"],
        ["--com-offset", "1,2"],
        ["--payload", "0.2:nohand"],
    ],
)
def test_bad_run_options_are_one_line_errors(tmp_path, args):
    result = CliRunner().invoke(
        main, ["run", "navigation-sine", "--duration", "0.1", "--transient", "0", "-q", "--out", str(tmp_path), *args]
    )
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_run_options_reach_the_summary(tmp_path):
    import json

    result = CliRunner().invoke(
        main,
        [
            "run",
            "navigation-sine",
            "--duration",
            "0.2",
            "--transient",
            "0",
            "-q",
            "--out",
            str(tmp_path),
            "--push",
            "0.05:20:0.1:head:left",
            "--payload",
            "0.2",
            "--mass-scale",
            "1.1",
            "--noise",
            "0.5",
            "--delay",
            "1",
            "--seed",
            "9",
        ],
    )
    assert result.exit_code == 3, result.output  # 0.2 s: balanced, no tracking figure yet (off-track)
    d = json.loads((tmp_path / "summary.json").read_text())["disturbances"]
    assert d["pushes"][0]["impulse_ns"] == pytest.approx(2.0)
    assert d["pushes"][0]["direction"] == "left"
    assert d["payload"]["mass_kg"] == 0.2 and d["mismatch"]["mass_scale"] == 1.1
    assert d["delay_steps"] == 1 and d["seed"] == 9 and d["noise"]["q_std"][0] == pytest.approx(1e-3)


# --- push study ---------------------------------------------------------------------------------


def test_push_study_brackets_then_bisects_to_the_tolerance(monkeypatch):
    import wipmpc.experiments.push as study

    limit = 123.4  # [N]: survived below
    monkeypatch.setattr(study, "_survives", lambda s, force: (force < limit, "ok" if force < limit else "fell"))
    result = study.largest_push(study.PushStudy("navigation-sine", duration_s=0.1, tolerance_ns=0.05))
    assert result.survived_force_n < limit <= result.failed_force_n
    assert (result.failed_force_n - result.survived_force_n) * 0.1 <= 0.05
    assert result.survived_impulse_ns == pytest.approx(result.survived_force_n * 0.1)
    forces = [f for f, *_ in result.evaluations]
    assert forces[:4] == [20.0, 40.0, 80.0, 160.0]  # doubling until the first fall
    low = study.largest_push(study.PushStudy("navigation-sine", first_force_n=1000.0, tolerance_ns=0.05))
    assert low.survived_force_n < limit <= low.failed_force_n
    with pytest.raises(ConfigError):
        study.PushStudy("navigation-sine", direction="up")


def test_an_interrupted_push_search_keeps_its_bracket(monkeypatch):
    """The fifth run is interrupted (SIGINT): the search stops there with the bracket of the four before."""
    import wipmpc.experiments.push as study

    calls = []

    def survives(s, force):
        calls.append(force)
        if len(calls) == 5:
            return False, "interrupted: SIGINT"
        return force < 123.4, "ok" if force < 123.4 else "fell"

    monkeypatch.setattr(study, "_survives", survives)
    result = study.largest_push(study.PushStudy("navigation-sine", duration_s=0.1, tolerance_ns=0.05))
    assert result.interrupted and len(calls) == 5 and len(result.evaluations) == 4
    assert (result.survived_force_n, result.failed_force_n) == (80.0, 160.0)
    assert result.as_dict()["interrupted"] and "(interrupted)" in study.format_markdown([result])


def test_push_study_cli_writes_its_result(tmp_path):
    import json

    args = [
        "study",
        "push",
        "navigation-sine",
        "--at",
        "0.2",
        "--settle-s",
        "0.3",
        "--tolerance",
        "10",
        "--directions",
        "backward",
        "--body",
        "head",
        "--out",
        str(tmp_path),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "push_study.json").read_text())
    (entry,) = data["results"]
    assert entry["direction"] == "backward" and entry["largest_survived_impulse_ns"] > 0
    assert entry["smallest_failed_impulse_ns"] - entry["largest_survived_impulse_ns"] <= 10
    assert "| backward |" in (tmp_path / "push_study.md").read_text()
    bad = CliRunner().invoke(main, ["study", "push", "navigation-sine", "--body", "nose"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output and "unknown frame 'nose'" in bad.output


def test_the_default_push_point_is_the_robots_root_link():
    """``body`` (a push's default) names the URDF's root link: ALTER-EGO's torso, another robot's base_link."""
    roller = load_robot(Path(__file__).parent / "data" / "roller" / "roller.toml")
    assert load_robot("alter_ego").point_frame("body") == "torso"
    assert roller.point_frame("body") == "base_link" and roller.point_frame("right") == "tool"
    reduced = ReducedModelPlant(roller)
    reduced.set_external_force("body", np.array([5.0, 0.0, 0.0]))
    assert list(reduced._forces) == [roller.frame_id("base_link")]
    mujoco = MujocoPlant(roller)
    mujoco.set_external_force("body", np.array([5.0, 0.0, 0.0]))
    assert "wip_force_base_link" in {mujoco.spec.actuators[i].name for i in range(len(mujoco.spec.actuators))}
