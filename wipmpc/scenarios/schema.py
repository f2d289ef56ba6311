"""Scenario files (TOML) -> validated frozen dataclasses; every error names the file and key.

A scenario is data: robot, task, reference, weights, horizon, δ, duration, initial state and the
transient used by the metrics. See ``wipmpc/scenarios/data/*.toml`` for commented examples.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wipmpc.disturbances import Disturbances, disturbances_from_table
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.ismpc.estimator import EstimatorConfig
from wipmpc.references import REFERENCE_TYPES
from wipmpc.scenarios.estimator_schema import estimator_from_table

SCENARIO_DIR = Path(__file__).parent / "data"
TASK_TYPES = ("navigation", "hand_position")
PLANTS = ("reduced", "mujoco")


class Table:
    """A TOML table being read: records which keys were used so unknown ones are reported."""

    def __init__(self, raw: Any, where: str, name: str) -> None:
        if not isinstance(raw, dict):
            raise ConfigError(where, f"[{name}] must be a table")
        self.raw = raw
        self.where = where
        self.name = name
        self.used: set[str] = set()

    def _loc(self, key: str) -> str:
        return f"{self.where}: [{self.name}] {key}" if self.name else f"{self.where}: {key}"

    def error(self, key: str, what: str) -> ConfigError:
        """A ConfigError located at this table's key."""
        loc = self._loc(key)
        file, _, rest = loc.partition(": ")
        return ConfigError(file, f"{rest}: {what}")

    def has(self, key: str) -> bool:
        """Whether the key is present."""
        return key in self.raw

    def get(self, key: str, default: Any = dataclasses.MISSING) -> Any:
        """The raw value; missing keys without a default are an error."""
        self.used.add(key)
        if key not in self.raw:
            if default is dataclasses.MISSING:
                raise self.error(key, "missing key")
            return default
        return self.raw[key]

    def number(
        self,
        key: str,
        default: Any = dataclasses.MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        integer: bool = False,
    ) -> Any:
        """A finite number, optionally > 0, ≥ 0 or integral."""
        value = self.get(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(key, f"must be a number, got {value!r}")
        if integer and not float(value).is_integer():
            raise self.error(key, f"must be a whole number, got {value!r}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if nonnegative and value < 0:
            raise self.error(key, f"must be ≥ 0, got {value!r}")
        return int(value) if integer else float(value)

    def numbers(
        self,
        key: str,
        default: Any = dataclasses.MISSING,
        *,
        size: int | None = None,
        positive: bool = False,
        nonnegative: bool = False,
        allow_scalar: bool = True,
    ) -> Any:
        """A number or a list of numbers (of a given size)."""
        value = self.get(key, default)
        if value is None:
            return None
        items = value if isinstance(value, list) else [value]
        if not isinstance(value, list) and not allow_scalar:
            raise self.error(key, f"must be a list of numbers, got {value!r}")
        for item in items:
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                raise self.error(key, f"must be a number or a list of numbers, got {value!r}")
            if positive and item <= 0:
                raise self.error(key, f"entries must be > 0, got {value!r}")
            if nonnegative and item < 0:
                raise self.error(key, f"entries must be ≥ 0, got {value!r}")
        if isinstance(value, list) and size is not None and len(value) != size:
            raise self.error(key, f"needs {size} entries, got {len(value)}")
        return [float(v) for v in value] if isinstance(value, list) else float(value)

    def string(self, key: str, default: Any = dataclasses.MISSING, choices: tuple[str, ...] | None = None) -> Any:
        """A string, optionally one of ``choices``."""
        value = self.get(key, default)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"'{value}' is not one of: {', '.join(choices)}")
        return value

    def boolean(self, key: str, default: Any = dataclasses.MISSING) -> Any:
        """A true/false value."""
        value = self.get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {value!r}")
        return value

    def table(self, key: str, required: bool = False) -> Table:
        """A sub-table (empty when absent and not required)."""
        if required and key not in self.raw:
            name = f"{self.name}.{key}" if self.name else key
            return_error = ConfigError(self.where, f"[{name}]: missing table")
            raise return_error
        self.used.add(key)
        name = f"{self.name}.{key}" if self.name else key
        return Table(self.raw.get(key, {}), self.where, name)

    def finish(self) -> None:
        """Rejects keys that were never read."""
        unknown = sorted(set(self.raw) - self.used)
        if unknown:
            valid = ", ".join(sorted(self.used)) or "(none)"
            raise self.error(unknown[0], f"unknown key; valid here: {valid}")


@dataclass(frozen=True)
class TaskSpec:
    """Task of eq. (7): ``navigation`` (displacement d [m]) or ``hand_position`` (frame)."""

    type: str
    d: float = 0.2
    frame: str = "right"


@dataclass(frozen=True)
class ReferenceSpec:
    """Reference trajectory type and its parameters (see :mod:`wipmpc.references`)."""

    type: str
    params: dict[str, Any]


@dataclass(frozen=True)
class MPCSpec:
    """Horizon N, δ [s], gain K, weights (diagonals or scalars), stability switch, solver.

    ``W_pitch`` (``[weights] W_pitch``, default 0: the paper's cost) weighs an optional pitch
    regulation Σ ‖η^{k+i} − η*‖² along the horizon, for baselines (:mod:`wipmpc.ismpc.pitch_cost`).
    """

    horizon: int = 25
    dt: float = 0.02
    K: Any = 1.0
    W_r: Any = 1.0
    W_u: Any = 1.0
    W_p: Any = 1.0
    W_v: Any = 1.0
    q_a_preferred: Any = 0.0
    stability_constraint: bool = True
    solver: str = "daqp"
    formulation: str = "condensed"
    W_pitch: float = 0.0


@dataclass(frozen=True)
class SimulationSpec:
    """Duration [s], transient excluded from the metrics [s], fall threshold on |φ| [rad], plant."""

    duration: float = 10.0
    transient: float = 5.0
    fall_pitch: float = 1.0
    plant: str = "reduced"
    substep: float = 0.005


@dataclass(frozen=True)
class InitialStateSpec:
    """Initial x, y [m], θ [rad], arm posture q_a [rad], pitch φ [rad] or None for φ*, velocities ν."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    phi: float | None = None
    q_a: tuple[float, ...] | None = None
    nu: tuple[float, ...] | None = None


@dataclass(frozen=True)
class StateLimitsSpec:
    """Soft state limits: overrides of the URDF's joint and velocity limits (None: from the URDF)."""

    enabled: bool = True
    q_a_lower: tuple[float, ...] | None = None
    q_a_upper: tuple[float, ...] | None = None
    v_a_max: tuple[float, ...] | None = None
    v_max: float | None = None
    omega_max: float | None = None
    slack_linear: float = 1e4
    slack_quadratic: float = 1e3


@dataclass(frozen=True)
class Scenario:
    """A validated scenario file."""

    name: str
    description: str
    source: Path
    robot: str
    task: TaskSpec
    reference: ReferenceSpec
    mpc: MPCSpec
    simulation: SimulationSpec
    initial_state: InitialStateSpec
    state_limits: StateLimitsSpec = StateLimitsSpec()
    disturbances: Disturbances = field(default_factory=Disturbances)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    def with_overrides(self, **sections: dict[str, Any]) -> Scenario:
        """A copy with fields of the mpc / simulation sections replaced, e.g. ``mpc={"horizon": 50}``."""
        changes: dict[str, Any] = {}
        for section, values in sections.items():
            if values:
                changes[section] = dataclasses.replace(getattr(self, section), **values)
        return dataclasses.replace(self, **changes)


def builtin_scenarios() -> list[str]:
    """Names of the scenario files shipped with wipmpc."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve_scenario(name_or_path: str) -> Path:
    """Path of a built-in scenario name or of a scenario file."""
    if name_or_path in builtin_scenarios():
        return SCENARIO_DIR / f"{name_or_path}.toml"
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(str(path), "no such scenario file")
        return path
    raise UnknownNameError("scenario", name_or_path, builtin_scenarios() + ["<path to a .toml file>"])


def load_scenario(name_or_path: str) -> Scenario:
    """Reads and validates a scenario file (or built-in name)."""
    path = resolve_scenario(name_or_path)
    where = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(where, f"cannot read ({e.strerror})") from e
    except UnicodeDecodeError as e:
        raise ConfigError(where, "not a text file") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(where, f"malformed TOML ({e})") from e
    return scenario_from_dict(raw, path)


def _reference(tab: Table) -> ReferenceSpec:
    kind = tab.string("type", choices=tuple(REFERENCE_TYPES))
    cls = REFERENCE_TYPES[kind]
    params: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or not tab.has(f.name):
            continue
        if f.name == "normal":
            params[f.name] = tab.string(f.name, choices=("x", "y", "z"))
        elif isinstance(f.default, tuple):
            params[f.name] = tuple(tab.numbers(f.name, allow_scalar=False))
        else:
            params[f.name] = tab.number(f.name)
    for key in ("wavelength", "radius"):
        if key in params and params[key] <= 0:
            raise tab.error(key, f"must be > 0, got {params[key]}")
    if "period" in params and params["period"] == 0:
        raise tab.error("period", "must be nonzero")
    if kind == "sine" and "start" in params and len(params["start"]) != 2:
        raise tab.error("start", "needs 2 entries (x0, y0)")
    if kind == "helix" and "center" in params and len(params["center"]) != 2:
        raise tab.error("center", "needs 2 entries (x, y) of the vertical axis")
    for key in ("center", "target"):
        if key in params and len(params[key]) not in (2, 3):
            raise tab.error(key, "needs 2 (ground) or 3 (hand) entries")
    if kind == "line":
        for key in ("start", "velocity"):
            if key not in params:
                raise tab.error(key, "missing key")
        n = len(params["start"])
        if n not in (2, 3):
            raise tab.error("start", "needs 2 (ground) or 3 (hand) entries")
        for key in ("velocity", "amplitude"):
            if key in params and len(params[key]) != n:
                raise tab.error(key, f"needs {n} entries, as many as start")
    tab.finish()
    return ReferenceSpec(type=kind, params=params)


def scenario_from_dict(raw: dict[str, Any], path: Path) -> Scenario:
    """Validates a parsed scenario file."""
    where = str(path)
    top = Table(raw, where, "")
    name = top.string("name", path.stem)
    description = top.string("description", "")

    rob = top.table("robot", required=True)
    robot = rob.string("description")
    rob.finish()

    t = top.table("task", required=True)
    kind = t.string("type", choices=TASK_TYPES)
    if kind == "navigation":
        d = t.number("d", 0.2)
        if d == 0:
            raise t.error("d", "must be nonzero (J(q) loses rank at d = 0, footnote 1)")
        task = TaskSpec(type=kind, d=d)
    else:
        task = TaskSpec(type=kind, frame=t.string("frame", "right"))
    t.finish()

    reference = _reference(top.table("reference", required=True))

    m = top.table("mpc")
    w = top.table("weights")
    mpc = MPCSpec(
        horizon=m.number("horizon", 25, positive=True, integer=True),
        dt=m.number("dt", 0.02, positive=True),
        K=m.numbers("K", 1.0, positive=True),
        stability_constraint=m.boolean("stability_constraint", True),
        solver=m.string("solver", "daqp"),
        formulation=m.string("formulation", "condensed", choices=("condensed", "sparse")),
        W_r=w.numbers("W_r", 1.0, nonnegative=True),
        W_u=w.numbers("W_u", 1.0, positive=True),
        W_p=w.numbers("W_p", 1.0, nonnegative=True),
        W_v=w.numbers("W_v", 1.0, nonnegative=True),
        q_a_preferred=w.numbers("q_a_preferred", 0.0),
        W_pitch=w.number("W_pitch", 0.0, nonnegative=True),
    )
    m.finish()
    w.finish()

    s = top.table("simulation")
    sim = SimulationSpec(
        duration=s.number("duration", 10.0, positive=True),
        transient=s.number("transient", 5.0, nonnegative=True),
        fall_pitch=s.number("fall_pitch", 1.0, positive=True),
        plant=s.string("plant", "reduced", choices=PLANTS),
        substep=s.number("substep", 0.005, positive=True),
    )
    s.finish()

    i = top.table("initial_state")
    phi = i.get("phi", "equilibrium")
    if phi != "equilibrium":
        phi = i.number("phi")
    q_a = i.numbers("q_a", None, allow_scalar=False)
    nu = i.numbers("nu", None, allow_scalar=False)
    init = InitialStateSpec(
        x=i.number("x", 0.0),
        y=i.number("y", 0.0),
        theta=i.number("theta", 0.0),
        phi=None if phi == "equilibrium" else float(phi),
        q_a=None if q_a is None else tuple(q_a),
        nu=None if nu is None else tuple(nu),
    )
    i.finish()

    sl = top.table("state_limits")

    def opt_tuple(key: str, **kw: Any) -> tuple[float, ...] | None:
        value = sl.numbers(key, None, allow_scalar=False, **kw)
        return None if value is None else tuple(value)

    limits = StateLimitsSpec(
        enabled=sl.boolean("enabled", True),
        q_a_lower=opt_tuple("q_a_lower"),
        q_a_upper=opt_tuple("q_a_upper"),
        v_a_max=opt_tuple("v_a_max", positive=True),
        v_max=sl.number("v_max", None, positive=True),
        omega_max=sl.number("omega_max", None, positive=True),
        slack_linear=sl.number("slack_linear", 1e4, positive=True),
        slack_quadratic=sl.number("slack_quadratic", 1e3, positive=True),
    )
    if limits.q_a_lower and limits.q_a_upper and len(limits.q_a_lower) == len(limits.q_a_upper):
        for k, (lo, hi) in enumerate(zip(limits.q_a_lower, limits.q_a_upper)):
            if lo >= hi:
                raise sl.error("q_a_lower", f"entry {k} ({lo}) must be below q_a_upper ({hi})")
    sl.finish()

    disturbances = disturbances_from_table(top.table("disturbances"))
    estimator = estimator_from_table(top.table("estimator"))

    top.finish()
    return Scenario(
        name=name,
        description=description,
        source=path,
        robot=robot,
        task=task,
        reference=reference,
        mpc=mpc,
        simulation=sim,
        initial_state=init,
        state_limits=limits,
        disturbances=disturbances,
        estimator=estimator,
    )
