"""Scenario files (TOML) -> validated frozen dataclasses; every error names the file and key.

A scenario is data: robot, task, reference, weights, horizon, δ, duration, initial state and the
transient used by the metrics. See ``wipmpc/scenarios/data/*.toml`` for commented examples.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wipmpc.criterion import Criterion, criterion_from_table, default_criterion
from wipmpc.disturbances import Disturbances
from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.ismpc.estimator import EstimatorConfig
from wipmpc.ismpc.measurement import DEFAULT_DROPOUT_STEPS
from wipmpc.plants import PLANTS
from wipmpc.references import REFERENCE_TYPES
from wipmpc.scenarios import checks as ck
from wipmpc.scenarios.disturbances_schema import disturbances_from_table
from wipmpc.scenarios.estimator_schema import estimator_from_table
from wipmpc.scenarios.table import Table, read_toml
from wipmpc.tasks import TASKS

SCENARIO_DIR = Path(__file__).parent / "data"
FALL_WHY = "below it noise or the static pitch alone end the run; beyond π/2 the body lies on the floor"
WEIGHT_WHY = "a larger weight makes the QP too ill-conditioned"
DT_WHY = "from 100 times finer than the plants' 1-5 ms steps to 1 s, too slow to balance"


@dataclass(frozen=True)
class TaskSpec:
    """Task of eq. (7): a registered task type (:data:`wipmpc.tasks.TASKS`) and its parameters.

    The built-in types are ``navigation`` (displacement ``d`` [m]) and ``hand_position`` (``frame``).
    """

    type: str
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def d(self) -> float:
        """The navigation task's displacement d [m] (0.2 when not given)."""
        return float(self.params.get("d", 0.2))

    @property
    def frame(self) -> str:
        """The hand-position task's frame ("right" when not given)."""
        return str(self.params.get("frame", "right"))


@dataclass(frozen=True)
class ReferenceSpec:
    """Reference trajectory type and its parameters (see :mod:`wipmpc.references`)."""

    type: str
    params: dict[str, Any]


CONTROLLER_MODELS = ("nominal", "plant")  # [mpc] controller_model


@dataclass(frozen=True)
class MPCSpec:
    """Horizon N, δ [s], gain K, weights (diagonals or scalars), stability switch, solver.

    ``W_pitch`` (``[weights] W_pitch``, default 0: the paper's cost) weighs an optional pitch
    regulation Σ ‖η^{k+i} − η*‖² along the horizon, for baselines (:mod:`wipmpc.ismpc.pitch_cost`).
    """

    horizon: int = 25
    dt: float = 0.02
    # δ_p [s] of a prediction stage; None: the robot's (wipmpc.ismpc.defaults.default_stage_dt: a
    # preview of 3.5 / λ_u*, 0.036 s on ALTER-EGO as the shipped files set it, within [δ, 10 δ]).
    stage_dt: float | None = None
    K: Any = 1.0
    # The cost's weights; None: the paper's of Sect. V for the task and robot (wipmpc.ismpc.defaults)
    W_r: Any = None
    W_u: Any = None
    W_p: Any = None
    W_v: Any = None
    q_a_preferred: Any = 0.0
    stability_constraint: bool = True
    solver: str = "daqp"
    formulation: str = "condensed"
    W_pitch: float = 0.0
    reference_speed: float | None = None  # [m/s] bound on ṙ_r (16); None: the robot's default, 0: none
    reference_accel: float | None = None  # [m/s²] bound on its change along the horizon; as above
    trust_region: float | None = None  # ρ of ρ ‖U − Ū‖²_{W_u}; None: the default
    trust_region_adaptive: bool = True  # ρ adapts up to trust_region (else fixed)
    heading_weight: float | None = None  # W_θ of the heading-aware term; None: the default, 0: off
    heading_linearization: bool = True  # J(q)ν of L_r linearized in θ too (docs/LARGE_MOTIONS.md)
    step_budget_ms: float | None = None  # CPU time per step [ms]; None: δ/2, 0: none
    solver_iterations: int | None = None  # QP iteration limit; None: the default
    latency_steps: int = 0  # the known measurement latency [control steps] (wipmpc.ismpc.latency)
    dropout_steps: int = DEFAULT_DROPOUT_STEPS  # lost measurements bridged in a row (wipmpc.ismpc.measurement)
    torque_configuration: bool | None = None  # rows (15) in the state; None: with modelled friction or an arm task
    posture_margin: float | None = None  # μ of wipmpc.ismpc.posture (0: off); None: 0.7 on tasks that move the arms
    pitch_coupling: bool | None = None  # eq. (9) linearized in (q_a, v, ω, v_a); None: with modelled friction
    reference_feedforward: bool | None = None  # L_u about the base inputs ṙ_d needs; None: on for ground tasks
    held_torque: str = "friction"  # eq. (17)'s friction at the step's middle; "midpoint": all of it; "start": x^k
    controller_model: str = "nominal"  # the robot file's model; "plant": the plant's own (wipmpc.problem.plant_model)
    joint_stops: bool | None = None  # arm limits are stops that carry load (wipmpc.ismpc.joint_stops); None: on MuJoCo


@dataclass(frozen=True)
class SimulationSpec:
    """Duration [s], transient excluded from the metrics [s], fall threshold on |φ| [rad], plant.

    ``prepare``: the loop calls the controller's ``prepare()`` after each step, as a real-time
    loop does while it waits for the next state (the same torques to rounding, each step's
    feedback shorter; :mod:`wipmpc.ismpc.preparation`).
    """

    duration: float = 10.0
    transient: float = 5.0
    fall_pitch: float = 1.0
    plant: str = "reduced"
    substep: float = 0.005
    max_steps: int = ck.MAX_STEPS
    prepare: bool = False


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
    criterion: Criterion | None = None
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    def acceptance(self) -> Criterion:
        """The ``[criterion]`` of the file, or the default of its task and reference."""
        return self.criterion or default_criterion(self.task.type, self.reference.type)

    #: Who set a value other than the file ("mpc.horizon" -> "--horizon"), for messages.
    origins: dict[str, str] = field(default_factory=dict, compare=False)

    def with_overrides(self, **sections: dict[str, Any]) -> Scenario:
        """A copy with fields of the mpc / simulation sections replaced, e.g. ``mpc={"horizon": 50}``."""
        changes: dict[str, Any] = {}
        origins = dict(self.origins)
        for section, values in sections.items():
            if values:
                changes[section] = dataclasses.replace(getattr(self, section), **values)
                origins.update({f"{section}.{key}": ck.OVERRIDE for key in values if f"{section}.{key}" not in origins})
        return dataclasses.replace(self, **changes, origins=origins)


def builtin_scenarios() -> list[str]:
    """Names of the scenario files shipped with wipmpc."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve_scenario(name_or_path: str) -> Path:
    """Path of a built-in scenario name or of a scenario file."""
    if name_or_path in builtin_scenarios():
        return SCENARIO_DIR / f"{name_or_path}.toml"
    path = Path(name_or_path)
    if not name_or_path.strip():
        raise ConfigError("SCENARIO", "empty scenario name; give a built-in name (see `wipmpc list`) or a .toml file")
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(str(path), "no such scenario file")
        return path
    raise UnknownNameError("scenario", name_or_path, builtin_scenarios() + ["<path to a .toml file>"])


def load_scenario(name_or_path: str) -> Scenario:
    """Reads and validates a scenario file (or built-in name)."""
    path = resolve_scenario(name_or_path)
    return scenario_from_dict(read_toml(path, "scenario file"), path)


def _reference(tab: Table) -> ReferenceSpec:
    kind = tab.string("type", choices=tuple(REFERENCE_TYPES))
    cls = REFERENCE_TYPES[kind]
    params: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]  # registered references are dataclasses
        if not f.init or not tab.has(f.name):
            continue
        if f.name == "normal":
            params[f.name] = tab.string(f.name, choices=("x", "y", "z"))
        elif isinstance(f.default, str):
            params[f.name] = tab.string(f.name)
        elif isinstance(f.default, tuple):
            params[f.name] = tuple(tab.numbers(f.name, allow_scalar=False))
        else:
            params[f.name] = tab.number(f.name)
        for value in params[f.name] if isinstance(params[f.name], tuple) else [params[f.name]]:
            if isinstance(value, float):
                ck.in_range(tab._loc(f.name), value, -ck.MAX_LENGTH, ck.MAX_LENGTH, "beyond any floor the robot is on")
    tab.finish()  # a misspelt key first: "targte" is the mistake, not the "target" it leaves missing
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
    if kind == "setpoint" and "target" not in params:
        raise tab.error("target", "missing key (the point to reach, 2-D on the ground or 3-D for a hand)")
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
    cls.check_params(params, tab.error)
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
    kind = t.string("type", choices=tuple(TASKS))
    task = TaskSpec(type=kind, params=TASKS[kind].params_from_table(t))
    t.finish()

    reference = _reference(top.table("reference", required=True))

    m = top.table("mpc")
    w = top.table("weights")
    mpc = MPCSpec(
        horizon=ck.bounded(m, "horizon", 25, 1, 1e6, "see the memory check", positive=True, integer=True),
        dt=ck.bounded(m, "dt", 0.02, ck.MIN_DT, ck.MAX_DT, DT_WHY, positive=True),
        stage_dt=ck.bounded(m, "stage_dt", None, ck.MIN_DT, ck.MAX_DT, DT_WHY, positive=True),
        K=ck.bounded(m, "K", 1.0, 0, ck.MAX_GAIN, "a time constant below 1 ms", many=True, positive=True),
        stability_constraint=m.boolean("stability_constraint", True),
        solver=m.string("solver", "daqp"),
        formulation=m.string("formulation", "condensed", choices=("condensed", "sparse")),
        W_r=ck.weight(w, "W_r", None),
        W_u=ck.weight(w, "W_u", None, positive=True),
        W_p=ck.weight(w, "W_p", None),
        W_v=ck.weight(w, "W_v", None),
        q_a_preferred=ck.bounded(w, "q_a_preferred", 0.0, -100.0, 100.0, "joint angles [rad]", many=True),
        W_pitch=ck.weight(w, "W_pitch", 0.0, scalar=True),
        reference_speed=ck.bounded(m, "reference_speed", None, 0.0, 100.0, "speeds [m/s]", nonnegative=True),
        reference_accel=ck.bounded(m, "reference_accel", None, 0.0, 1000.0, "accelerations [m/s²]", nonnegative=True),
        trust_region=ck.weight(m, "trust_region", None, scalar=True),
        trust_region_adaptive=m.boolean("trust_region_adaptive", True),
        heading_weight=ck.weight(m, "heading_weight", None, scalar=True),
        heading_linearization=m.boolean("heading_linearization", True),
        step_budget_ms=ck.bounded(m, "step_budget_ms", None, 0.0, 1e5, "a step budget [ms]", nonnegative=True),
        solver_iterations=ck.bounded(
            m, "solver_iterations", None, 1, 1e7, "solver iterations", positive=True, integer=True
        ),
        torque_configuration=m.boolean("torque_configuration", None),
        posture_margin=ck.bounded(m, "posture_margin", 0.0, 0.0, 1.0, "a share of the torque limit", nonnegative=True)
        if m.has("posture_margin")
        else None,
        pitch_coupling=m.boolean("pitch_coupling", None),
        reference_feedforward=m.boolean("reference_feedforward", None),
        held_torque=m.string("held_torque", "friction", choices=("friction", "midpoint", "start")),
        controller_model=m.string("controller_model", "nominal", choices=CONTROLLER_MODELS),
        joint_stops=m.boolean("joint_stops", None),
        latency_steps=ck.bounded(
            m, "latency_steps", 0, 0, ck.MAX_DELAY_STEPS, "control steps", nonnegative=True, integer=True
        ),
        dropout_steps=ck.bounded(
            m,
            "dropout_steps",
            DEFAULT_DROPOUT_STEPS,
            0,
            ck.MAX_DELAY_STEPS,
            "control steps of open-loop prediction",
            nonnegative=True,
            integer=True,
        ),
    )
    m.finish()
    w.finish()

    s = top.table("simulation")
    duration = ck.bounded(s, "duration", 10.0, 0, 1e7, "more than 100 days", positive=True)
    sim = SimulationSpec(
        duration=duration,
        # unset: 5 s, or half of a shorter run (a 5-s file without transient has metrics too)
        transient=s.number("transient", min(5.0, 0.5 * duration), nonnegative=True),
        fall_pitch=ck.bounded(s, "fall_pitch", 1.0, ck.MIN_FALL_PITCH, ck.MAX_FALL_PITCH, FALL_WHY),
        plant=s.string("plant", "reduced", choices=tuple(PLANTS)),
        substep=ck.bounded(s, "substep", 0.005, ck.MIN_DT, 0.1, "an RK4 step [s]", positive=True),
        max_steps=s.number("max_steps", ck.MAX_STEPS, positive=True, integer=True),
        prepare=s.boolean("prepare", False),
    )
    s.finish()

    i = top.table("initial_state")
    phi = i.get("phi", "equilibrium")
    if phi != "equilibrium":
        phi = ck.bounded(i, "phi", None, -ck.MAX_FALL_PITCH, ck.MAX_FALL_PITCH, 'a pitch [rad], or "equilibrium"')
    q_a = ck.bounded(i, "q_a", None, -100.0, 100.0, "joint angles [rad]", many=True, allow_scalar=False)
    nu = ck.bounded(i, "nu", None, -ck.MAX_SPEED, ck.MAX_SPEED, "beyond any robot", many=True, allow_scalar=False)
    init = InitialStateSpec(
        x=ck.bounded(i, "x", 0.0, -ck.MAX_LENGTH, ck.MAX_LENGTH, "beyond any floor"),
        y=ck.bounded(i, "y", 0.0, -ck.MAX_LENGTH, ck.MAX_LENGTH, "beyond any floor"),
        theta=ck.bounded(i, "theta", 0.0, -100.0, 100.0, "a heading [rad]"),
        phi=None if phi == "equilibrium" else float(phi),
        q_a=None if q_a is None else tuple(q_a),
        nu=None if nu is None else tuple(nu),
    )
    i.finish()

    sl = top.table("state_limits")

    def opt_tuple(key: str, **kw: Any) -> tuple[float, ...] | None:
        value = ck.bounded(
            sl, key, None, -100.0, 100.0, "joint limits [rad], speeds [rad/s]", many=True, allow_scalar=False, **kw
        )
        return None if value is None else tuple(value)

    limits = StateLimitsSpec(
        enabled=sl.boolean("enabled", True),
        q_a_lower=opt_tuple("q_a_lower"),
        q_a_upper=opt_tuple("q_a_upper"),
        v_a_max=opt_tuple("v_a_max", positive=True),
        v_max=ck.bounded(sl, "v_max", None, 0, ck.MAX_SPEED, "beyond any robot", positive=True),
        omega_max=ck.bounded(sl, "omega_max", None, 0, ck.MAX_SPEED, "beyond any robot", positive=True),
        slack_linear=ck.bounded(sl, "slack_linear", 1e4, 0, ck.MAX_WEIGHT, WEIGHT_WHY, positive=True),
        slack_quadratic=ck.bounded(sl, "slack_quadratic", 1e3, 0, ck.MAX_WEIGHT, WEIGHT_WHY, positive=True),
    )
    if limits.q_a_lower and limits.q_a_upper and len(limits.q_a_lower) == len(limits.q_a_upper):
        for k, (lo, hi) in enumerate(zip(limits.q_a_lower, limits.q_a_upper)):
            if lo >= hi:
                raise sl.error("q_a_lower", f"entry {k} ({lo}) must be below q_a_upper ({hi})")
    sl.finish()

    disturbances = disturbances_from_table(top.table("disturbances"))
    criterion = criterion_from_table(top.table("criterion"), None)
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
        criterion=criterion,
        estimator=estimator,
    )
