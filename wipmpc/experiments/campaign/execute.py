"""Executing a campaign's runs.

One run through :func:`wipmpc.run.run_scenario`, on a process pool or a Dask cluster, each record
written atomically as it completes (resume skips the runs that are there).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wipmpc.errors import ConfigError
from wipmpc.experiments.campaign.aggregate import aggregate, write_tables
from wipmpc.experiments.campaign.sampling import RunSpec, reproduce_command, sample_run
from wipmpc.experiments.campaign.spec import Campaign
from wipmpc.experiments.files import load_done, write_json_atomic
from wipmpc.summary import jsonable

_RUN_FILE = "run-{:05d}.json"


def _scenario_of(spec: RunSpec) -> Any:
    from wipmpc.scenarios.schema import load_scenario

    scenario = load_scenario(spec.scenario)
    sim: dict[str, Any] = {"plant": spec.plant}
    if spec.duration_s is not None:
        sim["duration"] = spec.duration_s
    if spec.transient_s is not None:
        sim["transient"] = spec.transient_s
    mpc: dict[str, Any] = {"latency_steps": spec.latency_steps} if spec.latency_steps else {}
    if spec.controller_model != "nominal":
        mpc["controller_model"] = spec.controller_model
    scenario = scenario.with_overrides(simulation=sim, mpc=mpc)
    if spec.estimate_friction is not None:
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, friction=spec.estimate_friction)
        )
    if spec.velocity_noise is not None:
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, velocity_noise=spec.velocity_noise)
        )
    if spec.adaptation is not None:
        adaptation = dataclasses.replace(scenario.estimator.adaptation, enabled=spec.adaptation)
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, adaptation=adaptation)
        )
    if spec.observer is not None:
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, observer=spec.observer)
        )
    if spec.identify_delay is not None:
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, identify_delay=spec.identify_delay)
        )
    return dataclasses.replace(scenario, disturbances=spec.disturbances, criterion=spec.criterion or scenario.criterion)


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Simulates one run and returns its record (JSON-ready); never raises for a failed run.

    Top-level and free of state so that a process pool or a Dask worker can call it.
    """
    from wipmpc.run import run_scenario

    start = time.perf_counter()
    record: dict[str, Any] = {
        "index": spec.index,
        "base_seed": spec.base_seed,
        "run_seed": spec.disturbances.seed,
        "scenario": spec.scenario,
        "plant": spec.plant,
        "sampled": spec.sampled,
    }
    try:
        summary = run_scenario(_scenario_of(spec), urdf_friction=spec.urdf_friction).summary.to_dict()
        err = summary["tracking_error_m"]
        status, message = summary["status"], summary["message"]
        success = status == "ok"  # the scenario's criterion met, no fall
        max_err = err["max_after_transient"]
        if success and spec.max_tracking_error_m is not None and max_err is not None:
            if max_err > spec.max_tracking_error_m:
                success = False
                message = f"max tracking error {max_err:.3f} m > {spec.max_tracking_error_m:g} m"
        at_limit = summary["torque_nm"]["fraction_at_limit"]  # per actuator: the wheels, then q_a
        record.update(
            status=status,
            success=success,
            message=message,
            sim_time_s=summary["sim_time_s"],
            wheel_at_limit=max(at_limit[:2], default=0.0),
            arm_at_limit=max(at_limit[2:], default=0.0),
            tracking_rms_m=err["rms_after_transient"],
            tracking_max_m=max_err,
            tracking_final_m=err["final"],
            qp_failures=summary["qp_failures"],
            latency_identified=((summary.get("disturbance_estimate") or {}).get("delay_steps") or {}).get("final"),
            criterion=summary["criterion"],
            disturbances=summary["disturbances"],
        )
        if summary.get("static_load") is not None:  # an arm task that failed: could any posture hold it?
            record["static_load"] = summary["static_load"]
        if summary.get("way_load") is not None:  # ... and get onto the path without a swing?
            record["way_load"] = summary["way_load"]
    except Exception as e:  # a broken run is a result too, not the end of the campaign
        record.update(status="error", success=False, message=f"{type(e).__name__}: {e}".splitlines()[0])
    record["wall_s"] = time.perf_counter() - start
    record["command"] = reproduce_command(spec)
    return jsonable(record)


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did.

    Attributes:
        records: Every run's record present now, by index.
        executed: Indices run by this call.
        skipped: Indices found done in the results folder.
        aggregate: The summary table (see :func:`aggregate`).
        out: The results folder.
    """

    records: dict[int, dict[str, Any]]
    executed: list[int]
    skipped: list[int]
    aggregate: dict[str, Any]
    out: Path


def _check_campaign(campaign: Campaign) -> None:
    """Fails early (one line) on what would make every run fail: scenarios, plant, frames."""
    from wipmpc.problem import build_problem
    from wipmpc.scenarios.schema import load_scenario

    where = str(campaign.source)
    if campaign.plant == "mujoco":
        try:
            import wipmpc.plants.mujoco  # noqa: F401
        except ImportError as e:
            raise ConfigError(where, f"plant: the MuJoCo plant is not available ({e})") from e
    for name in campaign.scenarios:
        problem = build_problem(_with_campaign_timing(load_scenario(name), campaign))
        robot = problem.robot
        if campaign.push.count:
            robot.frame_id(robot.point_frame(campaign.push.body), f"{where}: [push] body")
        robot.hand_frame(campaign.payload_frame, f"{where}: [payload] frame")


def _with_campaign_timing(scenario: Any, campaign: Campaign) -> Any:
    """The scenario with the campaign's duration and transient, blamed on the campaign file."""
    where = str(campaign.source)
    sim = {k: v for k, v in (("duration", campaign.duration_s), ("transient", campaign.transient_s)) if v is not None}
    scenario = scenario.with_overrides(simulation=sim)
    origins = {f"simulation.{k}": f"{where}: {k}" for k in sim}
    scenario = dataclasses.replace(scenario, origins={**scenario.origins, **origins})
    duration = scenario.simulation.duration
    t = campaign.push.time_s
    latest = {"constant": t.a, "uniform": t.b, "normal": t.a + 4 * t.b}.get(t.kind, max(t.choices or (0.0,)))
    exact = t.kind in ("constant", "choice")  # a uniform's upper end is never drawn
    if campaign.push.count and (latest >= duration if exact else latest > duration):
        raise ConfigError(
            where, f"[push] time: pushes up to {latest:g} s, not before the end of the run ({duration:g} s)"
        )
    return scenario


def run_campaign(
    campaign: Campaign,
    out: Path,
    *,
    cluster: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    only: Iterable[int] | None = None,
    connect_timeout_s: float = 10.0,
) -> CampaignResult:
    """Runs the campaign's missing runs in parallel, writing each record as it completes.

    Args:
        campaign: The campaign.
        out: Results folder (created); runs already there are skipped.
        cluster: Address of a Dask scheduler (``tcp://host:8786``); None: a local process pool.
        workers: Processes of the local pool [default: CPU count].
        progress: Show a tqdm bar on stderr.
        only: Run just these indices (with the others already done or not).
        connect_timeout_s: How long to try reaching the Dask scheduler [s].

    Raises:
        ConfigError: The results folder holds another campaign, the cluster cannot be reached, or
            the campaign cannot run (unknown frame, plant not available).
    """
    from wipmpc.run import prepare_out

    out = Path(out)
    runs_dir = prepare_out(out / "runs", "--out")
    meta_path = out / "campaign.json"
    if meta_path.is_file():
        try:
            previous = json.loads(meta_path.read_text()).get("fingerprint")
        except (OSError, ValueError, AttributeError):  # unreadable, not UTF-8, not JSON, not an object
            previous = "unreadable"
        if previous == "unreadable":
            raise ConfigError(
                str(meta_path), "is not a campaign's record (unreadable); choose another --out or remove that folder"
            )
        if previous not in (None, campaign.fingerprint):
            raise ConfigError(
                str(out),
                "holds results of a different campaign (file or scenarios changed); "
                "choose another --out or remove that folder",
            )
    _check_campaign(campaign)
    write_json_atomic(
        meta_path,
        {
            "name": campaign.name,
            "source": str(campaign.source),
            "fingerprint": campaign.fingerprint,
            "runs": campaign.runs,
            "seed": campaign.seed,
            "plant": campaign.plant,
        },
    )
    done = load_done(runs_dir, campaign.fingerprint)
    wanted = sorted(set(range(campaign.runs) if only is None else only))
    todo = [i for i in wanted if i not in done]
    skipped = [i for i in wanted if i in done]
    executed: list[int] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(wanted), initial=len(skipped), desc=campaign.name, unit="run", dynamic_ncols=True)
    try:
        specs = [sample_run(campaign, i) for i in todo]
        for record in _execute(specs, cluster, workers, connect_timeout_s):
            record["fingerprint"] = campaign.fingerprint
            write_json_atomic(runs_dir / _RUN_FILE.format(record["index"]), record)
            done[record["index"]] = record
            executed.append(record["index"])
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failures=sum(not r["success"] for r in done.values()))
    except KeyboardInterrupt:  # Ctrl-C: the tables of the runs done (a resume runs the others)
        if bar is not None:
            bar.close()
            bar = None
        records = {i: done[i] for i in sorted(done) if i < campaign.runs}
        if records:
            write_tables(campaign, records, aggregate(campaign, records), out)
        raise
    finally:
        if bar is not None:
            bar.close()
    records = {i: done[i] for i in sorted(done) if i < campaign.runs}
    agg = aggregate(campaign, records)
    write_tables(campaign, records, agg, out)
    return CampaignResult(records=records, executed=executed, skipped=skipped, aggregate=agg, out=out)


def _execute(
    specs: list[RunSpec], cluster: str | None, workers: int | None, timeout_s: float = 10.0
) -> Iterator[dict[str, Any]]:
    """Records in completion order, from a local process pool or a Dask cluster (same submit API)."""
    if not specs:
        return
    if cluster is not None:
        yield from _execute_dask(specs, cluster, timeout_s)
        return
    from concurrent.futures import as_completed

    from wipmpc.pool import process_pool, stop_pool

    n = max(1, min(workers or os.cpu_count() or 1, len(specs)))
    pool = process_pool(n)  # spawn (workers start clean); they end if this process is killed
    finished = False
    try:
        futures = [pool.submit(execute_run, spec) for spec in specs]
        for future in as_completed(futures):
            yield future.result()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # interrupted (Ctrl-C) or failed: end the runs in progress instead of waiting for them
            stop_pool(pool)


def _execute_dask(specs: list[RunSpec], address: str, timeout_s: float) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise ConfigError("--cluster", "needs dask[distributed] (pip install 'wipmpc[cluster]')") from e
    if not re.fullmatch(r"(?:[a-z]+://)?\[?[A-Za-z0-9._\-:]+\]?(?::\d+)?", address.strip()):
        raise ConfigError("--cluster", f"'{address}' is not a scheduler address (e.g. tcp://10.0.0.5:8786)")
    try:
        client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError("--cluster", f"cannot connect to the Dask scheduler at {address} ({why})") from e
    try:
        futures = [client.submit(execute_run, spec, pure=False) for spec in specs]
        try:
            for future in as_completed(futures, loop=client.loop):
                yield future.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()
