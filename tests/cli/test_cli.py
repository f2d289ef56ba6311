"""The command line: outputs of a run, and one clear line (never a traceback) on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wipmpc.cli import main
from wipmpc.robot.description import DATA_DIR
from wipmpc.scenarios.schema import SCENARIO_DIR

NAV = (SCENARIO_DIR / "navigation-sine.toml").read_text()


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def test_run_writes_summary_series_and_plots(tmp_path: Path):
    out = tmp_path / "nav"
    res = _invoke("run", "navigation-sine", "--duration", "1.0", "--transient", "0.5", "--out", str(out), "--quiet")
    assert res.exit_code == 3, res.output  # balanced; P starts 0.1 m off: not within 15 mm RMS after 0.5 s
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "status",
        "fell",
        "sim_time_s",
        "tracking_error_m",
        "transient_s",
        "torque_nm",
        "torque_limit_violations",
        "mpc_ms",
        "qp_failures",
        "stability_constraint",
    ):
        assert key in s
    assert s["status"] == "off-track" and s["sim_time_s"] == pytest.approx(1.0)
    assert set(s["tracking_error_m"]) >= {"rms_after_transient", "max_after_transient", "final"}
    assert set(s["mpc_ms"]) == {"median", "p99", "max"}
    assert len(s["torque_nm"]["max_abs"]) == len(s["torque_nm"]["limit"]) == 6
    with np.load(out / "timeseries.npz") as z:
        assert z["t"].shape == (51,) and z["q"].shape == (51, 8) and z["tau"].shape == (51, 6)
        z_q = z["q"]
    csv = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert csv.shape[0] == 51
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert len(header) == csv.shape[1]
    for joint in ("right_elbow_joint", "left_shoulder_pitch_joint"):  # arm columns by joint name
        assert {f"q_{joint}", f"v_{joint}", f"tau_{joint}"} <= set(header)
    np.testing.assert_allclose(csv[:, header.index("q_right_elbow_joint")], z_q[:, 5], rtol=1e-8, atol=1e-12)
    for png in ("tracking_torques.png", "pitch.png", "strobe.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_no_stability_constraint_reports_fell(tmp_path: Path):
    res = _invoke(
        "run", "helix", "--no-stability-constraint", "--duration", "3", "--transient", "0", "--out", str(tmp_path), "-q"
    )
    assert res.exit_code == 4
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "fell" and s["fell"] and not s["stability_constraint"]
    assert s["sim_time_s"] < 3.0  # what was computed up to the fall is written


def _scenario(tmp_path: Path, text: str, name: str = "s.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _robot_variant(tmp_path: Path, urdf_edit=None, map_edit=None) -> str:
    urdf = (DATA_DIR / "alter_ego.urdf").read_text()
    rmap = (DATA_DIR / "alter_ego.toml").read_text().replace('urdf = "alter_ego.urdf"', 'urdf = "robot.urdf"')
    (tmp_path / "robot.urdf").write_text(urdf_edit(urdf) if urdf_edit else urdf)
    (tmp_path / "robot.toml").write_text(map_edit(rmap) if map_edit else rmap)
    return NAV.replace('description = "alter_ego"', 'description = "robot.toml"')


BAD_INPUTS = {
    "unknown scenario": (lambda p: "no-such-scenario", "unknown scenario 'no-such-scenario'"),
    "malformed toml": (lambda p: _scenario(p, NAV + "\n[mpc\n"), "malformed TOML"),
    "missing table": (lambda p: _scenario(p, NAV.replace("[task]", "[tusk]")), "[task]"),
    "missing key": (lambda p: _scenario(p, NAV.replace('type = "navigation"', "")), "type"),
    "negative horizon": (lambda p: _scenario(p, NAV.replace("horizon = 25", "horizon = -3")), "horizon: must be > 0"),
    "zero dt": (lambda p: _scenario(p, NAV.replace("dt = 0.02", "dt = 0.0")), "dt: must be > 0"),
    "unknown key": (lambda p: _scenario(p, NAV.replace("horizon = 25", "horizon = 25\nhorizn = 3")), "horizn"),
    "wrong type": (lambda p: _scenario(p, NAV.replace("horizon = 25", 'horizon = "long"')), "must be a number"),
    "weights size": (lambda p: _scenario(p, NAV.replace("[0.05, 0.05, 1.0, 1.0, 1.0, 1.0]", "[1, 2]")), "W_u needs 6"),
    "unknown solver": (lambda p: _scenario(p, NAV.replace('solver = "daqp"', 'solver = "nope"')), "unknown QP solver"),
    "unknown reference": (lambda p: _scenario(p, NAV.replace('type = "sine"', 'type = "zigzag"')), "zigzag"),
    "unknown frame": (
        lambda p: _scenario(p, NAV.replace('type = "navigation"\nd = 0.2', 'type = "hand_position"\nframe = "claw"')),
        "unknown frame 'claw'",
    ),
    "unknown robot": (lambda p: _scenario(p, NAV.replace('"alter_ego"', '"r2d2"')), "unknown robot 'r2d2'"),
    "unknown joint": (
        lambda p: _scenario(p, _robot_variant(p, map_edit=lambda m: m.replace('"right_elbow_joint"', '"right_knee"'))),
        "unknown joint 'right_knee'",
    ),
    "torque limit zero": (
        lambda p: _scenario(p, _robot_variant(p, map_edit=lambda m: m + "\n[torque_limits]\nright_elbow_joint = 0\n")),
        "must be a positive number",
    ),
    "negative mass": (
        lambda p: _scenario(p, _robot_variant(p, urdf_edit=lambda u: u.replace('value="1.8"', 'value="-1.8"', 1))),
        "link 'right_upper_arm': mass must be a number ≥ 0, got -1.8",
    ),
    "unreadable urdf": (
        lambda p: _scenario(p, _robot_variant(p, urdf_edit=lambda u: u[: len(u) // 2])),
        "unreadable URDF",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_gives_one_line(tmp_path: Path, case: str):
    make, expected = BAD_INPUTS[case]
    res = _invoke("run", make(tmp_path), "--duration", "0.1", "--transient", "0", "--out", str(tmp_path / "out"), "-q")
    assert res.exit_code == 2, res.output
    lines = [line for line in res.output.strip().splitlines() if line]
    assert len(lines) == 1, res.output
    assert lines[0].startswith("wipmpc: error:")
    assert expected in lines[0]
    assert "Traceback" not in res.output


def test_console_script_exit_code(tmp_path: Path):
    """Through a real process: non-zero exit and no traceback on stderr."""
    proc = subprocess.run([sys.executable, "-m", "wipmpc", "run", "nope"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "unknown scenario 'nope'" in proc.stderr


def test_list_shows_scenarios_and_solvers():
    res = _invoke("list")
    assert res.exit_code == 0
    assert "navigation-sine" in res.output and "helix" in res.output and "daqp" in res.output


def _armless_map(rmap: str) -> str:
    """The joint map with no actuated body joint and no hands (a plain WIP: the arms locked hanging)."""
    start, end = rmap.index("actuated = ["), rmap.index("]", rmap.index("actuated = ["))
    rmap = rmap[:start] + "actuated = []" + rmap[end + 1 :]
    hands = rmap.index("[hands]")
    rmap = rmap[:hands] + rmap[rmap.index("[locked]") :]
    arms = ("right_shoulder_pitch_joint", "right_elbow_joint", "left_shoulder_pitch_joint", "left_elbow_joint")
    return rmap.replace("[locked]\n", "[locked]\n" + "".join(f"{j} = 0.0\n" for j in arms))


@pytest.mark.parametrize("plant", ["reduced", "mujoco"])
def test_robot_without_arms_or_hands_tracks_on_both_plants(tmp_path: Path, plant: str):
    """n_a = 0 and no [hands]: the defaults that name hands (the adaptation's payloads) follow the robot."""
    text = _robot_variant(tmp_path, map_edit=_armless_map)
    text = text.replace("W_u = [0.05, 0.05, 1.0, 1.0, 1.0, 1.0]", "W_u = [0.05, 0.05]").replace(
        "q_a = [0.0, 0.0, 0.0, 0.0]", "q_a = []"
    )
    path = _scenario(tmp_path, text + "\n[estimator.adaptation]\nenabled = true\n")
    out = tmp_path / "out"
    res = _invoke("run", path, "--plant", plant, "--com-offset", "0.03,0,0", "--no-plots", "-q", "--out", str(out))
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and len(s["torque_nm"]["limit"]) == 2
    assert s["tracking_error_m"]["rms_after_transient"] < 0.008  # 3.9 mm measured with the 3-cm CoM offset
    names = {"body.mass", "body.mc_x", "body.mc_y", "body.mc_z", "scale"}  # no payload: no hand
    assert set(s["disturbance_estimate"]["inertial"]["final"]) == names


def test_run_reports_the_identified_latency_and_the_lost_measurements(tmp_path: Path):
    res = _invoke(
        "run", "navigation-sine", "--delay", "2", "--dropout", "0.05", "--duration", "3", "--transient", "1",
        "--no-plots", "--out", str(tmp_path),
    )  # fmt: skip
    assert res.exit_code in (0, 3), res.output
    s = json.loads((tmp_path / "summary.json").read_text())
    found, lost = s["disturbance_estimate"]["delay_steps"], s["disturbances"]["measurements_lost"]
    assert found["final"] == 2 and lost > 0
    assert f"latency identified: 2 steps (from {found['settled_s']:.2f} s)" in res.output
    assert f"measurements lost: {lost}, of which {s['disturbances']['measurements_bridged']} bridged" in res.output
