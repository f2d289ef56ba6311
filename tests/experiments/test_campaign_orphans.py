"""A campaign killed with SIGKILL leaves no process behind within 5 s, and running it again resumes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wipmpc.experiments.campaign import load_campaign, run_campaign

CAMPAIGN = """
name = "orphans"
scenarios = ["navigation-sine"]
runs = 4
seed = 3
duration = 1.5
transient = 0.5

[mismatch]
mass_scale = { uniform = [0.9, 1.1] }
"""


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a reaper has ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkilled_campaign_leaves_no_worker_and_resumes(tmp_path: Path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "wipmpc", "campaign", str(path), "--out", str(out), "--workers", "2", "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("run-*.json")) and time.monotonic() < deadline:
            assert proc.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
        workers = _children(proc.pid)
        done_before = len(list((out / "runs").glob("run-*.json")))
        assert workers and 1 <= done_before < 4
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    killed = time.monotonic()
    while any(_alive(p) for p in workers) and time.monotonic() - killed < 5.0:
        time.sleep(0.05)
    left = [p for p in workers if _alive(p)]
    assert not left, f"processes left {time.monotonic() - killed:.1f} s after SIGKILL: {left}"

    result = run_campaign(load_campaign(path), out, workers=2, progress=False)
    assert len(result.skipped) >= done_before and len(result.records) == 4
    assert sorted(result.skipped + result.executed) == [0, 1, 2, 3]


SLOW = CAMPAIGN.replace("duration = 1.5", "duration = 400.0").replace("runs = 4", "runs = 3")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_ends_a_campaign_at_once_with_the_tables_of_the_runs_done(tmp_path: Path):
    """SIGINT (to the process group, as a terminal's Ctrl-C) while runs of 400 s are in progress: exit 130
    within seconds, no worker left, results.md of the runs done; before, shutdown waited for the runs (and
    hung for good when the interrupt had reached a worker mid-result)."""
    path = tmp_path / "c.toml"
    path.write_text(SLOW)
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    # one run done already (a resume), so that the tables have a run to show: a short one
    short = tmp_path / "short.toml"
    short.write_text(SLOW.replace("duration = 400.0", "duration = 1.0"))
    first = run_campaign(load_campaign(short), out, workers=1, progress=False, only=[0])
    (out / "runs" / "run-00000.json").write_text(
        (out / "runs" / "run-00000.json")
        .read_text()
        .replace(load_campaign(short).fingerprint, load_campaign(path).fingerprint)
    )
    (out / "campaign.json").unlink()
    assert first.records
    cmd = [sys.executable, "-m", "wipmpc", "campaign", str(path), "--out", str(out), "--workers", "2", "-q"]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # a test run in the background (`make test &`) has SIGINT ignored, and the child would inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while len(_children(proc.pid)) < 2 and time.monotonic() < deadline:  # the workers are up
            time.sleep(0.05)
        time.sleep(3.0)  # inside their 400-s runs (30 s of wall or more each)
        workers = _children(proc.pid)
        assert proc.poll() is None, "the campaign ended before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert time.monotonic() - sent < 10.0
    while any(_alive(p) for p in workers) and time.monotonic() - sent < 15.0:  # (and the resource tracker)
        time.sleep(0.05)
    assert not [p for p in workers if _alive(p)]
    assert "Traceback" not in err.decode()
    assert "1 of 3 runs done" in (out / "results.md").read_text()


def test_records_that_are_not_utf8_are_skipped_and_a_foreign_campaign_json_refused(tmp_path):
    """A run file or campaign.json of bytes that are not UTF-8: skipped, or refused as no campaign's record."""
    from wipmpc.errors import ConfigError
    from wipmpc.experiments.campaign import load_campaign, run_campaign
    from wipmpc.experiments.files import run_records

    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "run-00000.json").write_bytes(b"\xff\xfe")
    (runs / "run-00001.json").write_text('{"index": 1}')
    assert list(run_records(runs)) == [1]
    (tmp_path / "campaign.json").write_bytes(b"\xff\xfe")
    campaign = load_campaign(Path(__file__).parents[2] / "campaigns" / "offset-free-full.toml")
    with pytest.raises(ConfigError, match="not a campaign's record"):
        run_campaign(campaign, tmp_path, workers=1, progress=False)
