"""The library run API: overrides, the criterion and the verdicts, strict JSON, partial results."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wipmpc.chatter import alternating_share
from wipmpc.criterion import Criterion, default_criterion, judge
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.metrics import joint_limit_summary, violated_limits
from wipmpc.run import apply_overrides, prepare_out, run_scenario
from wipmpc.scenarios.schema import load_scenario, scenario_from_dict
from wipmpc.summary import jsonable


def test_default_criteria_follow_task_and_reference() -> None:
    assert default_criterion("navigation", "sine") == Criterion("rms", 0.015)
    assert default_criterion("hand_position", "helix") == Criterion("rms", 0.025)
    assert default_criterion("hand_position", "setpoint") == Criterion("final", 0.005)
    assert default_criterion("head_position", "circle") == Criterion("rms", 0.025)
    assert load_scenario("arm-limit").acceptance() == Criterion("limits", 0.01)
    assert load_scenario("navigation-setpoint").acceptance().kind == "final"


def test_judge_requires_the_bound_and_the_limits() -> None:
    rms = Criterion("rms", 0.015)
    assert judge(rms, 0.014, 1.0, 0.0, 0, []).met
    assert not judge(rms, 0.016, 0.0, 0.0, 0, []).met
    assert not judge(rms, math.nan, 0.0, 0.0, 0, []).met  # nothing measured is not success
    assert judge(rms, math.nan, 0.0, 0.0, 0, []).value is None
    assert not judge(rms, 0.001, 0.0, 0.0, 3, []).met
    assert not judge(rms, 0.001, 0.0, 0.0, 0, ["right_elbow_joint"]).met
    # a task met and a limit passed say both (not "rms not met")
    why = judge(rms, 0.012, 0.0, 0.0, 0, ["el 0.02 rad past its position limit"]).why
    assert why == "rms 0.012 m within 0.015 m, but joints beyond their limits: el 0.02 rad past its position limit"


def _limits_log():
    """Two arm joints over two samples: a 0.03 rad past its upper limit, b at 2.5 rad/s against 2."""
    from types import SimpleNamespace

    q = np.zeros((2, 6))
    q[1, 4] = 1.03
    nu = np.zeros((2, 5))
    nu[1, 4] = -2.5
    return SimpleNamespace(q=q, nu=nu)


def test_a_verdict_names_what_each_joint_passed() -> None:
    joints = joint_limit_summary(_limits_log(), ["a", "b"], np.array([-1.0, -1.0]), np.array([1.0, 1.0]),
                                 np.array([2.0, 2.0]), enforced=True)  # fmt: skip
    assert violated_limits(joints) == [
        "a 0.03 rad past its position limit",
        "b 0.5 rad/s past its speed limit (tolerance 0.01 rad, 0.05 rad/s)",
    ]
    assert judge(Criterion("final", 0.005), 1.0, 0.004, 0.0, 0, []).met
    assert judge(Criterion("limits", 0.01), 0.5, 0.5, 0.009, 0, []).met
    assert not judge(Criterion("limits", 0.01), 0.0, 0.0, 0.02, 0, []).met


def test_criterion_section_is_validated(tmp_path: Path) -> None:
    import tomllib

    raw = tomllib.loads(Path(load_scenario("helix").source).read_text())
    raw["criterion"] = {"kind": "final", "bound": 0.01}
    assert scenario_from_dict(raw, tmp_path / "x.toml").acceptance() == Criterion("final", 0.01)
    for bad in ({"kind": "best"}, {"kind": "rms", "bound": -1.0}, {"kind": "rms", "limit": 1.0}):
        raw["criterion"] = bad
        with pytest.raises(ConfigError, match=r"\[criterion\]"):
            scenario_from_dict(raw, tmp_path / "x.toml")


def test_alternating_share_counts_sign_changes_of_large_steps() -> None:
    t = np.arange(100)
    steady = np.column_stack([np.sin(0.05 * t), np.cos(0.05 * t)])
    assert alternating_share(steady) == 0.0
    chatter = steady.copy()
    chatter[::2, 0] += 0.5  # ±0.5 N·m every other step on the right wheel
    assert alternating_share(chatter) > 0.95
    small = steady.copy()
    small[::2, 1] += 0.1  # changes below the 0.2 N·m threshold do not count
    assert alternating_share(small) == 0.0
    assert alternating_share(steady[:2]) == 0.0


def test_jsonable_writes_nan_as_null() -> None:
    out = jsonable({"a": math.nan, "b": [1.0, math.inf], "c": np.float64(2.0), "d": np.array([np.nan, 1])})
    assert out == {"a": None, "b": [1.0, None], "c": 2.0, "d": [None, 1.0]}
    json.dumps(out, allow_nan=False)


def test_overrides_apply_and_unknown_ones_are_named() -> None:
    base = load_scenario("navigation-sine")
    s = apply_overrides(base, horizon=30, duration=2.0, mass_scale=1.1, solver=None)
    assert s.mpc.horizon == 30 and s.simulation.duration == 2.0
    assert s.disturbances.perturbation.mass_scale == 1.1 and s.mpc.solver == base.mpc.solver
    assert apply_overrides(base, formulation="sparse").mpc.solver == "piqp"  # daqp is dense-only
    with pytest.raises(UnknownNameError, match="horizn"):
        apply_overrides(base, horizn=3)


def test_noise_override_takes_a_scale_as_on_the_command_line() -> None:
    """``noise=1.0`` from Python is ``--noise 1``; a bad scale is a ConfigError naming the option."""
    base = load_scenario("navigation-sine")
    noise = apply_overrides(base, noise=2.0).disturbances.noise
    q_std, nu_std = noise.std(4)
    default_q, default_nu = apply_overrides(base, noise=1.0).disturbances.noise.std(4)
    np.testing.assert_allclose(q_std, 2 * default_q)
    np.testing.assert_allclose(nu_std, 2 * default_nu)
    assert np.all(default_nu > 0)
    for bad in (-1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="--noise"):
            apply_overrides(base, noise=bad)


def test_a_run_that_ends_before_the_transient_is_off_track(tmp_path: Path) -> None:
    run = run_scenario("navigation-sine", duration=1.0, out=tmp_path / "r", plots=False)
    s = run.summary
    assert s.status == "off-track" and s.exit_status == 3
    assert not s.criterion.met and s.criterion.value is None
    text = (tmp_path / "r" / "summary.json").read_text()
    data = json.loads(text)  # strict JSON: NaN would be rejected by JSON.parse
    assert "NaN" not in text and data["tracking_error_m"]["rms_after_transient"] is None
    assert data["criterion"] == {"kind": "rms", "bound": 0.015, "value": None, "met": False, "why": s.criterion.why}
    assert data["status"] == "off-track" and data["fell"] is False
    assert set(data) >= {"scenario", "status", "message", "plant", "tracking_error_m", "torque_nm", "mpc_ms"}


def test_a_fall_keeps_what_was_computed(tmp_path: Path) -> None:
    run = run_scenario("helix", stability_constraint=False, duration=3.0, out=tmp_path / "f", plots=False)
    assert run.status == "fell" and run.summary.exit_status == 4
    npz = np.load(tmp_path / "f" / "timeseries.npz")
    assert npz["t"].size == run.log.t.size > 5
    json.loads((tmp_path / "f" / "summary.json").read_text())


def test_an_unwritable_out_fails_before_the_run(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="cannot write"):
        prepare_out(blocker / "sub", "--out")
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="out"):
        run_scenario("navigation-sine", out=blocker / "sub")
    assert time.perf_counter() - start < 10.0  # nothing simulated (a full run is ~2 s, loading ~1 s)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_run_and_keeps_its_results(tmp_path: Path, sig: int, code: int) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wipmpc", "run", "navigation-sine", "--duration", "60", "--no-plots", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)  # the folder is made (and checked writable) just before the closed loop
    time.sleep(2.0)  # some steps in
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    data = json.loads((out / "summary.json").read_text())
    assert data["status"] == "interrupted" and signal.Signals(sig).name in data["message"]
    steps = np.load(out / "timeseries.npz")["t"].size
    assert 10 < steps < 3000 and data["steps"] == steps
    assert "Traceback" not in stderr


def test_a_hand_target_out_of_reach_is_off_track_and_balanced(tmp_path: Path) -> None:
    """arm-limit's shelf is beyond reach: judged by the final error, the run is off-track, exit 3."""
    from click.testing import CliRunner

    from wipmpc.cli.main import main

    out = tmp_path / "reach"
    args = ["run", "arm-limit", "--criterion", "final:0.005", "--duration", "6", "--transient", "3"]
    res = CliRunner().invoke(main, [*args, "--no-plots", "-q", "--out", str(out)])
    assert res.exit_code == 3, res.output
    data = json.loads((out / "summary.json").read_text())
    assert data["status"] == "off-track" and not data["fell"]
    assert data["criterion"]["kind"] == "final" and data["criterion"]["value"] > 0.03  # the shelf is ~6 cm away
    assert data["sim_time_s"] == pytest.approx(6.0)


def test_an_arm_task_that_misses_its_criterion_reports_the_static_load_of_its_path() -> None:
    """hand-circle with links × 1.3 (off-track): the summary carries ℓ of its path on the plant, > 1 (no
    posture holds the bottom of the circle within the torque limits: the run could not have met its
    criterion), and the terminal says so; a run that meets its criterion carries none."""
    from wipmpc.cli.run import format_summary
    from wipmpc.experiments.feasibility import path_load
    from wipmpc.plants.reduced import ReducedModelPlant

    stops = ReducedModelPlant.joint_stops  # the run's plant: its limits carry no load
    run = run_scenario("hand-circle", duration=2.5, transient=0.5, mass_scale=1.3, inertia_scale=1.3)  # past the bottom
    s = run.summary
    assert s.status == "off-track"
    assert s.static_load == pytest.approx(path_load(run.problem, stops=stops).load, rel=1e-12) and s.static_load > 1.0
    assert s.to_dict()["static_load"] == s.static_load
    assert f"ℓ = {s.static_load:.2f}: no posture holds its worst point" in format_summary(s)
    from wipmpc.experiments.feasibility import way_load

    assert s.way_load == pytest.approx(way_load(run.problem, stops=stops).load, rel=1e-12)
    assert s.to_dict()["way_load"] == s.way_load
    assert f"ℓ_way = {s.way_load:.2f}" in format_summary(s)
    ok = run_scenario("helix", duration=6.0, transient=5.0).summary
    assert ok.status == "ok" and ok.static_load is None and "ℓ =" not in format_summary(ok)
    assert ok.way_load is None and "ℓ_way" not in format_summary(ok)


def test_the_controller_on_the_plants_model_removes_the_mismatch_it_was_given() -> None:
    """[mpc] controller_model = "plant" (an oracle): the CoM offset and the masses are in the model.

    Without the estimator a 4-cm CoM offset and masses × 1.2 take navigation-sine far off its path
    (the description's model: 0.23 m); the same run with the plant's own model tracks as the
    nominal robot does (1.6 mm): the model it is given is the plant's.
    """
    kw = dict(plots=False, estimator=False, duration=7.0)
    mismatch = dict(com_offset=(0.04, 0.0, 0.0), mass_scale=1.2)
    nominal = run_scenario("navigation-sine", **kw).summary
    blind = run_scenario("navigation-sine", **kw, **mismatch).summary
    oracle = run_scenario("navigation-sine", controller_model="plant", **kw, **mismatch)
    rms = oracle.summary.tracking_error_m.rms_after_transient
    assert blind.tracking_error_m.rms_after_transient > 0.05 and blind.status == "off-track"
    assert oracle.summary.status == "ok" and rms <= nominal.tracking_error_m.rms_after_transient + 1e-3
    assert oracle.summary.disturbances["model"]["controller_model"] == "plant"
    assert blind.disturbances["model"]["controller_model"] == "nominal"
    problem = oracle.problem
    total = sum(i.mass for i in problem.model_robot.model.inertias)
    assert total == pytest.approx(1.2 * sum(i.mass for i in problem.robot.model.inertias))


def test_a_bad_controller_model_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"controller_model.*nominal, plant"):
        run_scenario("navigation-sine", controller_model="exact", plots=False)
    path = tmp_path / "s.toml"
    text = (Path(__file__).parents[1] / "wipmpc/scenarios/data/navigation-sine.toml").read_text()
    path.write_text(text.replace("[mpc]", '[mpc]\ncontroller_model = "exact"', 1))
    with pytest.raises(ConfigError, match="controller_model"):
        load_scenario(str(path))


@pytest.mark.parametrize(
    "override, key",
    [({"horizon": 0}, "horizon"), ({"horizon": 2.5}, "horizon"), ({"horizon": "25"}, "horizon"),
     ({"dt": -1.0}, "dt"), ({"duration": -1.0}, "duration"), ({"transient": math.nan}, "transient"),
     ({"seed": 1.5}, "seed"), ({"estimator": "no"}, "estimator"), ({"com_offset": "1,2,3"}, "com-offset"),
     ({"com_offset": (0.01, 0.0)}, "com-offset")],
    ids=str,
)  # fmt: skip
def test_bad_overrides_from_code_are_refused_before_the_run(override, key) -> None:
    """run_scenario's keyword overrides get the file's checks (an IndexError at the first step, or a
    negative δ blamed on stage_dt, before)."""
    with pytest.raises(ConfigError, match=key):
        run_scenario("navigation-sine", **override)


HAND_LINE = """
name = "hand-line-up"
[robot]
description = "alter_ego"
[task]
type = "hand_position"
frame = "right"
[reference]
type = "line"
start = [0.3, -0.189, {z0}]
velocity = [0.0, 0.0, {vz}]
[simulation]
duration = {duration}
"""


def test_a_path_that_climbs_past_the_arm_says_when_it_leaves_the_reach(tmp_path: Path) -> None:
    """A hand line rising past the 1.13 m the right hand reaches at rest: within 0.1 m beyond, the run
    goes on and its verdict says at which time and point the path left the reach; beyond that the
    file is refused before the run with that time and the reachable heights. A 3-s file without
    transient takes half the run as its transient."""
    from wipmpc.cli.run import format_summary
    from wipmpc.experiments.feasibility import reach_heights

    path = tmp_path / "line.toml"
    path.write_text(HAND_LINE.format(z0=1.08, vz=0.04, duration=3.0))  # 1.08 -> 1.20 m
    run = run_scenario(path, plots=False)
    assert run.scenario.simulation.transient == 1.5
    s = run.summary
    assert s.status == "off-track" and s.static_load is None
    low, high = reach_heights(run.problem.robot, run.problem.task)
    assert 1.1 < high < 1.16 and low < 0.5
    reach = s.out_of_reach
    assert reach is not None and reach["target_m"][2] > high
    assert reach["t_s"] == pytest.approx((reach["target_m"][2] - 1.08) / 0.04, abs=1e-9)  # the sampled time's
    assert (high - 1.08) / 0.04 < reach["t_s"] < (high - 1.08) / 0.04 + 0.5  # the first sample past the reach
    assert f"the path leaves the arm's reach at t = {reach['t_s']:.2f} s" in format_summary(s)
    path.write_text(HAND_LINE.format(z0=1.0, vz=0.1, duration=4.0))  # 1.0 -> 1.4 m
    with pytest.raises(ConfigError) as info:
        run_scenario(path, plots=False)
    t_out = (high + 0.1 - 1.0) / 0.1
    message = str(info.value)
    assert message.startswith(f"{path}: [reference]: the target is out of reach at t = ")
    assert float(message.split("t = ")[1].split(" s")[0]) == pytest.approx(t_out, abs=0.03)
    assert f"reaches {low:.3f}-{high:.3f} m at rest" in message


def test_pushes_given_as_command_line_texts():
    run = run_scenario("navigation-sine", duration=2.0, transient=1.0, pushes=["1:30:0.1:body:left"], plots=False)
    (push,) = run.scenario.disturbances.pushes
    assert (push.time_s, push.force_n, push.duration_s, push.body, push.direction) == (1.0, 30.0, 0.1, "body", "left")
    with pytest.raises(ConfigError, match="each push is a Push or a text"):
        run_scenario("navigation-sine", duration=2.0, transient=1.0, pushes=[3.0], plots=False)
    with pytest.raises(ConfigError, match="--push 1:30"):
        run_scenario("navigation-sine", duration=2.0, transient=1.0, pushes=["1:30"], plots=False)
