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
    controller_model = "nominal"      # "plant": each run's controller gets its plant's own model (an oracle)
    duration = 6.0                    # [s] overrides the scenarios' (optional)
    transient = 2.0                   # [s] excluded from the tracking metrics (optional)
    max_tracking_error = 0.3          # [m] success also needs max error after the transient ≤ this (optional)

    [criterion]                       # replaces the scenarios' acceptance criterion (optional)
    kind = "rms"                      # success = status ok: this criterion met and no fall
    bound = 0.02

    # each value: a number, { uniform = [lo, hi] }, { normal = std, mean = m } or { choice = [...] }
    [mismatch]
    mass_scale = { uniform = [0.8, 1.2] }
    inertia_scale = { uniform = [0.8, 1.2] }
    com_offset = { normal = 0.005 }   # [m] each of x, y, z (or a list of 3 distributions)
    wheel_radius_scale = 1.0
    wheel_damping = { uniform = [0.0, 2.0] }   # [N·m·s/rad] the plant adds on each wheel (optional)
    wheel_friction = { uniform = [0.0, 1.0] }  # [N·m] Coulomb, the same
    arm_friction_share = 0.1          # each arm joint gets this x the run's wheel values (drawn: none)
    # or arm_damping = ..., arm_friction = ... (distributions of their own; not with the share)
    friction_known = false            # true: the drawn friction is in the robot's URDF, the controller models it

    [payload]
    mass = { uniform = [0.0, 0.5] }   # [kg]
    frame = "right"

    [sensing]
    noise = 1.0                       # scale of the default standard deviations
    delay_steps = { choice = [0, 1] }
    latency_known = false             # true: each run's controller is told its drawn delay ([mpc] latency_steps)
    dropout = 0.0                     # chance that a measurement is lost (drawn last; optional)

    [push]
    count = 1                         # pushes per run
    impulse = { uniform = [0.0, 5.0] }   # [N·s]
    duration = 0.1                    # [s]; the force is impulse / duration
    time = { uniform = [1.0, 4.0] }   # [s]
    direction = "random"              # random world angle; "forward_backward"; "any" (of the four); or one of them
    body = "body"

    [estimator]
    friction = true                   # each run's estimator also estimates joint damping/friction (optional)
    velocity_noise = 0.01             # each run's estimator knows the sensor's velocity noise σ_ν (optional)
    observer = true                   # each run's estimator filters ν with the model (wipmpc.ismpc.observer; optional)
    adaptation = true                 # each run's inertial adaptation on/off (wipmpc.ismpc.adaptation; optional)
    identify_delay = true             # each run's estimator identifies an untold latency (latency_id; optional)

The joint friction is drawn after everything else (and its draws are skipped when constant), so
a campaign without it draws what it drew before and keeps its fingerprint.
Normal samples are clipped to the valid range (scales > 0, masses, impulses and times ≥ 0).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.criterion import Criterion, criterion_from_table
from wipmpc.disturbances import DIRECTIONS
from wipmpc.plants import PLANTS
from wipmpc.scenarios import checks as ck
from wipmpc.scenarios.schema import CONTROLLER_MODELS

PUSH_DIRECTIONS = ("random", "forward_backward", "any", *DIRECTIONS)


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
    body: str = "body"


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
            to stay below this [m]; None: status ok (the scenario's criterion met, no fall) is success.
        mass_scale, inertia_scale, wheel_radius_scale: Distributions of the mismatch factors.
        com_offset: Distributions of the body CoM shift x, y, z [m].
        payload_mass: Distribution of the hand payload [kg]; payload_frame: where.
        noise_scale: Distribution of the scale of the default sensor noise.
        delay_steps: Distribution of the measurement delay [steps] (rounded).
        latency_known: Whether each run's controller knows its drawn delay and compensates it
            (``latency_steps`` = the delay, :mod:`wipmpc.ismpc.latency`); else it is not told.
        dropout: Distribution of the chance that a measurement is lost (``[disturbances] dropout``),
            drawn after everything else.
        push: The push distribution.
        wheel_damping, wheel_friction: Distributions of the viscous [N·m·s/rad] and Coulomb [N·m]
            friction the plant adds on each wheel joint (the controller does not know it).
        arm_damping, arm_friction: The same on each joint of q_a (ignored with ``arm_friction_share``).
        arm_friction_share: The arm joints get this times the run's drawn wheel values, or None:
            their own distributions.
        friction_known: Whether the drawn joint friction is the robot's URDF's (``<dynamics>`` of a
            copy, :func:`wipmpc.run.with_urdf_friction`): both plants apply it and the controller
            models it; else only the plant has it.
        estimate_friction: The ``[estimator] friction`` of every run, or None for the scenario's.
        observer: The ``[estimator] observer`` of every run (the state observer), or None for the scenario's.
        adaptation: The ``[estimator.adaptation] enabled`` of every run, or None for the scenario's.
        identify_delay: The ``[estimator] identify_delay`` of every run, or None for the scenario's.
        velocity_noise: The ``[estimator] velocity_noise`` of every run (the sensor's σ_ν, known to
            the estimator), or None for the scenario's.
        controller_model: "nominal" (the robot file's model) or "plant": every run's controller gets
            its plant's own model, mismatch, payload and friction included (``[mpc] controller_model``,
            :func:`wipmpc.problem.plant_model`): the same draws with a perfect estimate, to tell the
            failures the model error causes from those it does not.
        fingerprint: Hash of everything that determines run i (not ``runs``), to refuse resuming
            into a results folder of another campaign.
    """

    name: str
    source: Path
    scenarios: tuple[str, ...]
    runs: int
    seed: int
    plant: str = "reduced"
    controller_model: str = "nominal"
    duration_s: float | None = None
    transient_s: float | None = None
    max_tracking_error_m: float | None = None
    criterion: Criterion | None = None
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
    latency_known: bool = False
    dropout: Distribution = field(default_factory=lambda: constant(0.0))
    push: PushDistribution = field(default_factory=PushDistribution)
    wheel_damping: Distribution = field(default_factory=lambda: constant(0.0))
    wheel_friction: Distribution = field(default_factory=lambda: constant(0.0))
    arm_damping: Distribution = field(default_factory=lambda: constant(0.0))
    arm_friction: Distribution = field(default_factory=lambda: constant(0.0))
    arm_friction_share: float | None = None
    friction_known: bool = False
    estimate_friction: bool | None = None
    velocity_noise: float | None = None
    observer: bool | None = None
    adaptation: bool | None = None
    identify_delay: bool | None = None
    fingerprint: str = ""

    @property
    def draws_joint_friction(self) -> bool:
        """Whether runs get extra joint friction (the campaigns from before the keys do not)."""
        dists = (self.wheel_damping, self.wheel_friction, self.arm_damping, self.arm_friction)
        return any(d.kind != "constant" or d.a != 0.0 for d in dists)


def load_campaign(path: str | Path) -> Campaign:
    """Reads and validates a campaign file.

    Raises:
        ConfigError: The file is unreadable or a key is missing, unknown or out of range (one line
            naming the file and key).
    """
    from wipmpc.scenarios.table import read_toml

    path = Path(path)
    return campaign_from_dict(read_toml(path, "campaign file"), path)


def _distribution(
    tab: Any,
    key: str,
    default: float,
    *,
    minimum: float = -math.inf,
    strict: bool = False,
    maximum: float = math.inf,
    integer: bool = False,
) -> Distribution:
    """A distribution key: a number or one of {uniform, normal, choice}.

    Values must be ≥ (or >, ``strict``) minimum and ≤ maximum; ``integer``: whole numbers only (a
    constant or a choice), never rounded.
    """
    from wipmpc.scenarios.schema import Table

    raw = tab.get(key, default)

    def check(value: float, what: str) -> None:
        if value < minimum or (strict and value == minimum):
            raise tab.error(key, f"{what} must be {'>' if strict else '≥'} {minimum:g}, got {value!r}")
        if value > maximum:
            raise tab.error(key, f"{what} must be ≤ {maximum:g}, got {value!r}")
        if integer and not float(value).is_integer():
            raise tab.error(key, f"{what} must be a whole number, got {value!r} (it is never rounded)")

    if not isinstance(raw, dict):
        value = tab.number(key, default)
        check(value, "the value")
        return Distribution("constant", value, minimum=minimum)
    sub = Table(raw, tab.where, f"{tab.name}.{key}" if tab.name else key)
    kinds = [k for k in ("uniform", "normal", "choice") if k in raw]
    if len(kinds) != 1:
        raise tab.error(key, "needs exactly one of uniform = [lo, hi], normal = std (and mean), choice = [...]")
    kind = kinds[0]
    if integer and kind in ("uniform", "normal"):
        raise tab.error(key, f"takes whole numbers: a number or {{ choice = [...] }}, not {kind} (never rounded)")
    floor = minimum + (1e-6 if strict else 0.0)
    if kind == "uniform":
        lo, hi = sub.numbers("uniform", size=2, allow_scalar=False)
        if lo > hi:
            raise sub.error("uniform", f"needs lo ≤ hi, got [{lo:g}, {hi:g}]")
        check(lo, "the lower bound")
        check(hi, "the upper bound")
        dist = Distribution("uniform", lo, hi, minimum=floor)
    elif kind == "normal":
        std = sub.number("normal", nonnegative=True)
        mean = sub.number("mean", default)
        check(mean, "the mean")
        if std > maximum - minimum or mean + 4 * std > maximum:
            raise sub.error("normal", f"mean + 4 std = {mean + 4 * std:g} must be ≤ {maximum:g}")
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
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise top.error("name", f"{name!r} must be a plain file name (it names the results folder out/campaign-NAME)")
    top.string("description", "")
    scen = top.get("scenarios", None)
    if scen is None:
        scen = [top.string("scenario")]
    elif isinstance(scen, str):
        scen = [scen]
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
        raise top.error("scenarios", f"must be a non-empty list of scenario names or paths, got {scen!r}")
    scenarios = tuple(_resolve_scenario(s, path, top) for s in scen)
    runs = ck.bounded(top, "runs", None, 1, 1e6, "a million runs is days of computation", positive=True, integer=True)
    seed = ck.bounded(top, "seed", 0, 0, ck.MAX_SEED, "a 64-bit seed", nonnegative=True, integer=True)
    plant = top.string("plant", "reduced", choices=tuple(PLANTS))
    controller_model = top.string("controller_model", "nominal", choices=CONTROLLER_MODELS)
    duration = ck.bounded(top, "duration", None, 0, 1e7, "more than 100 days", positive=True)
    transient = ck.bounded(top, "transient", None, 0, 1e7, "more than 100 days", nonnegative=True)
    if duration is not None and transient is not None and transient >= duration:
        raise top.error("transient", f"{transient:g} s must be shorter than duration = {duration:g} s")
    max_err = ck.bounded(top, "max_tracking_error", None, 0, ck.MAX_LENGTH, "beyond any floor", positive=True)
    criterion = criterion_from_table(top.table("criterion"), None)

    mm = top.table("mismatch")
    mass_scale = _distribution(mm, "mass_scale", 1.0, minimum=0.0, strict=True, maximum=ck.MAX_SCALE)
    inertia_scale = _distribution(mm, "inertia_scale", 1.0, minimum=0.0, strict=True, maximum=ck.MAX_SCALE)
    wheel_radius_scale = _distribution(mm, "wheel_radius_scale", 1.0, minimum=0.0, strict=True, maximum=ck.MAX_SCALE)
    if isinstance(mm.raw.get("com_offset"), list):
        items = mm.raw["com_offset"]
        if len(items) != 3:
            raise mm.error("com_offset", f"needs 3 distributions (x, y, z), got {len(items)}")
        mm.get("com_offset")
        com = tuple(
            _distribution(Table({"xyz"[k]: v}, where, "mismatch.com_offset"), "xyz"[k], 0.0, minimum=-1, maximum=1)
            for k, v in enumerate(items)
        )
    else:
        one = _distribution(mm, "com_offset", 0.0, minimum=-1.0, maximum=1.0)
        com = (one, one, one)
    from wipmpc.disturbances import MAX_JOINT_DAMPING, MAX_JOINT_FRICTION

    joint = {
        key: _distribution(mm, key, 0.0, minimum=0.0, maximum=hi)
        for key, hi in (
            ("wheel_damping", MAX_JOINT_DAMPING),
            ("wheel_friction", MAX_JOINT_FRICTION),
            ("arm_damping", MAX_JOINT_DAMPING),
            ("arm_friction", MAX_JOINT_FRICTION),
        )
    }
    share = ck.bounded(mm, "arm_friction_share", None, 0, 1e3, "a factor on the wheel values", nonnegative=True)
    if share is not None and (mm.has("arm_damping") or mm.has("arm_friction")):
        raise mm.error("arm_friction_share", "give arm_friction_share or arm_damping/arm_friction, not both")
    friction_known = mm.boolean("friction_known", False)
    mm.finish()

    pl = top.table("payload")
    payload_mass = _distribution(pl, "mass", 0.0, minimum=0.0, maximum=ck.MAX_MASS)
    payload_frame = pl.string("frame", "right")
    pl.finish()

    se = top.table("sensing")
    noise_scale = _distribution(se, "noise", 0.0, minimum=0.0, maximum=ck.MAX_SCALE)
    delay_steps = _distribution(se, "delay_steps", 0.0, minimum=0.0, maximum=ck.MAX_DELAY_STEPS, integer=True)
    latency_known = se.boolean("latency_known", False)
    dropout = _distribution(se, "dropout", 0.0, minimum=0.0, maximum=0.99)
    se.finish()

    pu = top.table("push")
    push = PushDistribution(
        count=ck.bounded(pu, "count", 1 if pu.raw else 0, 0, 100, "pushes per run", nonnegative=True, integer=True),
        impulse_ns=_distribution(pu, "impulse", 0.0, minimum=0.0, maximum=1e4),
        duration_s=_distribution(pu, "duration", 0.1, minimum=0.0, strict=True, maximum=1e4),
        time_s=_distribution(pu, "time", 1.0, minimum=0.0, maximum=1e7),
        direction=pu.string("direction", "random", choices=PUSH_DIRECTIONS),
        body=pu.string("body", "body"),
    )
    pu.finish()
    es = top.table("estimator")
    estimate_friction = es.boolean("friction") if es.has("friction") else None
    velocity_noise = es.number("velocity_noise", positive=True) if es.has("velocity_noise") else None
    observer = es.boolean("observer") if es.has("observer") else None
    adaptation = es.boolean("adaptation") if es.has("adaptation") else None
    identify_delay = es.boolean("identify_delay") if es.has("identify_delay") else None
    es.finish()
    top.finish()

    campaign = Campaign(
        name=name,
        source=path,
        scenarios=scenarios,
        runs=runs,
        seed=seed,
        plant=plant,
        controller_model=controller_model,
        duration_s=duration,
        transient_s=transient,
        max_tracking_error_m=max_err,
        criterion=criterion,
        mass_scale=mass_scale,
        inertia_scale=inertia_scale,
        com_offset=com,  # type: ignore[arg-type]
        wheel_radius_scale=wheel_radius_scale,
        payload_mass=payload_mass,
        payload_frame=payload_frame,
        noise_scale=noise_scale,
        delay_steps=delay_steps,
        latency_known=latency_known,
        dropout=dropout,
        push=push,
        arm_friction_share=share,
        friction_known=friction_known,
        estimate_friction=estimate_friction,
        velocity_noise=velocity_noise,
        observer=observer,
        adaptation=adaptation,
        identify_delay=identify_delay,
        wheel_damping=joint["wheel_damping"],
        wheel_friction=joint["wheel_friction"],
        arm_damping=joint["arm_damping"],
        arm_friction=joint["arm_friction"],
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
    if not c.latency_known:  # the campaigns from before the key keep their fingerprint
        del parts["latency_known"]
    if c.dropout.kind == "constant" and c.dropout.a == 0.0:
        del parts["dropout"]
    if not c.draws_joint_friction and c.arm_friction_share is None:  # the same for the joint friction
        for key in ("wheel_damping", "wheel_friction", "arm_damping", "arm_friction", "arm_friction_share"):
            del parts[key]
    if not c.friction_known:  # the campaigns from before the key keep their fingerprint
        del parts["friction_known"]
    if c.controller_model == "nominal":  # the same
        del parts["controller_model"]
    if c.estimate_friction is None:
        del parts["estimate_friction"]
    if c.velocity_noise is None:
        del parts["velocity_noise"]
    if c.observer is None:  # the campaigns from before the key keep their fingerprint
        del parts["observer"]
    if c.adaptation is None:
        del parts["adaptation"]
    if c.identify_delay is None:
        del parts["identify_delay"]
    texts = [resolve_scenario(s).read_text() for s in c.scenarios]
    blob = json.dumps({"campaign": parts, "scenarios": texts}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
