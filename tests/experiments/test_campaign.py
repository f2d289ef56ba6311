"""Campaigns: seeded runs identical on a process pool and a Dask cluster, resume, tables, file errors."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from wipmpc.cli.main import main
from wipmpc.errors import ConfigError
from wipmpc.experiments.campaign import deterministic_view, load_campaign, run_campaign, sample_run

CAMPAIGN = """
name = "tiny"
scenarios = ["navigation-sine"]
runs = 4
seed = 16
plant = "reduced"
duration = 1.0
transient = 0.5

[criterion]          # P starts 0.1 m off the path: within 0.2 m RMS after 0.5 s unless the robot falls
kind = "rms"
bound = 0.2

[mismatch]
mass_scale = { uniform = [0.8, 1.2] }
inertia_scale = { uniform = [0.8, 1.2] }
com_offset = { normal = 0.003 }

[payload]
mass = { uniform = [0.0, 0.3] }

[sensing]
noise = 1.0
delay_steps = { choice = [0, 1] }

[push]
impulse = { choice = [1.0, 60.0] }   # 60 N·s at the head: a fall
duration = 0.1
time = { uniform = [0.1, 0.3] }
direction = "forward_backward"
body = "head"
"""


def _write(tmp_path: Path, text: str, name: str = "campaign.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pool")
    campaign = load_campaign(_write(tmp, CAMPAIGN))
    return campaign, run_campaign(campaign, tmp / "out", workers=2, progress=False)


def test_runs_are_determined_by_seed_and_index(tmp_path):
    campaign = load_campaign(_write(tmp_path, CAMPAIGN))
    a, b = sample_run(campaign, 2), sample_run(campaign, 2)
    assert a == b
    assert sample_run(campaign, 3).disturbances != a.disturbances
    other = dataclasses.replace(campaign, seed=17)
    assert sample_run(other, 2).disturbances != a.disturbances
    assert sample_run(dataclasses.replace(campaign, runs=100), 2) == a  # more runs: run 2 unchanged
    for i in range(4):
        p = sample_run(campaign, i).disturbances.perturbation
        assert 0.8 <= p.mass_scale <= 1.2 and 0.0 <= p.payload_mass <= 0.3


def test_local_pool_and_dask_cluster_give_the_same_runs(pool_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    campaign, pooled = pool_run
    assert sorted(pooled.executed) == [0, 1, 2, 3]
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=50
    ) as cluster:
        dasked = run_campaign(campaign, tmp_path / "dask", cluster=cluster.scheduler_address, progress=False)
    assert sorted(dasked.executed) == [0, 1, 2, 3]
    for i in range(4):
        assert deterministic_view(dasked.records[i]) == deterministic_view(pooled.records[i])
    files = sorted(p.name for p in (tmp_path / "dask" / "runs").iterdir())
    assert files == [f"run-{i:05d}.json" for i in range(4)]


def test_table_reports_success_rate_percentiles_and_failures(pool_run):
    _, result = pool_run
    agg = result.aggregate
    records = result.records.values()
    heavy = {r["index"] for r in records if r["sampled"]["push_impulse_ns"] > 50}
    assert heavy and len(heavy) < 4  # the draw holds both kinds
    failed = {r["index"] for r in records if not r["success"]}
    fell = {r["index"] for r in records if r["status"] == "fell"}
    assert fell == heavy and heavy <= failed
    # a success is the verdict "ok": criterion met (here also the joint limits) and no fall
    assert all(r["success"] == (r["status"] == "ok") and r["success"] == r["criterion"]["met"] for r in records)
    assert agg["success_rate"] == pytest.approx((4 - len(failed)) / 4)
    assert sorted(agg["failure_seeds"]) == sorted(result.records[i]["run_seed"] for i in failed)
    assert {f["status"] for f in agg["failures"]} <= {"fell", "off-track"}
    p = agg["tracking_rms_m"]
    assert p["p50"] <= p["p90"] <= p["p99"] <= p["max"]
    assert agg["worst"]["index"] not in heavy
    out = result.out
    rows = (out / "results.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and rows[0].startswith("index,scenario,run_seed,status,success")
    assert json.loads((out / "summary.json").read_text())["success_rate"] == agg["success_rate"]
    assert "Success rate" in (out / "results.md").read_text()
    table = {int(row["index"]): row for row in csv.DictReader(io.StringIO((out / "results.csv").read_text()))}
    for r in records:
        assert r["disturbances"]["pushes"][0]["impulse_ns"] == pytest.approx(r["sampled"]["push_impulse_ns"])
        assert r["command"].startswith("wipmpc run navigation-sine --plant reduced")
        assert 0.0 <= r["wheel_at_limit"] <= 1.0 and 0.0 <= r["arm_at_limit"] <= 1.0
        assert float(table[r["index"]]["wheel_at_limit"]) == pytest.approx(r["wheel_at_limit"])
        assert r["latency_identified"] in (0, 1, 2, 3)  # the tiny campaign's delay is not told
        assert table[r["index"]]["latency_identified"] == str(r["latency_identified"])
    # a 60 N·s push at the head: the wheels spend a share of the run at ±τ_M before the fall
    assert all(result.records[i]["wheel_at_limit"] > 0.0 for i in heavy)
    assert all("static_load" not in r for r in records)  # a ground task carries no static arm load
    assert "| ℓ |" in (out / "results.md").read_text()


HAND = """
name = "hand"
scenarios = ["hand-circle"]
runs = 1
seed = 3
plant = "reduced"
duration = 2.5       # past the bottom of the circle (2.25 s), the path's worst point
transient = 0.2

[criterion]          # cannot be met from the hanging start: a failed run
kind = "rms"
bound = 0.001

[mismatch]
mass_scale = 1.3
inertia_scale = 1.3
"""


def test_a_failed_arm_task_reports_the_least_static_load_of_its_path(tmp_path):
    """The record of a failed hand-circle run carries ℓ of its path on its plant (masses × 1.3: the bottom of
    the circle needs 1.09 of the elbow's limit in the best posture, > 1: no controller can hold it), equal
    to :func:`path_load` of the run's problem, and the report shows it."""
    from wipmpc.experiments.feasibility import path_load, way_load
    from wipmpc.problem import build_problem
    from wipmpc.run import apply_overrides
    from wipmpc.scenarios.schema import load_scenario

    campaign = load_campaign(_write(tmp_path, HAND))
    result = run_campaign(campaign, tmp_path / "out", workers=1, progress=False)
    record = result.records[0]
    assert not record["success"] and record["static_load"] > 1.0
    scenario = apply_overrides(
        load_scenario("hand-circle"), duration=2.5, transient=0.2, mass_scale=1.3, inertia_scale=1.3
    )
    problem = build_problem(scenario)
    expected = path_load(problem, stops=False)  # the reduced plant: no joint stops
    assert record["static_load"] == pytest.approx(expected.load, rel=1e-9)
    assert f"| {record['static_load']:.2f} |" in (result.out / "results.md").read_text()
    assert record["way_load"] == pytest.approx(way_load(problem, stops=False).load, rel=1e-9)
    assert f"| {record['way_load']:.2f} |" in (result.out / "results.md").read_text()


def test_resume_runs_only_the_missing_runs(pool_run, tmp_path):
    campaign, full = pool_run
    out = tmp_path / "out"
    partial = run_campaign(campaign, out, workers=2, progress=False, only=[0, 2])  # an interrupted campaign
    assert sorted(partial.executed) == [0, 2]
    (out / "runs" / ".run-00001.json.abc.tmp").write_text('{"half": ')  # a write cut short
    kept = {i: (out / "runs" / f"run-{i:05d}.json").stat().st_mtime_ns for i in (0, 2)}
    resumed = run_campaign(campaign, out, workers=2, progress=False)
    assert sorted(resumed.executed) == [1, 3] and sorted(resumed.skipped) == [0, 2]
    assert {i: (out / "runs" / f"run-{i:05d}.json").stat().st_mtime_ns for i in (0, 2)} == kept
    assert not list((out / "runs").glob("*.tmp"))
    for i in range(4):
        assert deterministic_view(resumed.records[i]) == deterministic_view(full.records[i])
    again = run_campaign(campaign, out, workers=2, progress=False)
    assert again.executed == [] and len(again.records) == 4


def test_results_folder_of_another_campaign_is_refused(pool_run, tmp_path):
    campaign, full = pool_run
    out = tmp_path / "copy"
    shutil.copytree(full.out, out)
    with pytest.raises(ConfigError, match="different campaign"):
        run_campaign(dataclasses.replace(campaign, fingerprint="something else"), out, progress=False)


def test_cli_campaign_prints_the_table(tmp_path):
    text = CAMPAIGN.replace("runs = 4", "runs = 2").replace("duration = 1.0", "duration = 0.3")
    text = text.replace("transient = 0.5", "transient = 0.1")  # shorter than the run
    path = _write(tmp_path, text)
    result = CliRunner().invoke(main, ["campaign", str(path), "--out", str(tmp_path / "o"), "--workers", "2", "-q"])
    assert result.exit_code == 0, result.output
    result = CliRunner().invoke(main, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert "ran 0, kept 2 done before" in result.output
    assert "tracking error [mm]" in result.output


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (("runs = 4", "runs = 0"), "runs: must be > 0"),
        (("seed = 16", "sed = 16"), "sed: unknown key"),
        (('plant = "reduced"', 'plant = "gazebo"'), "plant: 'gazebo' is not one of"),
        (('["navigation-sine"]', '["nowhere"]'), "scenarios: 'nowhere' is neither a built-in scenario"),
        (("[0.8, 1.2] }\ninertia", "[1.2, 0.8] }\ninertia"), "[mismatch.mass_scale] uniform: needs lo ≤ hi"),
        (("mass_scale = { uniform = [0.8, 1.2] }", "mass_scale = -1"), "[mismatch] mass_scale: the value must be > 0"),
        (("{ normal = 0.003 }", "{ normal = 0.003, uniform = [0, 1] }"), "[mismatch] com_offset: needs exactly one"),
        (("{ choice = [0, 1] }", "{ choice = [0, 1], p = 2 }"), "[sensing.delay_steps] p: unknown key"),
        (('"forward_backward"', '"up"'), "[push] direction: 'up' is not one of"),
        (('body = "head"', 'body = "nose"'), "[push] body: unknown frame 'nose'"),
        (("runs = 4", "runs = [4"), "malformed TOML"),
    ],
)
def test_bad_campaign_file_is_a_one_line_error(tmp_path, change, expected):
    old, new = change
    assert old in CAMPAIGN
    path = _write(tmp_path, CAMPAIGN.replace(old, new, 1))
    result = CliRunner().invoke(main, ["campaign", str(path), "--out", str(tmp_path / "o"), "-q"])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and expected in lines[0], result.output


def test_missing_campaign_file_and_bad_cluster_are_one_line_errors(tmp_path):
    result = CliRunner().invoke(main, ["campaign", str(tmp_path / "none.toml")])
    assert result.exit_code == 2 and "Traceback" not in result.output and "cannot read" in result.output
    pytest.importorskip("distributed")
    campaign = load_campaign(_write(tmp_path, CAMPAIGN))
    with pytest.raises(ConfigError, match="cannot connect to the Dask scheduler") as info:
        run_campaign(campaign, tmp_path / "o", cluster="tcp://127.0.0.1:9", progress=False, connect_timeout_s=1.0)
    assert "\n" not in str(info.value)


def test_reproduce_command_repeats_a_run(pool_run, tmp_path):
    import shlex

    _, result = pool_run
    record = result.records[1]
    args = shlex.split(record["command"])[1:]  # without "wipmpc"
    run = CliRunner().invoke(main, [*args, "-q", "--out", str(tmp_path)])
    assert run.exit_code == {"ok": 0, "off-track": 3, "fell": 4}[record["status"]], run.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == record["status"]
    assert summary["tracking_error_m"]["final"] == pytest.approx(record["tracking_final_m"], abs=1e-9)
    assert summary["disturbances"]["seed"] == record["run_seed"]


def test_campaign_identify_delay_reaches_each_run_and_its_command(tmp_path):
    """[estimator] identify_delay: the runs' estimators identify the latency; the reproduce command says so."""
    from wipmpc.experiments.campaign.execute import _scenario_of
    from wipmpc.experiments.campaign.sampling import reproduce_command

    text = CAMPAIGN.replace("delay_steps = { choice = [0, 1] }", "delay_steps = 2")
    text += "\n[estimator]\nidentify_delay = true\n"
    campaign = load_campaign(_write(tmp_path, text))
    assert campaign.identify_delay is True
    spec = sample_run(campaign, 0)
    assert spec.identify_delay is True and _scenario_of(spec).estimator.identify_delay is True
    assert "--identify-latency" in reproduce_command(spec)
    plain = load_campaign(_write(tmp_path, CAMPAIGN, "plain.toml"))
    assert plain.fingerprint != campaign.fingerprint


def test_campaign_dropout_reaches_each_run_and_keeps_the_other_draws(tmp_path):
    """[sensing] dropout: drawn last (the other draws unchanged), in each run and its reproduce command."""
    from wipmpc.experiments.campaign.execute import execute_run
    from wipmpc.experiments.campaign.sampling import reproduce_command

    lossy = load_campaign(_write(tmp_path, CAMPAIGN.replace("[sensing]", "[sensing]\ndropout = 0.1")))
    plain = load_campaign(_write(tmp_path, CAMPAIGN, "plain.toml"))
    assert lossy.fingerprint != plain.fingerprint
    a, b = sample_run(lossy, 1), sample_run(plain, 1)
    assert a.disturbances.dropout == 0.1 and b.disturbances.dropout == 0.0
    assert dataclasses.replace(a.disturbances, dropout=0.0) == b.disturbances
    assert "--dropout 0.1" in reproduce_command(a) and "--dropout" not in reproduce_command(b)
    record = execute_run(a)
    assert record["disturbances"]["dropout"] == 0.1 and record["disturbances"]["measurements_lost"] > 0


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[2] / "campaigns").glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_campaign_files_load(path):
    campaign = load_campaign(path)
    assert campaign.runs >= 1 and campaign.fingerprint
    assert sample_run(campaign, 0).disturbances.dropout == campaign.dropout.a  # constant in every shipped file


def test_campaign_adaptation_reaches_each_run_and_its_command(tmp_path):
    """[estimator] adaptation: each run's inertial adaptation on or off; the reproduce command says so."""
    from wipmpc.experiments.campaign.execute import _scenario_of
    from wipmpc.experiments.campaign.sampling import reproduce_command

    plain = load_campaign(_write(tmp_path, CAMPAIGN, "plain.toml"))
    for on in (True, False):
        campaign = load_campaign(_write(tmp_path, CAMPAIGN + f"\n[estimator]\nadaptation = {str(on).lower()}\n"))
        assert campaign.adaptation is on and campaign.fingerprint != plain.fingerprint
        spec = sample_run(campaign, 0)
        assert _scenario_of(spec).estimator.adaptation.enabled is on
        assert ("--adaptation" if on else "--no-adaptation") in reproduce_command(spec)
    assert _scenario_of(sample_run(plain, 0)).estimator.adaptation.enabled is None  # the scenario's
    assert "adaptation" not in reproduce_command(sample_run(plain, 0))


def test_campaign_controller_model_reaches_each_run_and_keeps_the_draws(tmp_path):
    """controller_model = "plant": the same draws, each run's controller on its plant's model; the command says so."""
    from wipmpc.experiments.campaign.execute import _scenario_of
    from wipmpc.experiments.campaign.sampling import reproduce_command

    plain = load_campaign(_write(tmp_path, CAMPAIGN, "plain.toml"))
    oracle = load_campaign(
        _write(tmp_path, CAMPAIGN.replace('plant = "reduced"', 'plant = "reduced"\ncontroller_model = "plant"'))
    )
    assert oracle.controller_model == "plant" and plain.controller_model == "nominal"
    assert oracle.fingerprint != plain.fingerprint
    a, b = sample_run(oracle, 2), sample_run(plain, 2)
    assert a.disturbances == b.disturbances and a.sampled == b.sampled  # the same draws
    assert _scenario_of(a).mpc.controller_model == "plant" and _scenario_of(b).mpc.controller_model == "nominal"
    assert "--controller-model plant" in reproduce_command(a) and "--controller-model" not in reproduce_command(b)
    with pytest.raises(ConfigError, match="controller_model"):
        load_campaign(
            _write(
                tmp_path,
                CAMPAIGN.replace('plant = "reduced"', 'plant = "reduced"\ncontroller_model = "exact"'),
                "bad.toml",
            )
        )


def test_compare_pairs_two_campaigns_run_by_run(pool_run, tmp_path):
    """`wipmpc compare A B`: the 2 × 2 table of verdicts over the same draws; other draws are refused."""
    from wipmpc.experiments.campaign.compare import compare_campaigns

    _, result = pool_run
    a = result.out
    b = tmp_path / "b"
    shutil.copytree(a, b)
    records = {i: json.loads((b / "runs" / f"run-{i:05d}.json").read_text()) for i in result.records}
    flipped = sorted(records)[0]  # B passes what A failed and fails what A passed on this one run
    records[flipped]["success"] = not records[flipped]["success"]
    (b / "runs" / f"run-{flipped:05d}.json").write_text(json.dumps(records[flipped]))
    c = compare_campaigns(a, b)
    n = len(result.records)
    ok = sum(r["success"] for r in result.records.values())
    assert c.paired == n and sum(c.by_scenario["navigation-sine"].values()) == n
    assert c.successes()[0] == ok and abs(c.successes()[1] - ok) == 1
    assert c.outcomes["fail/ok"] + c.outcomes["ok/fail"] == 1 and [d[0] for d in c.differ] == [flipped]
    assert c.outcomes["ok/ok"] + c.outcomes["fail/fail"] == n - 1
    out = CliRunner().invoke(main, ["compare", str(a), str(b), "--json", str(tmp_path / "c.json")])
    assert out.exit_code == 0 and "fail/ok" in out.output and f"#{flipped} " in out.output
    assert json.loads((tmp_path / "c.json").read_text())["paired"] == n
    records[flipped]["run_seed"] += 1  # another draw: not comparable
    (b / "runs" / f"run-{flipped:05d}.json").write_text(json.dumps(records[flipped]))
    with pytest.raises(ConfigError, match=f"run {flipped} is not the same draw"):
        compare_campaigns(a, b)
    bad = CliRunner().invoke(main, ["compare", str(a), str(tmp_path / "nothing")])
    assert bad.exit_code == 2 and "not a campaign results folder" in bad.output


def test_results_md_keeps_its_columns_for_a_fall_and_counts_each_scenario(tmp_path):
    """A fall's "|φ| = 1.04 rad > 1.0" in the why cell: escaped, every row of the failures table has the
    header's cells; the per-scenario counts and the falls agree with the records."""
    import re

    from wipmpc.experiments.campaign.aggregate import aggregate, format_markdown, format_table

    campaign = load_campaign(
        _write(tmp_path, HAND.replace('scenarios = ["hand-circle"]', 'scenarios = ["hand-circle", "helix"]'))
    )
    records = {
        0: {"index": 0, "run_seed": 1, "scenario": "hand-circle", "status": "fell", "success": False,
            "message": "|φ| = 1.04 rad > 1.0 at t = 2.00 s", "command": "wipmpc run hand-circle"},
        1: {"index": 1, "run_seed": 2, "scenario": "helix", "status": "ok", "success": True, "message": "",
            "tracking_rms_m": 0.002, "tracking_max_m": 0.004, "command": "wipmpc run helix"},
        2: {"index": 2, "run_seed": 3, "scenario": "hand-circle", "status": "ok", "success": True, "message": "",
            "tracking_rms_m": 0.003, "tracking_max_m": 0.005, "command": "wipmpc run hand-circle"},
    }  # fmt: skip
    agg = aggregate(campaign, records)
    assert agg["falls"] == 1
    assert agg["by_scenario"] == {
        "hand-circle": {"done": 2, "successes": 1, "falls": 1},
        "helix": {"done": 1, "successes": 1, "falls": 0},
    }
    md = format_markdown(agg)
    assert "| hand-circle | 2 | 1 | 1 |" in md and ", 1 fell" in md
    cells = lambda row: len(re.split(r"(?<!\\)\|", row)) - 2  # noqa: E731
    header = next(line for line in md.splitlines() if line.startswith("| run | seed |"))
    (row,) = [line for line in md.splitlines() if line.startswith("| 0 | 1 | fell |")]
    assert cells(row) == cells(header) == 9
    assert "by scenario: hand-circle 1/2, helix 1/1" in format_table(agg)
