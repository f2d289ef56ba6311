"""Facts that README.md and docs/ state, checked against what the code computes or measured."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import SCENARIO_DIR, load_scenario
from wipmpc.tasks import HandPositionTask

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
SCENARIOS_MD = (ROOT / "docs" / "SCENARIOS.md").read_text()
RESULTS_MD = (ROOT / "docs" / "RESULTS.md").read_text()


def _words(text: str) -> str:
    return " ".join(text.split())


def test_helix_axis_distance_from_the_shoulder_is_what_the_docs_say() -> None:
    problem = build_problem(load_scenario("helix"))
    shoulder = HandPositionTask(problem.robot, "right_shoulder_pitch_joint", "x").value(problem.initial_state.q)
    axis = np.array(load_scenario("helix").reference.params["center"])
    ahead = f"{float(np.linalg.norm(axis - shoulder[:2])):.2f} m ahead of the right shoulder"
    assert ahead in _words(README)
    assert ahead in _words((SCENARIO_DIR / "helix.toml").read_text().replace("#", " "))


def test_setpoint_distance_and_bearing_are_what_the_docs_say() -> None:
    problem = build_problem(load_scenario("navigation-setpoint"))
    start = problem.task.value(problem.initial_state.q)
    target = np.array(load_scenario("navigation-setpoint").reference.params["target"])
    gap = target - start
    distance, bearing = f"{float(np.linalg.norm(gap)):.2f} m", f"{math.degrees(math.atan2(gap[1], gap[0])):.0f}°"
    assert f"target {distance} from P's start and {bearing} to the left" in _words(SCENARIOS_MD)
    assert f"{distance} from P's start" in _words((SCENARIO_DIR / "navigation-setpoint.toml").read_text())


def _results_row(scenario: str, controller: str) -> list[str]:
    for line in RESULTS_MD.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) > 4 and cells[0] == scenario and cells[1] == controller:
            return cells
    raise AssertionError(f"no {scenario} / {controller} row in docs/RESULTS.md")


def test_readme_results_table_equals_the_report() -> None:
    """The README's table is docs/RESULTS.md's (written by `wipmpc report`), figure for figure."""
    rows = re.findall(r"^\| ([a-z-]+) \| (\S+) \| ([\d.]+) mm \| (\d+) \| falls at ([\d.]+) s \|$", README, re.M)
    assert {r[0] for r in rows} == {"navigation-sine", "helix"}
    for name, status, rms, violations, fall in rows:
        ismpc, ablation = _results_row(name, "IS-MPC"), _results_row(name, "no (13)")
        assert (status, rms, violations) == (ismpc[3], ismpc[4], ismpc[9])
        assert ablation[3] == f"fell at {fall} s"


def test_readme_python_example_runs(tmp_path: Path, monkeypatch) -> None:
    block = README.split("## From Python", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    run = scope["run"]
    assert run.summary.status in ("ok", "off-track") and (tmp_path / "out" / "ns" / "summary.json").is_file()
    assert run.summary.to_dict()["horizon"] == 30


def test_files_named_in_the_docs_exist() -> None:
    """Every wipmpc/, tests/ and benchmarks/ file README.md and docs/*.md name is there."""
    texts = [README, *(p.read_text() for p in (ROOT / "docs").glob("*.md"))]
    named = {m for t in texts for m in re.findall(r"\b((?:wipmpc|tests|benchmarks|examples)/[\w/]+\.py)\b", t)}
    assert named and not sorted(n for n in named if not (ROOT / n).is_file())
    short = {m for m in re.findall(r"`((?:ismpc|dynamics|plants|robot|solvers|scenarios)/\w+\.py)`", README)}
    assert short and not sorted(n for n in short if not (ROOT / "wipmpc" / n).is_file())


def test_readme_minimal_scenario_runs_and_tracks(tmp_path: Path) -> None:
    """The README's whole scenario (no [mpc], no [weights]) as written: ok, within its criterion."""
    from wipmpc.run import run_scenario

    block = re.search(r"```toml\n(name = \"my-sine\".*?)```", README, re.S)
    assert block, "the README's minimal scenario"
    path = tmp_path / "my-sine.toml"
    path.write_text(block.group(1))
    summary = run_scenario(str(path)).summary
    assert summary.status == "ok", summary.message
    assert summary.tracking_error_m.rms_after_transient < 0.015
