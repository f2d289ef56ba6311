"""Randomized robustness campaigns: many seeded runs with sampled disturbances and mismatch.

A campaign file (TOML) names the scenario(s), the number of runs, a base seed, the plant and the
distributions; run ``i`` draws its parameters from ``numpy.random.default_rng([seed, i])`` only,
so a run gives the same result wherever it executes (local process pool or Dask cluster) and in
any order. Each finished run is written at once, atomically, as ``runs/run-NNNNN.json`` in the
results folder; running again skips the runs that are there (resume). The aggregate (success
rate, tracking-error percentiles, worst case, failures with their seeds) goes to
``results.csv``, ``summary.json`` and ``results.md``.

Example (every section optional)::

    name = "navigation-sine-robustness"
    scenarios = ["navigation-sine"]   # built-in names or paths relative to this file; run i uses i mod len
    runs = 100                        # in total
    seed = 2026                       # base seed
    plant = "reduced"                 # or "mujoco"
    duration = 6.0                    # [s] overrides the scenarios' (optional)
    transient = 2.0                   # [s] excluded from the tracking metrics (optional)
    max_tracking_error = 0.3          # [m] success also needs max error after the transient ≤ this (optional)
    max_tracking_rms = 0.05           # [m] success needs RMS after the transient ≤ this (default 0.05)

    # each value: a number, { uniform = [lo, hi] }, { normal = std, mean = m } or { choice = [...] }
    [mismatch]
    mass_scale = { uniform = [0.8, 1.2] }
    inertia_scale = { uniform = [0.8, 1.2] }
    com_offset = { normal = 0.005 }   # [m] each of x, y, z (or a list of 3 distributions)
    wheel_radius_scale = 1.0

    [payload]
    mass = { uniform = [0.0, 0.5] }   # [kg]
    frame = "right"

    [sensing]
    noise = 1.0                       # scale of the default standard deviations
    delay_steps = { choice = [0, 1] }

    [push]
    count = 1                         # pushes per run
    impulse = { uniform = [0.0, 5.0] }   # [N·s]
    duration = 0.1                    # [s]; the force is impulse / duration
    time = { uniform = [1.0, 4.0] }   # [s]
    direction = "random"              # random world angle; "forward_backward"; "any" (of the four); or one of them
    body = "torso"

Normal samples are clipped to the valid range (scales > 0, masses, impulses and times ≥ 0).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.disturbances import DIRECTIONS, Disturbances, Push, SensorNoise
from wipmpc.errors import ConfigError
from wipmpc.robot.perturbation import ModelPerturbation

PLANTS = ("reduced", "mujoco")
PUSH_DIRECTIONS = ("random", "forward_backward", "any", *DIRECTIONS)
_RUN_FILE = "run-{:05d}.json"


# ---------------------------------------------------------------------------------------------
# The campaign file


@dataclass(frozen=True)
class Distribution:
    """A scalar distribution: ``constant`` (a), ``uniform`` [a, b], ``normal`` (mean a, std b), ``choice``.

    Attributes:
        kind: "constant", "uniform", "normal" or "choice".
        a: The constant, the lower bound or the mean.
        b: The upper bound or the standard deviation.
        choices: The values of a "choice".
        minimum: Samples below are clipped to it (normal distributions only reach it).
    """

    kind: str
    a: float = 0.0
    b: float = 0.0
    choices: tuple[float, ...] = ()
    minimum: float = -math.inf

    def sample(self, rng: np.random.Generator) -> float:
        """One draw (constants draw nothing from ``rng``)."""
        if self.kind == "constant":
            return self.a
        if self.kind == "uniform":
            value = float(rng.uniform(self.a, self.b))
        elif self.kind == "normal":
            value = float(rng.normal(self.a, self.b))
        else:
            value = float(self.choices[int(rng.integers(len(self.choices)))])
        return max(value, self.minimum)

    def describe(self) -> str:
        """A few words for the report."""
        return {
            "constant": f"{self.a:g}",
            "uniform": f"uniform [{self.a:g}, {self.b:g}]",
            "normal": f"normal (mean {self.a:g}, std {self.b:g})",
            "choice": f"one of {list(self.choices)}",
        }[self.kind]


def constant(value: float) -> Distribution:
    """A distribution that always gives ``value``."""
    return Distribution("constant", float(value))


@dataclass(frozen=True)
class PushDistribution:
    """How the pushes of a run are drawn (see the module docstring)."""

    count: int = 0
    impulse_ns: Distribution = field(default_factory=lambda: constant(0.0))
    duration_s: Distribution = field(default_factory=lambda: constant(0.1))
    time_s: Distribution = field(default_factory=lambda: constant(1.0))
    direction: str = "random"
    body: str = "torso"


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    Attributes:
        name: Name of the campaign.
        source: The file.
        scenarios: Scenario names or paths; run i uses ``scenarios[i % len(scenarios)]``.
        runs: Total number of runs.
        seed: Base seed.
        plant: "reduced" or "mujoco".
        duration_s: Simulated time per run [s], or None for the scenario's.
        transient_s: Start of the tracking metrics [s], or None for the scenario's.
        max_tracking_error_m: Success also requires the max tracking error after the transient
            to stay below this [m]; None: surviving (no fall, no failure) is success.
        max_tracking_rms_m: Success requires the RMS tracking error after the transient ≤ this [m]
            (:func:`wipmpc.robustness.criterion_met`; None: its default).
        mass_scale, inertia_scale, wheel_radius_scale: Distributions of the mismatch factors.
        com_offset: Distributions of the body CoM shift x, y, z [m].
        payload_mass: Distribution of the hand payload [kg]; payload_frame: where.
        noise_scale: Distribution of the scale of the default sensor noise.
        delay_steps: Distribution of the measurement delay [steps] (rounded).
        push: The push distribution.
        fingerprint: Hash of everything that determines run i (not ``runs``), to refuse resuming
            into a results folder of another campaign.
    """

    name: str
    source: Path
    scenarios: tuple[str, ...]
    runs: int
    seed: int
    plant: str = "reduced"
    duration_s: float | None = None
    transient_s: float | None = None
    max_tracking_error_m: float | None = None
    mass_scale: Distribution = field(default_factory=lambda: constant(1.0))
    inertia_scale: Distribution = field(default_factory=lambda: constant(1.0))
    com_offset: tuple[Distribution, Distribution, Distribution] = field(
        default_factory=lambda: (constant(0.0), constant(0.0), constant(0.0))
    )
    wheel_radius_scale: Distribution = field(default_factory=lambda: constant(1.0))
    payload_mass: Distribution = field(default_factory=lambda: constant(0.0))
    payload_frame: str = "right"
    noise_scale: Distribution = field(default_factory=lambda: constant(0.0))
    delay_steps: Distribution = field(default_factory=lambda: constant(0.0))
    push: PushDistribution = field(default_factory=PushDistribution)
    fingerprint: str = ""
    max_tracking_rms_m: float | None = None


def load_campaign(path: str | Path) -> Campaign:
    """Reads and validates a campaign file.

    Raises:
        ConfigError: The file is unreadable or a key is missing, unknown or out of range (one line
            naming the file and key).
    """
    import tomllib

    path = Path(path)
    where = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(where, f"cannot read campaign file ({e.strerror})") from e
    except UnicodeDecodeError as e:
        raise ConfigError(where, "not a text file") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(where, f"malformed TOML ({e})") from e
    return campaign_from_dict(raw, path)


def _distribution(
    tab: Any, key: str, default: float, *, minimum: float = -math.inf, strict: bool = False
) -> Distribution:
    """A distribution key: a number or one of {uniform, normal, choice}; values must be ≥ (or >) minimum."""
    from wipmpc.scenarios.schema import Table

    raw = tab.get(key, default)

    def check(value: float, what: str) -> None:
        if value < minimum or (strict and value == minimum):
            raise tab.error(key, f"{what} must be {'>' if strict else '≥'} {minimum:g}, got {value!r}")

    if not isinstance(raw, dict):
        value = tab.number(key, default)
        check(value, "the value")
        return Distribution("constant", value, minimum=minimum)
    sub = Table(raw, tab.where, f"{tab.name}.{key}" if tab.name else key)
    kinds = [k for k in ("uniform", "normal", "choice") if k in raw]
    if len(kinds) != 1:
        raise tab.error(key, "needs exactly one of uniform = [lo, hi], normal = std (and mean), choice = [...]")
    kind = kinds[0]
    floor = minimum + (1e-6 if strict else 0.0)
    if kind == "uniform":
        lo, hi = sub.numbers("uniform", size=2, allow_scalar=False)
        if lo > hi:
            raise sub.error("uniform", f"needs lo ≤ hi, got [{lo:g}, {hi:g}]")
        check(lo, "the lower bound")
        dist = Distribution("uniform", lo, hi, minimum=floor)
    elif kind == "normal":
        std = sub.number("normal", nonnegative=True)
        mean = sub.number("mean", default)
        check(mean, "the mean")
        dist = Distribution("normal", mean, std, minimum=floor)
    else:
        values = sub.numbers("choice", allow_scalar=False)
        if not values:
            raise sub.error("choice", "needs at least one value")
        for value in values:
            check(value, "every choice")
        dist = Distribution("choice", choices=tuple(values), minimum=floor)
    sub.finish()
    return dist


def campaign_from_dict(raw: dict[str, Any], path: Path) -> Campaign:
    """Validates a parsed campaign file (see the module docstring)."""
    from wipmpc.scenarios.schema import Table

    where = str(path)
    top = Table(raw, where, "")
    name = top.string("name", path.stem)
    top.string("description", "")
    scen = top.get("scenarios", None)
    if scen is None:
        scen = [top.string("scenario")]
    elif isinstance(scen, str):
        scen = [scen]
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
        raise top.error("scenarios", f"must be a non-empty list of scenario names or paths, got {scen!r}")
    scenarios = tuple(_resolve_scenario(s, path, top) for s in scen)
    runs = top.number("runs", positive=True, integer=True)
    seed = top.number("seed", 0, nonnegative=True, integer=True)
    plant = top.string("plant", "reduced", choices=PLANTS)
    duration = top.number("duration", None, positive=True)
    transient = top.number("transient", None, nonnegative=True)
    max_err = top.number("max_tracking_error", None, positive=True)
    max_rms = top.number("max_tracking_rms", None, positive=True)

    mm = top.table("mismatch")
    mass_scale = _distribution(mm, "mass_scale", 1.0, minimum=0.0, strict=True)
    inertia_scale = _distribution(mm, "inertia_scale", 1.0, minimum=0.0, strict=True)
    wheel_radius_scale = _distribution(mm, "wheel_radius_scale", 1.0, minimum=0.0, strict=True)
    if isinstance(mm.raw.get("com_offset"), list):
        items = mm.raw["com_offset"]
        if len(items) != 3:
            raise mm.error("com_offset", f"needs 3 distributions (x, y, z), got {len(items)}")
        mm.get("com_offset")
        com = tuple(
            _distribution(Table({"xyz"[k]: v}, where, "mismatch.com_offset"), "xyz"[k], 0.0)
            for k, v in enumerate(items)
        )
    else:
        one = _distribution(mm, "com_offset", 0.0)
        com = (one, one, one)
    mm.finish()

    pl = top.table("payload")
    payload_mass = _distribution(pl, "mass", 0.0, minimum=0.0)
    payload_frame = pl.string("frame", "right")
    pl.finish()

    se = top.table("sensing")
    noise_scale = _distribution(se, "noise", 0.0, minimum=0.0)
    delay_steps = _distribution(se, "delay_steps", 0.0, minimum=0.0)
    se.finish()

    pu = top.table("push")
    push = PushDistribution(
        count=pu.number("count", 1 if pu.raw else 0, nonnegative=True, integer=True),
        impulse_ns=_distribution(pu, "impulse", 0.0, minimum=0.0),
        duration_s=_distribution(pu, "duration", 0.1, minimum=0.0, strict=True),
        time_s=_distribution(pu, "time", 1.0, minimum=0.0),
        direction=pu.string("direction", "random", choices=PUSH_DIRECTIONS),
        body=pu.string("body", "torso"),
    )
    pu.finish()
    top.finish()

    campaign = Campaign(
        name=name,
        source=path,
        scenarios=scenarios,
        runs=runs,
        seed=seed,
        plant=plant,
        duration_s=duration,
        transient_s=transient,
        max_tracking_error_m=max_err,
        max_tracking_rms_m=max_rms,
        mass_scale=mass_scale,
        inertia_scale=inertia_scale,
        com_offset=com,  # type: ignore[arg-type]
        wheel_radius_scale=wheel_radius_scale,
        payload_mass=payload_mass,
        payload_frame=payload_frame,
        noise_scale=noise_scale,
        delay_steps=delay_steps,
        push=push,
    )
    return dataclasses.replace(campaign, fingerprint=fingerprint(campaign))


def _resolve_scenario(name: str, campaign_file: Path, top: Any) -> str:
    from wipmpc.scenarios.schema import builtin_scenarios

    if name in builtin_scenarios():
        return name
    candidate = Path(name)
    if not candidate.is_absolute():
        candidate = campaign_file.parent / candidate
    if not candidate.is_file():
        raise top.error(
            "scenarios",
            f"'{name}' is neither a built-in scenario ({', '.join(builtin_scenarios())}) "
            "nor a file (paths are relative to the campaign file)",
        )
    return str(candidate.resolve())


def fingerprint(c: Campaign) -> str:
    """Hash of what determines each run: the campaign without ``runs`` and the scenario files' text."""
    from wipmpc.scenarios.schema import resolve_scenario

    parts = dataclasses.asdict(dataclasses.replace(c, runs=0, source=Path(), fingerprint="", name=""))
    texts = [resolve_scenario(s).read_text() for s in c.scenarios]
    blob = json.dumps({"campaign": parts, "scenarios": texts}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# Runs


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign, fully determined by (base seed, index).

    Attributes:
        index: Run index.
        base_seed: The campaign's seed.
        scenario: Scenario name or path.
        plant: "reduced" or "mujoco".
        duration_s, transient_s: Overrides of the scenario's, or None.
        max_tracking_error_m: Success threshold, or None.
        disturbances: The sampled disturbances (its seed draws the sensor noise).
        sampled: The sampled parameters, flat, for the table.
    """

    index: int
    base_seed: int
    scenario: str
    plant: str
    duration_s: float | None
    transient_s: float | None
    max_tracking_error_m: float | None
    disturbances: Disturbances
    sampled: dict[str, Any]
    max_tracking_rms_m: float | None = None


def sample_run(campaign: Campaign, index: int) -> RunSpec:
    """The parameters of run ``index``, drawn from ``default_rng([seed, index])`` in a fixed order."""
    rng = np.random.default_rng([campaign.seed, index])
    c = campaign
    mass_scale = c.mass_scale.sample(rng)
    inertia_scale = c.inertia_scale.sample(rng)
    com = tuple(d.sample(rng) for d in c.com_offset)
    wheel = c.wheel_radius_scale.sample(rng)
    payload = c.payload_mass.sample(rng)
    noise = c.noise_scale.sample(rng)
    delay = round(c.delay_steps.sample(rng))
    pushes = []
    for _ in range(c.push.count):
        t0 = c.push.time_s.sample(rng)
        impulse = c.push.impulse_ns.sample(rng)
        duration = c.push.duration_s.sample(rng)
        direction: str | tuple[float, float]
        if c.push.direction == "random":
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            direction = (math.cos(angle), math.sin(angle))
        elif c.push.direction == "forward_backward":
            direction = ("forward", "backward")[int(rng.integers(2))]
        elif c.push.direction == "any":
            direction = DIRECTIONS[int(rng.integers(len(DIRECTIONS)))]
        else:
            direction = c.push.direction
        if impulse > 0:
            pushes.append(Push(t0, impulse / duration, duration, direction, c.push.body))
    noise_seed = int(rng.integers(2**31 - 1))
    disturbances = Disturbances(
        pushes=tuple(pushes),
        perturbation=ModelPerturbation(
            mass_scale=mass_scale,
            inertia_scale=inertia_scale,
            com_offset=com,  # type: ignore[arg-type]
            wheel_radius_scale=wheel,
            payload_mass=payload,
            payload_frame=c.payload_frame,
        ),
        noise=SensorNoise(scale=noise),
        delay_steps=delay,
        seed=noise_seed,
    )
    sampled = {
        "mass_scale": mass_scale,
        "inertia_scale": inertia_scale,
        "com_offset_x_m": com[0],
        "com_offset_y_m": com[1],
        "com_offset_z_m": com[2],
        "wheel_radius_scale": wheel,
        "payload_kg": payload,
        "noise_scale": noise,
        "delay_steps": delay,
        "push_impulse_ns": float(sum(p.impulse_ns for p in pushes)),
        "push_time_s": pushes[0].time_s if pushes else None,
        "push_direction": _direction_text(pushes[0].direction) if pushes else None,
    }
    return RunSpec(
        index=index,
        base_seed=c.seed,
        scenario=c.scenarios[index % len(c.scenarios)],
        plant=c.plant,
        duration_s=c.duration_s,
        transient_s=c.transient_s,
        max_tracking_error_m=c.max_tracking_error_m,
        max_tracking_rms_m=c.max_tracking_rms_m,
        disturbances=disturbances,
        sampled=sampled,
    )


def _direction_text(direction: str | tuple[float, float]) -> str:
    if isinstance(direction, str):
        return direction
    return f"{math.degrees(math.atan2(direction[1], direction[0])) % 360:.0f} deg"


def _scenario_of(spec: RunSpec) -> Any:
    from wipmpc.scenarios.schema import load_scenario

    scenario = load_scenario(spec.scenario)
    sim: dict[str, Any] = {"plant": spec.plant}
    if spec.duration_s is not None:
        sim["duration"] = spec.duration_s
    if spec.transient_s is not None:
        sim["transient"] = spec.transient_s
    scenario = scenario.with_overrides(simulation=sim)
    return dataclasses.replace(scenario, disturbances=spec.disturbances)


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Simulates one run and returns its record (JSON-ready); never raises for a failed run.

    Top-level and free of state so that a process pool or a Dask worker can call it.
    """
    from wipmpc.metrics import summarize
    from wipmpc.problem import build_problem
    from wipmpc.robustness import DEFAULT_MAX_TRACKING_RMS_M as DEFAULT_RMS
    from wipmpc.robustness import criterion_met
    from wipmpc.simulation import make_plant, simulate
    from wipmpc.study import rolled_over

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
        scenario = _scenario_of(spec)
        problem = build_problem(scenario)
        plant = make_plant(problem)
        try:
            with np.errstate(all="ignore"):  # a diverging (falling) run is a result, not a warning
                result = simulate(problem, plant=plant)
            rolled = rolled_over(plant, scenario.simulation.fall_pitch)
        finally:
            plant.close()
        summary = summarize(result, scenario.name, scenario.simulation.transient, scenario.mpc.stability_constraint)
        err = summary["tracking_error_m"]
        status, message = summary["status"], summary["message"]
        if status == "ok" and rolled:
            status, message = "fell", rolled
        success = status == "ok"
        max_err = err["max_after_transient"]
        if success and spec.max_tracking_error_m is not None and math.isfinite(max_err):
            if max_err > spec.max_tracking_error_m:
                success = False
                message = f"max tracking error {max_err:.3f} m > {spec.max_tracking_error_m:g} m"
        if success and not criterion_met(summary, spec.max_tracking_rms_m):  # the tracking criterion
            success, status = False, "off-track"
            message = (
                f"RMS tracking error {err['rms_after_transient']:.3f} m > {spec.max_tracking_rms_m or DEFAULT_RMS:g} m"
            )
        record.update(
            status=status,
            success=success,
            message=message,
            sim_time_s=summary["sim_time_s"],
            tracking_rms_m=err["rms_after_transient"],
            tracking_max_m=max_err,
            tracking_final_m=err["final"],
            qp_failures=summary["qp_failures"],
            disturbances=summary["disturbances"],
        )
    except Exception as e:  # a broken run is a result too, not the end of the campaign
        record.update(status="error", success=False, message=f"{type(e).__name__}: {e}".splitlines()[0])
    record["wall_s"] = time.perf_counter() - start
    record["command"] = reproduce_command(spec)
    return _jsonable(record)


def reproduce_command(spec: RunSpec) -> str:
    """A ``wipmpc run`` command line that repeats this run alone."""
    d = spec.disturbances
    p = d.perturbation
    parts = ["wipmpc run", spec.scenario, f"--plant {spec.plant}"]
    if spec.duration_s is not None:
        parts.append(f"--duration {spec.duration_s!r}")
    for push in d.pushes:
        if isinstance(push.direction, str):
            parts.append(f"--push {push.time_s!r}:{push.force_n!r}:{push.duration_s!r}:{push.body}:{push.direction}")
        else:
            f = push.force_world(0.0)
            parts.append(f"--push {push.time_s!r}:{float(f[0])!r},{float(f[1])!r}:{push.duration_s!r}:{push.body}")
    parts.append(f"--mass-scale {p.mass_scale!r} --inertia-scale {p.inertia_scale!r}")
    parts.append("--com-offset " + ",".join(repr(float(v)) for v in p.com_offset))
    parts.append(f"--wheel-radius-scale {p.wheel_radius_scale!r}")
    if p.payload_mass > 0:
        parts.append(f"--payload {p.payload_mass!r}:{p.payload_frame}")
    parts.append(f"--noise {d.noise.scale!r} --delay {d.delay_steps} --seed {d.seed}")
    return " ".join(parts)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(value) else float(value)
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


# ---------------------------------------------------------------------------------------------
# Results folder


def write_json_atomic(path: Path, data: Any) -> None:
    """Writes JSON to a temporary file in the same folder, then renames it over ``path``."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def write_text_atomic(path: Path, text: str) -> None:
    """Writes text so that ``path`` is either absent, the old file or the whole new one."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_done(runs_dir: Path, fingerprint: str) -> dict[int, dict[str, Any]]:
    """The records already in ``runs_dir`` (leftover temporary files are removed)."""
    done: dict[int, dict[str, Any]] = {}
    if not runs_dir.is_dir():
        return done
    for tmp in runs_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    for path in sorted(runs_dir.glob("run-*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # cannot happen with atomic writes; run it again if it does
        if record.get("fingerprint") == fingerprint and isinstance(record.get("index"), int):
            done[record["index"]] = record
    return done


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
        problem = build_problem(load_scenario(name))
        robot = problem.robot
        if campaign.push.count:
            robot.frame_id(robot.hands.get(campaign.push.body, campaign.push.body), f"{where}: [push] body")
        robot.hand_frame(campaign.payload_frame, f"{where}: [payload] frame")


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
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out / "campaign.json"
    if meta_path.is_file():
        try:
            previous = json.loads(meta_path.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            previous = None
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
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = max(1, min(workers or os.cpu_count() or 1, len(specs)))
    # spawn: workers start clean (no copied threads or locks of the parent)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = [pool.submit(execute_run, spec) for spec in specs]
        for future in as_completed(futures):
            yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _execute_dask(specs: list[RunSpec], address: str, timeout_s: float) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as e:
        raise ConfigError("--cluster", "needs dask[distributed] (pip install 'wipmpc[cluster]')") from e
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


# ---------------------------------------------------------------------------------------------
# The table


def _percentiles(values: list[float]) -> dict[str, float | None]:
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    return {
        "p50": float(np.percentile(arr, 50)),
        "p90": float(np.percentile(arr, 90)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


def aggregate(campaign: Campaign, records: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Success rate, tracking-error percentiles of the successful runs, worst case, failures."""
    rs = list(records.values())
    ok = [r for r in rs if r["success"]]
    worst = max(ok, key=lambda r: r.get("tracking_max_m") or 0.0, default=None)
    failures = [
        {k: r.get(k) for k in ("index", "run_seed", "scenario", "status", "message", "sampled", "command")}
        for r in rs
        if not r["success"]
    ]
    return {
        "campaign": campaign.name,
        "source": str(campaign.source),
        "plant": campaign.plant,
        "scenarios": list(campaign.scenarios),
        "base_seed": campaign.seed,
        "runs": campaign.runs,
        "done": len(rs),
        "successes": len(ok),
        "success_rate": len(ok) / len(rs) if rs else None,
        "tracking_rms_m": _percentiles([r.get("tracking_rms_m") for r in ok]),
        "tracking_max_m": _percentiles([r.get("tracking_max_m") for r in ok]),
        "worst": None
        if worst is None
        else {k: worst.get(k) for k in ("index", "run_seed", "tracking_max_m", "tracking_rms_m", "sampled", "command")},
        "failures": failures,
        "failure_seeds": [f["run_seed"] for f in failures],
        "distributions": describe(campaign),
    }


def describe(c: Campaign) -> dict[str, str]:
    """The campaign's distributions in words."""
    push = c.push
    return {
        "mass_scale": c.mass_scale.describe(),
        "inertia_scale": c.inertia_scale.describe(),
        "com_offset_m": ", ".join(d.describe() for d in c.com_offset),
        "wheel_radius_scale": c.wheel_radius_scale.describe(),
        "payload_kg": f"{c.payload_mass.describe()} at {c.payload_frame}",
        "noise_scale": c.noise_scale.describe(),
        "delay_steps": c.delay_steps.describe(),
        "pushes": (
            f"{push.count} x impulse {push.impulse_ns.describe()} N·s over {push.duration_s.describe()} s at "
            f"t {push.time_s.describe()} s, direction {push.direction}, on {push.body}"
        )
        if push.count
        else "none",
    }


CSV_COLUMNS = (
    "index",
    "scenario",
    "run_seed",
    "status",
    "success",
    "tracking_rms_m",
    "tracking_max_m",
    "mass_scale",
    "inertia_scale",
    "com_offset_x_m",
    "com_offset_y_m",
    "com_offset_z_m",
    "wheel_radius_scale",
    "payload_kg",
    "noise_scale",
    "delay_steps",
    "push_impulse_ns",
    "push_time_s",
    "push_direction",
    "wall_s",
    "message",
)


def format_table(agg: dict[str, Any]) -> str:
    """The aggregate as a few terminal lines."""

    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{1e3 * x:.1f}"

    rate = agg["success_rate"]
    lines = [
        f"{agg['campaign']}: {agg['successes']}/{agg['done']} runs succeeded "
        f"({'n/a' if rate is None else f'{100 * rate:.1f} %'}) on the {agg['plant']} plant, "
        f"base seed {agg['base_seed']}",
        f"  {'tracking error [mm]':24s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}",
    ]
    for key, label in (("tracking_rms_m", "RMS after transient"), ("tracking_max_m", "max after transient")):
        p = agg[key]
        lines.append(f"  {label:24s} {mm(p['p50']):>8s} {mm(p['p90']):>8s} {mm(p['p99']):>8s} {mm(p['max']):>8s}")
    if agg["worst"] is not None:
        w = agg["worst"]
        lines.append(
            f"  worst successful run: #{w['index']} (seed {w['run_seed']}), max error {mm(w['tracking_max_m'])} mm"
        )
    if agg["failures"]:
        lines.append(f"  failures ({len(agg['failures'])}):")
        for f in agg["failures"][:20]:
            lines.append(f"    #{f['index']} seed {f['run_seed']}: {f['status']} {f['message']}")
        if len(agg["failures"]) > 20:
            lines.append(f"    ... {len(agg['failures']) - 20} more in summary.json")
    return "\n".join(lines)


def format_markdown(agg: dict[str, Any]) -> str:
    """The aggregate as a markdown report."""

    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{1e3 * x:.1f}"

    rate = agg["success_rate"]
    out = [
        f"# Campaign {agg['campaign']}",
        "",
        f"Plant **{agg['plant']}**, scenarios {', '.join(agg['scenarios'])}, base seed {agg['base_seed']}, "
        f"{agg['done']} of {agg['runs']} runs done.",
        "",
        f"**Success rate: {agg['successes']}/{agg['done']} = {'n/a' if rate is None else f'{100 * rate:.1f} %'}**",
        "",
        "| parameter | distribution |",
        "| --- | --- |",
        *[f"| {k} | {v} |" for k, v in agg["distributions"].items()],
        "",
        "Tracking error of the successful runs after the transient [mm]:",
        "",
        "| | p50 | p90 | p99 | max |",
        "| --- | --- | --- | --- | --- |",
    ]
    for key, label in (("tracking_rms_m", "RMS"), ("tracking_max_m", "max")):
        p = agg[key]
        out.append(f"| {label} | {mm(p['p50'])} | {mm(p['p90'])} | {mm(p['p99'])} | {mm(p['max'])} |")
    if agg["worst"] is not None:
        w = agg["worst"]
        out += [
            "",
            f"Worst successful run: #{w['index']} (seed {w['run_seed']}), max error {mm(w['tracking_max_m'])} mm:",
            "",
            f"    {w['command']}",
        ]
    out += ["", f"Failures: {len(agg['failures'])}", ""]
    if agg["failures"]:
        out += ["| run | seed | status | why | impulse [N·s] | command |", "| --- | --- | --- | --- | --- | --- |"]
        for f in agg["failures"]:
            impulse = (f.get("sampled") or {}).get("push_impulse_ns")
            out.append(
                f"| {f['index']} | {f['run_seed']} | {f['status']} | {f['message']} | "
                f"{'' if impulse is None else f'{impulse:.2f}'} | `{f['command']}` |"
            )
    return "\n".join(out) + "\n"


def write_tables(campaign: Campaign, records: dict[int, dict[str, Any]], agg: dict[str, Any], out: Path) -> list[Path]:
    """results.csv (one row per run), summary.json and results.md, each written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in records.values():
        writer.writerow({**(r.get("sampled") or {}), **{k: r.get(k) for k in CSV_COLUMNS if k in r}})
    paths = [out / "results.csv", out / "summary.json", out / "results.md"]
    write_text_atomic(paths[0], buf.getvalue())
    write_json_atomic(paths[1], agg)
    write_text_atomic(paths[2], format_markdown(agg))
    return paths


def deterministic_view(record: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock field, for comparing runs across executors."""
    return {k: v for k, v in record.items() if k != "wall_s"}


__all__ = [
    "Campaign",
    "CampaignResult",
    "Distribution",
    "RunSpec",
    "execute_run",
    "load_campaign",
    "run_campaign",
    "sample_run",
]
