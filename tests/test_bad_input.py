"""Fuzz suite of bad inputs: scenario files, joint maps and URDFs, command-line options, campaign files.

Every case must give exit status 2, exactly one line on stderr starting ``wipmpc: error:``, naming
the source (the file and key, or the option), no traceback, nothing on stdout, within seconds.
The cases run in-process through click's CliRunner (stderr kept apart) for speed; a few run
through a real process to see what native code (urdfdom) writes on file descriptor 2.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner

from wipmpc.cli import main
from wipmpc.robot.description import DATA_DIR
from wipmpc.scenarios.schema import SCENARIO_DIR

NAV = (SCENARIO_DIR / "navigation-sine.toml").read_text()
URDF = (DATA_DIR / "alter_ego.urdf").read_text()
MAP = (DATA_DIR / "alter_ego.toml").read_text().replace('urdf = "alter_ego.urdf"', 'urdf = "robot.urdf"')
SECONDS = 5.0  # "within a few seconds", per case

Args = Callable[[Path], list[str]]
CASES: list[tuple[str, str, Args, str]] = []  # (kind, name, args of `wipmpc`, expected source in the line)


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _file(tmp: Path, text: str | bytes, name: str = "s.toml") -> str:
    path = tmp / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(path)


def scenario(name: str, expected: str, old: str = "", new: str = "", *, text: str | bytes | None = None) -> None:
    """A scenario file: NAV with ``old`` replaced by ``new`` (or ``text``); the message names s.toml and the key."""

    def args(tmp: Path) -> list[str]:
        body = text if text is not None else (_sub(NAV, old, new) if old else NAV + new)
        return ["run", _file(tmp, body), "-q", "--out", str(tmp / "out")]

    CASES.append(("scenario file", name, args, expected))


def robot(name: str, expected: str, urdf: Callable[[str], str] | None = None, rmap: Callable[[str], str] | None = None):
    """A joint map and URDF next to a scenario that uses them."""

    def args(tmp: Path) -> list[str]:
        (tmp / "robot.urdf").write_text(urdf(URDF) if urdf else URDF)
        (tmp / "robot.toml").write_text(rmap(MAP) if rmap else MAP)
        body = _sub(NAV, 'description = "alter_ego"', 'description = "robot.toml"')
        return ["run", _file(tmp, body), "-q", "--out", str(tmp / "out")]

    CASES.append(("joint map / URDF", name, args, expected))


def cli(name: str, expected: str, *argv: str) -> None:
    """Command-line options (the scenario, when needed, is the built-in navigation-sine)."""
    CASES.append(("CLI option", name, lambda tmp: [a.replace("{tmp}", str(tmp)) for a in argv], expected))


CAMPAIGN = """
name = "fuzz"
scenarios = ["navigation-sine"]
runs = 2
seed = 1
duration = 6.0
transient = 2.0

[mismatch]
mass_scale = { uniform = [0.9, 1.1] }

[payload]
mass = 0.1
frame = "right"

[sensing]
noise = 1.0
delay_steps = { choice = [0, 1] }

[push]
impulse = { uniform = [0.0, 2.0] }
duration = 0.1
time = { uniform = [1.0, 4.0] }
direction = "random"
body = "torso"
"""


def campaign(name: str, expected: str, old: str = "", new: str = "", *, text: str | None = None) -> None:
    """A campaign file: CAMPAIGN with ``old`` replaced by ``new`` (or ``text``)."""

    def args(tmp: Path) -> list[str]:
        body = text if text is not None else (_sub(CAMPAIGN, old, new) if old else CAMPAIGN + new)
        return ["campaign", _file(tmp, body, "c.toml"), "-q", "--out", str(tmp / "out"), "--workers", "1"]

    CASES.append(("campaign file", name, args, expected))


# --- scenario files ---------------------------------------------------------------------------
H, DT, DUR = "horizon = 25", "dt = 0.02", "duration = 10.0"
for value in ("100000", "0", "-3", "2.5", "1e20", '"long"', "inf", "nan", "true", "[25]"):
    scenario(f"horizon {value}", "[mpc] horizon", H, f"horizon = {value}")
for value in ("0.0", "-0.02", "5e-324", "1e-7", "inf", "nan", "20.0", '"fast"'):
    scenario(f"dt {value}", "[mpc] dt", DT, f"dt = {value}")
scenario("dt longer than the run", "[mpc] dt", DUR, "duration = 0.01")
for value in ("1e308", "1e9", "1e6", "0", "-1", "inf", "-inf", "nan", '"10"'):
    scenario(f"duration {value}", "[simulation] duration", DUR, f"duration = {value}")
for value in ("20.0", "10.0", "-1.0", "inf", "nan"):
    scenario(f"transient {value}", "[simulation] transient", "transient = 5.0", f"transient = {value}")
for value in ("1e-9", "0", "3.5", "-1", "nan", "1e300"):
    scenario(f"fall_pitch {value}", "[simulation] fall_pitch", "fall_pitch = 1.0", f"fall_pitch = {value}")
for value in ("0", "-5", "2.5", "100"):
    scenario(f"max_steps {value}", "max_steps", DUR, f"{DUR}\nmax_steps = {value}")
scenario("substep 0", "[simulation] substep", DUR, f"{DUR}\nsubstep = 0.0")
scenario("substep 1", "[simulation] substep", DUR, f"{DUR}\nsubstep = 1.0")
scenario("plant bullet", "[simulation] plant", DUR, f'{DUR}\nplant = "bullet"')
PHI = 'phi = "equilibrium"'
for value in ("1.2", "5.0", '"upright"', "nan", "-1.0"):
    scenario(f"phi {value}", "[initial_state] phi", PHI, f"phi = {value}")
LOW_FALL = _sub(_sub(NAV, PHI, "phi = 0.3"), "fall_pitch = 1.0", "fall_pitch = 0.2")
scenario("phi beyond a low fall_pitch", "[initial_state] phi", text=LOW_FALL)
QA = "q_a = [0.0, 0.0, 0.0, 0.0]"
for value in ("[5.0, 0.0, 0.0, 0.0]", "[0.0, -1.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]", "[1e300, 0.0, 0.0, 0.0]", "0.5"):
    scenario(f"q_a {value}", "q_a", QA, f"q_a = {value}")
scenario("q_a with a string", "q_a", QA, 'q_a = [0.0, "a", 0.0, 0.0]')
for value in ("[0.0, 0.0, 0.0]", "[1e6, 0, 0, 0, 0, 0, 0]", "[nan, 0, 0, 0, 0, 0, 0]"):
    scenario(f"nu {value}", "nu", QA, f"{QA}\nnu = {value}")
for key, value in (("x", "1e300"), ("y", "inf"), ("theta", "1e9"), ("x", '"0"')):
    scenario(f"{key} {value}", f"[initial_state] {key}", f"{key} = 0.0", f"{key} = {value}")
W_R, W_U = "W_r = 50.0", "W_u = [0.05, 0.05, 1.0, 1.0, 1.0, 1.0]"
for value in ("1e300", "1e9", "-1.0", "nan", "inf", "[50.0, 50.0, 50.0]", "[]"):
    scenario(f"W_r {value}", "W_r", W_R, f"W_r = {value}")
for value in ("0.0", "1e300", "[1, 2]", "[0.05, 0.05, 1.0, 1.0, 1.0, -1.0]"):
    scenario(f"W_u {value}", "W_u", W_U, f"W_u = {value}")
for key, value in (
    ("W_p", "inf"),
    ("W_v", "1e12"),
    ("W_pitch", "1e200"),
    ("W_pitch", "[1.0]"),
    ("q_a_preferred", "1e9"),
):
    old = f"{key} = 1.0" if key in ("W_p", "W_v") else W_R
    scenario(f"{key} {value}", key, old, f"{key} = {value}" if key in ("W_p", "W_v") else f"{W_R}\n{key} = {value}")
for value in ("0.0", "1e9", "[1.0, 2.0, 3.0]", "-1.0"):
    scenario(f"K {value}", "K", "K = 2.0", f"K = {value}")
SOLVER = 'solver = "daqp"'
scenario("solver gurobi", "[mpc] solver", SOLVER, 'solver = "gurobi"')
scenario("solver number", "[mpc] solver", SOLVER, "solver = 3")
scenario("formulation dense", "[mpc] formulation", SOLVER, f'{SOLVER}\nformulation = "dense"')
scenario("sparse with a dense solver", "[mpc] solver", SOLVER, f'{SOLVER}\nformulation = "sparse"')
scenario("held_torque end", "[mpc] held_torque", SOLVER, f'{SOLVER}\nheld_torque = "end"')
scenario("held_torque number", "[mpc] held_torque", SOLVER, f"{SOLVER}\nheld_torque = 1")
scenario(
    "stability_constraint yes", "stability_constraint", "stability_constraint = true", 'stability_constraint = "yes"'
)
scenario("d 0", "[task] d", "d = 0.2   ", "d = 0.0   ")
scenario("d 1e9", "[task] d", "d = 0.2   ", "d = 1e9   ")
scenario("task walk", "[task] type", 'type = "navigation"', 'type = "walk"')
scenario("hand frame claw", "[task] frame", 'type = "navigation"\nd = 0.2', 'type = "hand_position"\nframe = "claw"')
scenario("reference zigzag", "[reference] type", 'type = "sine"', 'type = "zigzag"')
for key, value in (("speed", "1e300"), ("wavelength", "0.0"), ("amplitude", "inf"), ("start", "[1.0, 2.0, 3.0]")):
    old = {"speed": "speed = 0.3", "wavelength": "wavelength = 1.0", "amplitude": "amplitude = 0.2"}.get(key)
    scenario(f"reference {key} {value}", f"[reference] {key}", old or "start = [0.1, 0.0]", f"{key} = {value}")
scenario("reference unknown key", "[reference] speeed", "speed = 0.3", "speed = 0.3\nspeeed = 1")
scenario("missing [task]", "[task]", "[task]", "[tusk]")
scenario("missing [reference]", "[reference]", "[reference]", "[referenc]")
scenario("missing [robot]", "[robot]", "[robot]", "[robo]")
scenario("unknown top-level key", "colour", 'name = "navigation-sine"', 'name = "navigation-sine"\ncolour = 1')
scenario("unknown [mpc] key", "[mpc] horizn", H, f"{H}\nhorizn = 3")
for value in ("-0.01", "0", "[0.01, 0.01]", '"low"', "nan"):  # the sensor's velocity noise σ: > 0, one or 7 entries
    scenario(
        f"estimator velocity_noise {value}",
        "[estimator] velocity_noise",
        new=f"\n[estimator]\nvelocity_noise = {value}\n",
    )
AD = "\n[estimator.adaptation]\n"
for key, value in (
    ("process_noise", "-1e-5"),
    ("initial_covariance", "0"),
    ("refresh_threshold", "nan"),
    ("enabled", '"yes"'),
    ("scale", "2"),
    ("bodies", '"body"'),
    ("payloads", '["left", "left"]'),
    ("payloads", "[1, 2]"),
    ("rate", "0.1"),
):
    scenario(f"adaptation {key} {value}", f"[estimator.adaptation] {key}", new=f"{AD}{key} = {value}\n")
scenario("adaptation frame unknown", "lefty", new=f'{AD}payloads = ["lefty"]\n')
cli("--adaptation with a value", "--adaptation", "run", "navigation-sine", "--adaptation=3", "-q")
for value in ("-1", "1.5", "26", "100000", '"two"', "true", "nan"):  # known latency: whole steps in [0, N]
    scenario(f"latency_steps {value}", "[mpc] latency_steps", H, f"{H}\nlatency_steps = {value}")
scenario(
    "latency_steps contradicts [estimator] delay_steps",
    "[mpc] latency_steps",
    text=_sub(NAV, H, f"{H}\nlatency_steps = 2") + "\n[estimator]\ndelay_steps = 1\n",
)
scenario("[mpc] not a table", "[mpc] must be a table", text="mpc = 3\n" + _sub(NAV, "[mpc]", "[mpc_x]"))
scenario("malformed TOML", "malformed TOML", text=NAV + "\n[mpc\n")
scenario("not a text file", "not a text file", text=b"\xff\xfe\x00garbage\x81")
scenario("empty file", "[robot]", text="")
scenario("name not a string", "name", 'name = "navigation-sine"', "name = 5")
DIST = "\n[disturbances]\n"
for key, value in (
    ("delay_steps", "1.5"),
    ("delay_steps", "-1"),
    ("delay_steps", "100000"),
    ("delay_steps", "600"),
    ("seed", "-1"),
    ("seed", "1.5"),
    ("noise", "-1.0"),
    ("noise", "1e9"),
    ("noise", '"loud"'),
    ("noise", "{ q = [1e9] }"),
    ("noise", "{ scale = 1.0, volume = 2 }"),
):
    scenario(f"disturbances {key} {value}", key if key != "noise" else "noise", new=f"{DIST}{key} = {value}\n")
PUSH = "\n[[disturbances.push]]\n"
for name, body in (
    ("after the end", "time = 12.0\nforce = 10.0"),
    ("at the end", "time = 10.0\nforce = 10.0"),
    ("force 1e300", "time = 1.0\nforce = 1e300"),
    ("force negative", "time = 1.0\nforce = -5.0"),
    ("force and impulse", "time = 1.0\nforce = 5.0\nimpulse = 1.0"),
    ("neither force nor impulse", "time = 1.0"),
    ("duration 0", "time = 1.0\nforce = 5.0\nduration = 0.0"),
    ("impulse too large", "time = 1.0\nimpulse = 1e5\nduration = 0.01"),
    ("unknown body", 'time = 1.0\nforce = 5.0\nbody = "nosuchbody"'),
    ("direction up", 'time = 1.0\nforce = 5.0\ndirection = "up"'),
    ("direction zero", "time = 1.0\nforce = 5.0\ndirection = [0.0, 0.0]"),
    ("time missing", "force = 5.0"),
    ("time nan", "time = nan\nforce = 5.0"),
):
    scenario(f"push {name}", "[disturbances.push[0]]", new=PUSH + body + "\n")
scenario("push not an array", "[disturbances] push", new=DIST + "push = 3\n")
for key, value in (
    ("mass_scale", "0.0"),
    ("mass_scale", "1e9"),
    ("inertia_scale", "-1.0"),
    ("wheel_radius_scale", "inf"),
    ("com_offset", "[1.0, 2.0]"),
    ("com_offset", "[5.0, 0.0, 0.0]"),
    ("wheel_damping", "-1.0"),
    ("wheel_damping", "1e3"),
    ("wheel_friction", "nan"),
    ("arm_damping", '"high"'),
    ("arm_friction", "[0.1, 0.1]"),
):
    scenario(
        f"mismatch {key} {value}",
        f"[disturbances.mismatch] {key}",
        new=f"{DIST}[disturbances.mismatch]\n{key} = {value}\n",
    )
for value in ("-1.0", "1e9"):
    scenario(
        f"payload mass {value}", "[disturbances.payload] mass", new=f"{DIST}[disturbances.payload]\nmass = {value}\n"
    )
scenario(
    "payload frame claw",
    "[disturbances.payload] frame",
    new=f'{DIST}[disturbances.payload]\nmass = 1.0\nframe = "claw"\n',
)
SL = "\n[state_limits]\n"
for name, body, key in (
    ("q_a_lower above upper", "q_a_lower = [1, 0, 0, 0]\nq_a_upper = [0, 1, 1, 1]", "q_a_lower"),
    ("v_max 0", "v_max = 0.0", "v_max"),
    ("v_max 1e9", "v_max = 1e9", "v_max"),
    ("slack 1e300", "slack_linear = 1e300", "slack_linear"),
    ("q_a_lower size", "q_a_lower = [0.0, 0.0]", "q_a_lower"),
    ("enabled 1", "enabled = 1", "enabled"),
    ("v_a_max negative", "v_a_max = [1, 1, 1, -1]", "v_a_max"),
):
    scenario(
        f"state_limits {name}", f"[state_limits]{'' if key in ('q_a_lower',) else ' ' + key}", new=SL + body + "\n"
    )
CASES.append(
    ("scenario file", "scenario path is a folder", lambda tmp: ["run", str(tmp) + "/", "-q"], str(Path("/tmp")))
)
CASES.append(("scenario file", "no such .toml", lambda tmp: ["run", str(tmp / "missing.toml"), "-q"], "missing.toml"))
scenario(
    "robot file missing", "[robot] description", 'description = "alter_ego"', 'description = "robots/nothere.toml"'
)
scenario("robot unknown", "[robot] description", 'description = "alter_ego"', 'description = "r2d2"')
scenario("robot not a string", "[robot] description", 'description = "alter_ego"', "description = 3")

HUGE = "9" * 400  # TOML integers have no size limit
scenario("horizon of 400 digits", "[mpc] horizon", H, f"horizon = {HUGE}")
scenario("x of 400 digits", "[initial_state] x", "x = 0.0", f"x = {HUGE}")
scenario("W_u entry of 400 digits", "W_u", W_U, f"W_u = [1, 1, 1, 1, 1, {HUGE}]")

# --- joint maps and URDFs ----------------------------------------------------------------------
ELBOW = '"right_elbow_joint"'
robot("map unknown key", "wheel_count", rmap=lambda m: "wheel_count = 2\n" + m)
robot("map key in [locked] not a joint", "[locked]", rmap=lambda m: m + "\nwheel_count = 2\n")
robot("map without urdf", "robot.toml", rmap=lambda m: m.replace('urdf = "robot.urdf"', ""))
robot("map urdf missing", "robot.toml", rmap=lambda m: m.replace('"robot.urdf"', '"nothere.urdf"'))
robot("map without wheels", "robot.toml", rmap=lambda m: m.replace("[wheels]", "[wheelz]"))
robot("wheel is a fixed joint", "is fixed", rmap=lambda m: m.replace('"right_wheel_joint"', '"right_hand_joint"'))
robot("actuated fixed joint", "is fixed", rmap=lambda m: m.replace(ELBOW, '"right_hand_joint"'))
robot("actuated unknown joint", "unknown joint 'right_knee'", rmap=lambda m: m.replace(ELBOW, '"right_knee"'))
robot("actuated twice", "robot.toml", rmap=lambda m: m.replace(ELBOW, '"right_shoulder_pitch_joint"'))
robot(
    "actuated not a list",
    "'actuated'",
    rmap=lambda m: re.sub(r"actuated = \[[^\]]*\]", 'actuated = "right_elbow_joint"', m, flags=re.S),
)
robot("wheel in actuated", "robot.toml", rmap=lambda m: m.replace(ELBOW, '"left_wheel_joint"'))
robot("same wheel twice", "robot.toml", rmap=lambda m: m.replace('"left_wheel_joint"', '"right_wheel_joint"'))
robot("locked unknown joint", "unknown joint", rmap=lambda m: m.replace("neck_yaw_joint = 0.0", "tail_joint = 0.0"))
robot("locked not a number", "[locked]", rmap=lambda m: m.replace("neck_yaw_joint = 0.0", 'neck_yaw_joint = "x"'))
robot("locked 1e300", "[locked]", rmap=lambda m: m.replace("neck_yaw_joint = 0.0", "neck_yaw_joint = 1e300"))
for section, value in (
    ("torque_limits", "0"),
    ("torque_limits", "-1.0"),
    ("torque_limits", "inf"),
    ("velocity_limits", "0"),
):
    robot(
        f"{section} {value}",
        f"{section}.right_elbow_joint",
        rmap=lambda m, s=section, v=value: m + f"\n[{s}]\nright_elbow_joint = {v}\n",
    )
robot(
    "torque_limits of 400 digits",
    "torque_limits",
    rmap=lambda m: m + f"\n[torque_limits]\nright_elbow_joint = {HUGE}\n",
)
robot("locked of 400 digits", "[locked]", rmap=lambda m: m.replace("neck_yaw_joint = 0.0", f"neck_yaw_joint = {HUGE}"))
robot("torque_limits unknown joint", "torque_limits", rmap=lambda m: m + "\n[torque_limits]\nneck_yaw_joint = 1.0\n")
robot("velocity_limits unknown joint", "velocity_limits", rmap=lambda m: m + "\n[velocity_limits]\nknee = 1.0\n")
robot("velocity_limits not a table", "velocity_limits", rmap=lambda m: "velocity_limits = 3\n" + m)
robot("hand frame unknown", "[hands] right", rmap=lambda m: m.replace('right = "right_hand"', 'right = "right_claw"'))
robot("wheel_radius negative", "wheel_radius", rmap=lambda m: "wheel_radius = -0.1\n" + m)
robot("half_track 0", "half_track", rmap=lambda m: "half_track = 0\n" + m)
robot("map malformed", "robot.toml", rmap=lambda m: m + "\n[wheels\n")
robot(
    "locked and actuated",
    "[locked] right_elbow_joint",
    rmap=lambda m: (
        m + "\n[locked]\nright_elbow_joint = 0.5\n"
        if "[locked]" not in m
        else m.replace("[locked]", "[locked]\nright_elbow_joint = 0.5")
    ),
)
robot(
    "locked beyond its limit",
    "[locked] neck_yaw_joint",
    rmap=lambda m: m.replace("neck_yaw_joint = 0.0", "neck_yaw_joint = 2.0"),
)
robot("wheels of two radii", "radii differ", urdf=lambda u: u.replace('radius="0.13"', 'radius="0.12"', 1))
robot(
    "continuous arm joint",
    "continuous",
    urdf=lambda u: u.replace('name="right_elbow_joint" type="revolute"', 'name="right_elbow_joint" type="continuous"'),
)
robot(
    "prismatic wheel",
    "prismatic",
    urdf=lambda u: u.replace('name="right_wheel_joint" type="continuous"', 'name="right_wheel_joint" type="prismatic"'),
)
robot(
    "inverted limit",
    "joint 'right_elbow_joint'",
    urdf=lambda u: u.replace('lower="-0.2" upper="2.4"', 'lower="2.4" upper="-0.2"', 1),
)
robot("radius not a number", "radius", urdf=lambda u: u.replace('radius="0.13"', 'radius="big"', 1))
robot("limit not a number", "<limit", urdf=lambda u: u.replace('effort="1.1"', 'effort="lots"', 1))
robot("negative mass", "right_upper_arm", urdf=lambda u: u.replace('value="1.8"', 'value="-1.8"', 1))
robot("inertia not PSD", "inertia", urdf=lambda u: u.replace('ixx="0.7517"', 'ixx="-5"', 1))
robot("truncated URDF", "robot.urdf", urdf=lambda u: u[: len(u) // 2])
robot("URDF not XML", "robot.urdf", urdf=lambda u: "this is not xml at all")
robot(
    "joint to a missing link",
    "robot.urdf",
    urdf=lambda u: u.replace('<child link="right_forearm"/>', '<child link="nolink"/>', 1),
)
robot("wheel axis x", "right_wheel_joint", urdf=lambda u: u.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 2))
robot(
    "wheel off an arm",
    "hangs off",
    urdf=lambda u: u.replace(
        '<parent link="torso"/>\n    <child link="right_wheel"/>',
        '<parent link="right_forearm"/>\n    <child link="right_wheel"/>',
    ),
)
robot(
    "wheel without geometry",
    "wheel_radius",
    urdf=lambda u: u.replace('<cylinder radius="0.13" length="0.05"/>', "<box size='1 1 1'/>", 1),
)
robot("zero effort", "torque limit", urdf=lambda u: u.replace('effort="1.1"', 'effort="0"', 1))
robot(
    "wheels swapped",
    "negative body y",
    rmap=lambda m: (
        m.replace('right = "right_wheel_joint"', 'right = "TMP"')
        .replace('left = "left_wheel_joint"', 'left = "right_wheel_joint"')
        .replace('"TMP"', '"left_wheel_joint"')
    ),
)

ON_HEAD = (
    '<origin xyz="0.0 -0.248 0.0" rpy="-1.5707963267948966 0 0"/>\n    <parent link="torso"/>\n'
    '    <child link="right_wheel"/>',
    '<origin xyz="0.0 -0.248 -0.76" rpy="-1.5707963267948966 0 0"/>\n    <parent link="head"/>\n'
    '    <child link="right_wheel"/>',
)
robot(
    "wheel under a joint locked at a nonzero value",
    "right_wheel_joint",
    urdf=lambda u: _sub(u, *ON_HEAD),
    rmap=lambda m: m.replace("neck_yaw_joint = 0.0", "neck_yaw_joint = 0.5"),
)
WHEEL_ORIGIN = '<origin xyz="0.0 -0.248 0.0"'
robot("wheel radius 1e400", "wheel radius", urdf=lambda u: u.replace('radius="0.13"', 'radius="1e400"', 1))
robot("wheel_radius 100 m in the map", "wheel radius", rmap=lambda m: "wheel_radius = 100.0\n" + m)
robot("origin nan", "robot.urdf", urdf=lambda u: _sub(u, WHEEL_ORIGIN, '<origin xyz="nan -0.248 0.0"'))
robot("origin 1e400", "robot.urdf", urdf=lambda u: _sub(u, WHEEL_ORIGIN, '<origin xyz="1e400 -0.248 0.0"'))
robot("half track 1e300", "half track", urdf=lambda u: _sub(u, WHEEL_ORIGIN, '<origin xyz="0.0 -1e300 0.0"'))
robot("mass nan", "right_upper_arm", urdf=lambda u: u.replace('value="1.8"', 'value="nan"', 1))
CASES.append(
    (
        "joint map / URDF",
        "joint map not a text file",
        lambda tmp: (
            [
                "run",
                _file(tmp, _sub(NAV, 'description = "alter_ego"', 'description = "robot.toml"')),
                "-q",
            ]
            if (tmp / "robot.toml").write_bytes(b"\xff\xfe\x81") or True
            else []
        ),
        "robot.toml",
    )
)
FRAMES = "".join(
    f'<link name="sensor_{i}"/><joint name="sensor_{i}_joint" type="fixed"><parent link="torso"/>'
    f'<child link="sensor_{i}"/></joint>'
    for i in range(300)
)
robot(
    "long frame list summarized",
    "did you mean: sensor_17",
    urdf=lambda u: u.replace("</robot>", FRAMES + "</robot>"),
    rmap=lambda m: m.replace('right = "right_hand"', 'right = "sensor_17x"'),
)

# --- command-line options ----------------------------------------------------------------------
RUN = ("run", "navigation-sine", "-q", "--out", "{tmp}/o")
cli("--solver gurobi", "--solver", *RUN, "--solver", "gurobi")
for value in ("-0.01", "0", "nan", "x"):  # the sensor's velocity noise: a standard deviation > 0
    cli(f"--velocity-noise {value}", "--velocity-noise", *RUN, "--velocity-noise", value)
cli("--solver empty", "--solver", *RUN, "--solver", "")
cli("--push nosuchbody", "--push", *RUN, "--push", "1:5:0.1:nosuchbody")
cli("--formulation sparse --solver daqp", "--formulation --solver", *RUN, "--formulation", "sparse", "--solver", "daqp")
for value in ("0", "-5", "100000", "2000", "abc", "1e3"):
    cli(f"--horizon {value}", "--horizon", *RUN, "--horizon", value)
for value in ("0", "-1", "inf", "nan", "1e9", "1e308", "2", "abc"):
    cli(f"--duration {value}", "--duration", *RUN, "--duration", value)
cli("--duration below δ", "--duration", *RUN, "--duration", "0.001", "--transient", "0")
for value in ("-1", "inf", "20", "x"):
    cli(f"--transient {value}", "--transient", *RUN, "--transient", value)
for value in ("0", "10", "-1", "1.5"):
    cli(f"--max-steps {value}", "--max-steps", *RUN, "--max-steps", value)
cli("--plant bullet", "--plant", *RUN, "--plant", "bullet")
cli("--formulation dense", "--formulation", *RUN, "--formulation", "dense")
for value in (
    "abc",
    "1:2",
    "-1:5:0.1",
    "1:0:0.1",
    "1:5:0",
    "1:1e300:0.1",
    "1:5:0.1:torso:up",
    "1:5,5:0.1:torso:left",
    "20:5:0.1",
    "1:nan:0.1",
    "1:5:0.1:a:b:c",
):
    cli(f"--push {value}", "--push", *RUN, "--push", value)
for value in ("abc", "-1", "1e9", "1:claw", "nan"):
    cli(f"--payload {value}", "--payload", *RUN, "--payload", value)
for option, value in (
    ("--mass-scale", "0"),
    ("--mass-scale", "inf"),
    ("--inertia-scale", "-1"),
    ("--wheel-radius-scale", "1e9"),
    ("--mass-scale", "x"),
):
    cli(f"{option} {value}", option, *RUN, option, value)
for value in ("1,2", "5,0,0", "a,b,c", "nan,0,0"):
    cli(f"--com-offset {value}", "--com-offset", *RUN, "--com-offset", value)
for value in ("1", "1,2,3", "a,b", "-1,0", "0,1e3", "1,0.5,0.1,-0.05", "nan,0", "1,0.5,0.1,0.05,1"):
    cli(f"--joint-friction {value}", "--joint-friction", *RUN, "--joint-friction", value)
for value in ("-1", "abc", "1e9", "1,2/3"):
    cli(f"--noise {value}", "--noise", *RUN, "--noise", value)
for value in ("-1", "1.5", "100000", "600"):
    cli(f"--delay {value}", "--delay", *RUN, "--delay", value)
for value in ("-1", "x", str(2**64)):
    cli(f"--seed {value}", "--seed", *RUN, "--seed", value)
for value in ("-1", "1.5", "x", "26", "100000"):  # beyond the horizon N = 25 of navigation-sine
    cli(f"--latency {value}", "--latency", *RUN, "--latency", value)
cli("--latency beyond --horizon", "--latency", *RUN, "--horizon", "10", "--latency", "12")
for option in ("--seed", "--delay", "--horizon", "--max-steps"):
    cli(f"{option} of 400 digits", option, *RUN, option, HUGE)
cli("unknown option", "--colour", *RUN, "--colour", "red")
cli("run ''", "empty scenario name", "run", "")
cli("run without scenario", "SCENARIO", "run")
cli("unknown command", "walk", "walk")
cli("unknown scenario", "no-such-scenario", "run", "no-such-scenario", "-q")
STUDY = ("study", "push", "navigation-sine", "--out", "{tmp}/o")
for option, value in (
    ("--tolerance", "1e-300"),
    ("--tolerance", "0"),
    ("--tolerance", "nan"),
    ("--at", "-1"),
    ("--at", "1e9"),
    ("--directions", "up"),
    ("--body", "nosuch"),
    ("--duration-s", "0"),
    ("--settle-s", "inf"),
    ("--plant", "bullet"),
):
    cli(f"study push {option} {value}", option, *STUDY, option, value)
cli("study horizon --horizons too long", "--horizons", "study", "horizon", "navigation-sine", "--horizons", "5,100000")
cli("campaign --workers 0", "--workers", "campaign", str(SCENARIO_DIR / "helix.toml"), "--workers", "0")
cli("campaign --runs 0", "--runs", "campaign", str(SCENARIO_DIR / "helix.toml"), "--runs", "0")
cli("campaign missing file", "nothere.toml", "campaign", "{tmp}/nothere.toml", "-q", "--out", "{tmp}/o")

MS_ = "mass_scale = { uniform = [0.9, 1.1] }"
# --- campaign files ----------------------------------------------------------------------------
for value in ("0", "1.5", "1e9", '"many"'):
    campaign(f"runs {value}", "runs", "runs = 2", f"runs = {value}")
campaign("seed -1", "seed", "seed = 1", "seed = -1")
campaign("runs of 400 digits", "runs", "runs = 2", f"runs = {HUGE}")
campaign("mass_scale of 400 digits", "mass_scale", MS_, f"mass_scale = {{ uniform = [1, {HUGE}] }}")
for value in ("inf", "-1.0", "1e9"):
    campaign(f"duration {value}", "duration", "duration = 6.0", f"duration = {value}")
campaign("transient beyond duration", "transient", "transient = 2.0", "transient = 7.0")
campaign("duration below the scenario transient", "duration", "duration = 6.0\ntransient = 2.0", "duration = 4.5")
campaign("scenarios empty", "scenarios", 'scenarios = ["navigation-sine"]', "scenarios = []")
campaign("scenario unknown", "scenarios", 'scenarios = ["navigation-sine"]', 'scenarios = ["nosuch"]')
campaign("scenario missing", "scenario", 'scenarios = ["navigation-sine"]', "")
campaign("plant x", "plant", "runs = 2", 'runs = 2\nplant = "x"')
MS = "mass_scale = { uniform = [0.9, 1.1] }"
for value in (
    "{ uniform = [1.2, 0.8] }",
    "{ uniform = [0.0, 1.0] }",
    "1e9",
    "{ uniform = [0.9, 1.1], normal = 0.1 }",
    "{ normal = -1 }",
    "{ choice = [] }",
    "{ lognormal = 1 }",
):
    campaign(f"mass_scale {value}", "mass_scale", MS, f"mass_scale = {value}")
campaign("com_offset of 2", "com_offset", MS, f"{MS}\ncom_offset = [0.0, 0.0]")
for key, value in (
    ("wheel_damping", "{ uniform = [-1.0, 2.0] }"),
    ("wheel_damping", "1e3"),
    ("wheel_friction", "{ choice = [0.5, -0.5] }"),
    ("arm_friction_share", "-0.1"),
    ("arm_friction_share", "0.1\narm_damping = 0.2"),
):
    campaign(f"{key} {value}", "arm_friction_share" if "arm_damping" in value else key, MS, f"{MS}\n{key} = {value}")
campaign("[estimator] friction 1", "[estimator] friction", new="\n[estimator]\nfriction = 1\n")
campaign("[estimator] unknown key", "[estimator] colour", new="\n[estimator]\ncolour = 1\n")
campaign("[estimator] velocity_noise -1", "[estimator] velocity_noise", new="\n[estimator]\nvelocity_noise = -1\n")
campaign("com_offset 5", "com_offset", MS, f"{MS}\ncom_offset = 5.0")
campaign("payload mass -1", "[payload] mass", "mass = 0.1", "mass = -1.0")
campaign("payload frame claw", "[payload] frame", 'frame = "right"', 'frame = "claw"')
DELAY = "delay_steps = { choice = [0, 1] }"
for value in ("{ uniform = [0, 2] }", "1.5", "{ choice = [0, 0.5] }", "{ normal = 1.0 }", "-1", "1e9"):
    campaign(f"delay_steps {value}", "delay_steps", DELAY, f"delay_steps = {value}")
campaign("noise -1", "[sensing] noise", "noise = 1.0", "noise = -1.0")
for value in ("1", '"yes"', "[true]"):
    campaign(f"latency_known {value}", "[sensing] latency_known", "noise = 1.0", f"noise = 1.0\nlatency_known={value}")
campaign("push count -1", "[push] count", "[push]", "[push]\ncount = -1")
campaign("push after the end", "[push] time", "time = { uniform = [1.0, 4.0] }", "time = { uniform = [1.0, 20.0] }")
campaign("push body nosuch", "[push] body", 'body = "torso"', 'body = "nosuch"')
campaign("push direction up", "[push] direction", 'direction = "random"', 'direction = "up"')
campaign("push impulse 1e9", "[push] impulse", "impulse = { uniform = [0.0, 2.0] }", "impulse = 1e9")
campaign("unknown key", "colour", "runs = 2", "runs = 2\ncolour = 1")
campaign("unknown section key", "[sensing] volume", "noise = 1.0", "noise = 1.0\nvolume = 2")
campaign("malformed TOML", "malformed TOML", text=CAMPAIGN + "\n[push\n")
campaign("max_tracking_error 0", "max_tracking_error", "runs = 2", "runs = 2\nmax_tracking_error = 0.0")

# found from outside (2026-12-25): refused before any work, not after it
scenario(
    "estimator variance 1e300",
    "[estimator] friction_process_noise",
    "",
    "\n[estimator]\nfriction_process_noise = 1e300\n",
)
scenario(
    "adaptation variance 1e300",
    "[estimator.adaptation] process_noise",
    "",
    "\n[estimator.adaptation]\nprocess_noise = 1e300\n",
)
scenario("velocity_noise 1e300", "[estimator] velocity_noise", "", "\n[estimator]\nvelocity_noise = 1e300\n")
scenario("payload on the world frame", "payload", "", '\n[disturbances.payload]\nmass = 1.0\nframe = "universe"\n')
scenario(
    "task on the world frame",
    "[task] frame",
    'type = "navigation"\nd = 0.2',
    'type = "hand_position"\nframe = "universe"',
)
CAMPAIGN_FILE = str(Path(__file__).parents[1] / "campaigns" / "offset-free-full.toml")
cli("campaign --out under a file", "--out", "campaign", CAMPAIGN_FILE, "-q", "--out", __file__ + "/x", "--workers", "1")
cli("bench --json under a file", "--json", "bench", "--steps", "5", "--json", __file__ + "/rows.json")
cli("report --results-md under a file", "--results-md", "report", "--scenario", "navigation-sine", "--duration", "0.2",
    "--no-ablation", "--out", "{tmp}/r", "--results-md", __file__ + "/r.md")  # fmt: skip
campaign("name with a path", "name", 'name = "fuzz"', 'name = "../../x"')
campaign("name empty", "name", 'name = "fuzz"', 'name = ""')
scenario(
    "setpoint without target",
    "[reference] target",
    text=re.sub(r"\[reference\].*?(?=\n\[mpc\])", '[reference]\ntype = "setpoint"\n', NAV, flags=re.S),
)
scenario(
    "sine keys left under a setpoint", "[reference] amplitude: unknown key", 'type = "sine"', 'type = "setpoint"\n#'
)
scenario("misspelt reference key", "[reference] amplitud: unknown key", "amplitude = 0.2", "amplitud = 0.2")
scenario("payload heavier than the robot", "kg is more than the robot's own 21.3 kg", "",
         '\n[disturbances.payload]\nmass = 300.0\nframe = "right"\n')  # fmt: skip
cli("--payload heavier than the robot", "--payload", "run", "navigation-sine", "--payload", "300", "-q")
scenario("push force with a sign", 'direction = "backward"', "", "\n[[disturbances.push]]\ntime = 2.0\nforce = -50.0\n")
HAND = (SCENARIO_DIR / "hand-posture.toml").read_text()
scenario("hand frame unknown", "frame 'lefty'; valid: right, left, ", text=_sub(HAND, '"right"', '"lefty"'))
OUT_OF_REACH = "[reference]: the target is out of reach at t = 0.00 s: a height of 950.000 m"
scenario("hand target in mm", OUT_OF_REACH, text=_sub(HAND, "0.95]", "950.0]"))
scenario("sine at 1e4 m/s", "[reference] speed", "speed = 0.3 ", "speed = 1e4 ")
scenario("sine of a tiny wavelength", "[reference] wavelength", "wavelength = 1.0 ", "wavelength = 1e-9 ")
cli("campaign --cluster not an address", "--cluster", "campaign", CAMPAIGN_FILE, "-q", "--cluster", "not an address",
    "--out", "{tmp}/c")  # fmt: skip
cli("bench --formulation empty", "--formulation", "bench", "--steps", "5", "--formulation", "")
cli(
    "bench sparse with a dense solver",
    "--solver",
    "bench",
    "--steps",
    "5",
    "--solver",
    "quadprog",
    "--formulation",
    "sparse",
)


@pytest.mark.parametrize("kind,name,args,expected", CASES, ids=[f"{k}: {n}" for k, n, _, _ in CASES])
def test_bad_input_is_one_clear_line(tmp_path: Path, kind: str, name: str, args: Args, expected: str):
    argv = args(tmp_path)
    start = time.perf_counter()
    result = CliRunner().invoke(main, argv)
    elapsed = time.perf_counter() - start
    err = result.stderr
    lines = [line for line in err.splitlines() if line.strip()]
    assert result.exit_code == 2, f"exit {result.exit_code}: {err or result.output} {result.exception!r}"
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in err and "Traceback" not in result.stdout
    assert len(lines) == 1 and lines[0].startswith("wipmpc: error:"), err
    assert expected in lines[0], lines[0]
    assert not result.stdout.strip(), result.stdout
    assert elapsed < SECONDS, f"{elapsed:.1f} s"
    assert len(lines[0]) < 600, f"{len(lines[0])} characters"  # long name lists are summarized


def test_the_suite_covers_the_four_kinds():
    counts = Counter(kind for kind, *_ in CASES)
    print(dict(counts), "total", len(CASES))
    assert len(CASES) >= 150 and len(counts) == 4 and min(counts.values()) >= 20


def test_errors_cross_a_process_pool_whole():
    """A worker's ConfigError / UnknownNameError reaches the parent with its message (no remote traceback)."""
    import pickle

    from wipmpc.errors import ConfigError, UnknownNameError

    for error in (ConfigError("s.toml: [mpc] horizon", "too long"), UnknownNameError("frame", "x", ["a"], "w")):
        again = pickle.loads(pickle.dumps(error))
        assert type(again) is type(error) and str(again) == str(error)


URDFDOM = [
    ("joint to a missing link", lambda u: u.replace('<child link="right_forearm"/>', '<child link="nolink"/>', 1)),
    ("two root links", lambda u: u.replace("</robot>", '<link name="floating_extra"/></robot>')),
]


@pytest.mark.parametrize("name,edit", URDFDOM, ids=[n for n, _ in URDFDOM])
def test_urdfdom_output_is_folded_into_the_one_line(tmp_path: Path, name: str, edit):
    """In a real process: urdfdom's own C++ lines on fd 2 must not come before ours."""
    (tmp_path / "robot.urdf").write_text(edit(URDF))
    (tmp_path / "robot.toml").write_text(MAP)
    scen = _file(tmp_path, _sub(NAV, 'description = "alter_ego"', 'description = "robot.toml"'))
    proc = subprocess.run(
        [sys.executable, "-m", "wipmpc", "run", scen, "-q", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("wipmpc: error:") and "robot.urdf" in lines[0] and "Traceback" not in proc.stderr
