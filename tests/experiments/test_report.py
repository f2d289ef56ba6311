"""The report, the horizon study and the joint-limit figure, on short runs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from _synthetic_log import make_synthetic_log
from click.testing import CliRunner

from wipmpc.cli.main import main
from wipmpc.errors import ConfigError
from wipmpc.experiments.horizon import (
    DEFAULT_PITCH_WEIGHT,
    HorizonRun,
    HorizonStudy,
    conclusion,
    markdown_table,
    parse_horizons,
    run_horizon_study,
    study_from_json,
    study_to_json,
    table_rows,
    write_horizon_study,
)
from wipmpc.experiments.report import run_report, short_actuator
from wipmpc.viz import joints

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_short_actuator_names() -> None:
    assert short_actuator("right_shoulder_pitch_joint") == "R shoulder"
    assert short_actuator("left_wheel_joint") == "L wheel"


def test_report_writes_markdown_html_and_json(tmp_path: Path) -> None:
    out = tmp_path / "report"
    results = tmp_path / "docs" / "RESULTS.md"
    write_horizon_study(fake_study(fall_below=None), tmp_path / "study")
    entries = run_report(
        out,
        duration_s=0.3,
        scenarios=["navigation-sine"],
        results_md=results,
        horizon_studies=[tmp_path / "study" / "horizon.json"],
    )
    assert [e.folder for e in entries] == ["navigation-sine", "navigation-sine-no-stability"]
    md = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    data = json.loads((out / "report.json").read_text())
    for text in (md, page):
        assert "navigation-sine" in text and "RMS after transient" in text and "at limit" in text
        assert "wipmpc report --out" in text
    for file in ("tracking_torques.png", "strobe.png", "pitch.png", "joints.png"):
        assert (out / "navigation-sine" / file).read_bytes()[:8] == PNG_SIGNATURE
        assert f"navigation-sine/{file}" in md
    assert page.count("data:image/png;base64,") >= 4  # figures embedded: the page stands alone
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert [r["folder"] for r in data["runs"]] == ["navigation-sine", "navigation-sine-no-stability"]
    assert "joint_limits" in data["runs"][0]["summary"]
    table = results.read_text()
    assert "wipmpc report" in table and "| navigation-sine |" in table and "![" not in table
    assert "`wipmpc study horizon navigation-sine --horizons 5,10,25,50 --pitch-weight 0`" in table  # provenance
    for text in (md, page, table):
        assert "Horizon study" in text and "fell at every horizon tested" in text
    assert (out / "horizon-navigation-sine.png").read_bytes()[:8] == PNG_SIGNATURE


def test_report_command_line(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["report", "--help"])
    assert res.exit_code == 0 and "--duration" in res.output and "--results-md" in res.output
    res = CliRunner().invoke(main, ["report", "--out", str(tmp_path), "--duration", "-1"])
    assert res.exit_code == 2 and "--duration" in res.output


def fake_study(fall_below: int | None, pitch_fall_below: int | None = None) -> HorizonStudy:
    """IS-MPC always balanced; no (13) falls below ``fall_below`` (always if None); with
    ``pitch_fall_below`` a pitch-regulated column (W_pitch = 2) that falls below it."""
    horizons = (5, 10, 25, 50)
    runs = []
    variants = [(True, 0.0, 0), (False, 0.0, fall_below)]
    if pitch_fall_below is not None:
        variants.append((False, 2.0, pitch_fall_below))
    for n in horizons:
        for stable, w, below in variants:
            falls = not stable and (below is None or n < below)
            status, survived = ("fell", 0.5) if falls else ("ok", 10.0)
            runs.append(HorizonRun(n, stable, status, "", survived, 0.01, 0.02, 0.01, 1, 2, 0, pitch_weight=w))
    return HorizonStudy(
        "navigation-sine", 10.0, 5.0, 0.02, horizons, tuple(runs), pitch_weight=2.0 if pitch_fall_below else 0.0
    )


def test_horizon_study_conclusion() -> None:
    study = fake_study(fall_below=25)
    assert study.balanced_from(False) == 25 and study.balanced_from(True) == 5
    assert study.tracks_from(True) == 5 and study.tracks_from(False) == 25
    assert "stops falling at N = 25" in conclusion(study)
    never = fake_study(fall_below=None)
    assert never.balanced_from(False) is None
    assert "fell at every horizon tested" in conclusion(never)
    runaway = dataclasses.replace(
        study, runs=tuple(dataclasses.replace(r, rms_error_m=30.0) if r.horizon < 25 else r for r in study.runs)
    )
    assert runaway.balanced_from(True) == 5 and runaway.tracks_from(True) == 25
    assert "tracks the task from N = 25" in conclusion(runaway)
    assert "balanced, **task lost**" in markdown_table(runaway)
    table = markdown_table(study)
    assert table.count("\n| ") == 5 and "**fell** at 0.50 s" in table
    assert parse_horizons("25, 5,10,5") == (5, 10, 25)
    for bad in ("", "0,5", "a,b"):
        with pytest.raises(ConfigError):
            parse_horizons(bad)


def test_horizon_study_with_the_pitch_regulated_baseline() -> None:
    study = fake_study(fall_below=None, pitch_fall_below=25)
    assert study.has_pitch_baseline and not fake_study(fall_below=None).has_pitch_baseline
    assert study.balanced_from(False) is None and study.balanced_from(False, pitch=True) == 25
    assert study.run(10, False, pitch=True).status == "fell" and study.run(25, False, pitch=True).pitch_weight == 2.0
    text = conclusion(study)
    assert "fell at every horizon tested" in text
    assert "MPC with pitch regulation (W_pitch = 2) and no stability constraint stops falling at N = 25" in text
    assert "(T_c = 0.50 s; it fell at N = 10)" in text
    header, rows = table_rows(study)
    assert len(header) == 14 and "pitch regulation (W_pitch = 2), no (13)" in header
    assert rows[1][10] == "**fell** at 0.50 s" and rows[2][10] == "balanced"
    assert len(table_rows(fake_study(fall_below=None))[0]) == 10  # a two-column study keeps its format
    back = study_from_json(json.loads(json.dumps(study_to_json(study))))
    assert back == study
    assert study_to_json(study)["balanced_from"]["pitch_regulation"] == 25
    old = study_to_json(fake_study(fall_below=None))  # a horizon.json written before the baseline existed
    old.pop("pitch_weight")
    for r in old["runs"]:
        r.pop("pitch_weight")
    assert study_from_json(old) == fake_study(fall_below=None)


def test_horizon_study_runs_and_writes(tmp_path: Path) -> None:
    study = run_horizon_study("navigation-sine", horizons=(5, 10), duration_s=0.3)
    assert study.horizons == (5, 10) and len(study.runs) == 6 and study.pitch_weight == DEFAULT_PITCH_WEIGHT
    assert {(r.horizon, r.stability_constraint, r.pitch_weight) for r in study.runs} == {
        (n, stable, w) for n in (5, 10) for stable, w in ((True, 0.0), (False, 0.0), (False, DEFAULT_PITCH_WEIGHT))
    }
    assert all(r.step_ms_median > 0 for r in study.runs)
    files = write_horizon_study(study, tmp_path)
    assert [f.name for f in files] == ["horizon.md", "horizon.json", "horizon.png"]
    data = json.loads((tmp_path / "horizon.json").read_text())
    assert len(data["runs"]) == 6 and "conclusion" in data and data["pitch_weight"] == DEFAULT_PITCH_WEIGHT
    assert (tmp_path / "horizon.png").read_bytes()[:8] == PNG_SIGNATURE
    assert len(run_horizon_study("navigation-sine", horizons=(5,), duration_s=0.1, pitch_weight=0.0).runs) == 2
    # shorter than the 5-s transient: measured from t = 0 (it read a balanced run as "task lost")
    assert study.transient_s == 0.0
    assert all(r.rms_error_m is not None and np.isfinite(r.rms_error_m) for r in study.runs if r.balanced)
    with pytest.raises(ConfigError, match="pitch-weight"):
        run_horizon_study("navigation-sine", horizons=(5,), duration_s=0.1, pitch_weight=-1.0)
    res = CliRunner().invoke(main, ["study", "horizon", "--help"])
    assert res.exit_code == 0 and "--horizons" in res.output and "--pitch-weight" in res.output
    assert f"default: {DEFAULT_PITCH_WEIGHT}" in " ".join(res.output.split())  # the CLI's default is the study's


def test_joints_figure_draws_limits_and_reports_excursions(tmp_path: Path) -> None:
    log = make_synthetic_log(n_a=4, duration=1.0)
    lower, upper = np.array([-1.0, -0.2, -1.0, -0.2]), np.array([0.6, 2.4, 3.0, 2.4])
    v_max = np.array([0.5, 8.0, 6.0, 8.0])
    fig = joints.build_joints_figure(log, lower, upper, v_max, "joints", figsize=(7, 5), dpi=50)
    ax_q, ax_v = fig.axes
    names = log.actuator_names[2:]
    for j, name in enumerate(names):
        limits = sorted(float(ln.get_ydata()[0]) for ln in ax_q.lines if ln.get_gid() == f"limit:{name}")
        assert limits == pytest.approx([lower[j], upper[j]])
    # joint 0 rises to 0.8 rad in the synthetic log: 0.2 rad past its 0.6 limit
    exc = joints.excursion(log.q[:, 4:], lower, upper)
    assert exc[0] == pytest.approx(log.q[:, 4].max() - 0.6) and np.all(exc[1:] == 0)
    assert f"{exc.max():.4f} rad" in ax_q.get_title()
    # only the speed limit that the run comes close to is drawn
    assert [ln.get_gid() for ln in ax_v.lines if ln.get_gid()] == [f"limit:{names[0]}"] * 2
    path = joints.plot_joints(log, tmp_path / "j.png", "j", lower, upper, v_max, figsize=(7, 5), dpi=50)
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    with pytest.raises(ValueError):
        joints.build_joints_figure(log, lower[:3], upper, v_max)


def test_static_gravity_torque_is_the_horizontal_arm_load() -> None:
    from wipmpc.dynamics.static_loads import arm_static_loads

    names, loads, limits = arm_static_loads()
    assert names[:2] == ["right_shoulder_pitch_joint", "right_elbow_joint"]
    # forearm 1.0 kg with its CoM 0.105 m from the elbow; upper arm 1.8 kg at 0.084 m, forearm CoM 0.273 m away
    assert loads[1] == pytest.approx(1.0 * 9.81 * 0.105, rel=1e-3)
    assert loads[0] == pytest.approx(9.81 * (1.8 * 0.084 + 1.0 * 0.273), rel=1e-3)
    assert loads[2:] == pytest.approx(loads[:2]) and limits == [6.0, 1.1, 6.0, 1.1]
