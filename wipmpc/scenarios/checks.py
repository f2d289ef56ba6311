"""Range checks of scenario values, shared by the scenario schema, the command line and campaigns.

Every value is checked against a stated range before any computation, and the message gives the
reason of the bound. A value set on the command line is blamed on its option (``--horizon``), one
from a file on the file and key: :func:`where_of` reads :attr:`Scenario.origins`, which the
command line fills for the values it overrides.

The bounds and why:

* weights (W_r, W_u, W_p, W_v, W_pitch, slack weights) ≤ :data:`MAX_WEIGHT` = 1e8: the QP's
  Hessian is a sum of these weights times O(1) matrices; with the smallest weights of the
  shipped scenarios (~1e-2) a weight of 1e8 already gives a condition number of ~1e10, past which
  the double-precision QP backends stop converging (``W_r = 1e300`` fails every QP).
* the run's step count duration / δ ≤ ``[simulation] max_steps`` (default :data:`MAX_STEPS`,
  ``--max-steps`` on the command line): a run of more steps takes hours at ~1-5 ms a step.
* the horizon: the memory of the QP, :func:`qp_bytes` ≤ :data:`MAX_QP_BYTES` (measured:
  the condensed QP holds ~17 dense (N n_u)² arrays, the sparse one ~2.5).
* the fall threshold in [:data:`MIN_FALL_PITCH`, π/2]: below it sensor noise and the static
  pitch of an arm posture alone end the run; beyond π/2 the body lies on the ground.
"""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING, Any

from wipmpc.errors import ConfigError

if TYPE_CHECKING:
    from wipmpc.scenarios.schema import Scenario, Table

MAX_WEIGHT = 1e8
MAX_STEPS = 100_000
MAX_QP_BYTES = 1 << 30
MIN_FALL_PITCH = 0.05
MAX_FALL_PITCH = math.pi / 2
MAX_GAIN = 1e3  # [1/s] K of eq. (16): a time constant below 1 ms is shorter than any control period
MAX_STAGE_RATIO = 10.0  # δ_p ≤ 10 δ: a plan holds its first input at most 10 control steps
MAX_DT = 1.0  # [s] one control decision a second cannot balance a pendulum of ~1 m
MIN_DT = 1e-5  # [s] below the plants' integration steps (RK4 5 ms, MuJoCo 1 ms) by 100
MAX_LENGTH = 1e4  # [m] positions, displacements, radii: 10 km is beyond any floor the robot is on
MAX_SPEED = 100.0  # [m/s or rad/s] beyond any wheeled robot
MAX_FORCE = 1e5  # [N] 10 t-force: beyond any push a robot of ~50 kg can meet
MAX_SCALE = 100.0  # mass, inertia and wheel-radius scales, noise scale
MAX_MASS = 1e3  # [kg] payload
MAX_SEED = 2**63 - 1  # numpy's seeds are 64-bit
MAX_DELAY_STEPS = 10_000
QP_ARRAYS = {"condensed": 17.0, "sparse": 2.5}


#: The origin :meth:`Scenario.with_overrides` records for a value set by code (trusted, see check_timing).
OVERRIDE = "(override)"


def stage_dt_in_range(stage_dt: float, dt: float) -> bool:
    """δ ≤ δ_p ≤ :data:`MAX_STAGE_RATIO` δ (δ_p = δ up to rounding), δ_p finite."""
    return bool(math.isfinite(stage_dt) and dt * (1 - 1e-9) <= stage_dt <= MAX_STAGE_RATIO * dt)


def where_of(scenario: Scenario, key: str) -> str:
    """Who set ``key`` ("mpc.horizon"): a command-line option, or the scenario file and key."""
    origin = getattr(scenario, "origins", {}).get(key)
    section, _, name = key.rpartition(".")
    if origin and origin != OVERRIDE:
        return origin
    return f"{scenario.source}: [{section}] {name}" + (" (overridden)" if origin else "")


def _set_by_option(scenario: Scenario, key: str) -> bool:
    origin = getattr(scenario, "origins", {}).get(key)
    return bool(origin) and origin != OVERRIDE


def name_of(scenario: Scenario, key: str) -> str:
    """``key`` as named inside a message: its option, or "[section] name"."""
    origin = getattr(scenario, "origins", {}).get(key)
    section, _, name = key.rpartition(".")
    return origin if origin and origin != OVERRIDE else f"[{section}] {name}"


def is_finite_number(value: object) -> bool:
    """A real number that a float holds: not bool, not inf/nan, no integer beyond 64 bits."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return abs(value) < 2**63 if isinstance(value, int) else math.isfinite(value)


def shown(value: object) -> str:
    """``repr(value)``, with a huge integer given by its number of digits."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2**63:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= 200 else text[:200] + f"... ({len(text)} characters)"


def _fail(where: str, what: str) -> ConfigError:
    file, sep, rest = where.partition(": ")
    return ConfigError(file, f"{rest}: {what}") if sep else ConfigError(where, what)


def in_range(where: str, value: float, lo: float | None = None, hi: float | None = None, why: str = "") -> float:
    """``value`` if finite and within [lo, hi]; otherwise a ConfigError located at ``where``."""
    reason = f" ({why})" if why else ""
    if not is_finite_number(value):
        raise _fail(where, f"must be a finite number, got {shown(value)}")
    if lo is not None and value < lo:
        raise _fail(where, f"must be ≥ {lo:g}, got {value!r}{reason}")
    if hi is not None and value > hi:
        raise _fail(where, f"must be ≤ {hi:g}, got {value!r}{reason}")
    return value


def _loc(tab: Table, key: str) -> str:
    return tab._loc(key)


def bounded(tab: Table, key: str, default: Any, lo: float | None, hi: float | None, why: str, **kw: Any) -> Any:
    """``tab.number`` (or ``tab.numbers`` if ``many``) with every entry in [lo, hi]."""
    many = kw.pop("many", False)
    value = tab.numbers(key, default, **kw) if many else tab.number(key, default, **kw)
    if value is not None:
        for item in value if isinstance(value, list) else [value]:
            in_range(_loc(tab, key), item, lo, hi, why)
    return value


def weight(tab: Table, key: str, default: Any, *, positive: bool = False, scalar: bool = False) -> Any:
    """A weight (a number or a diagonal) in [0, MAX_WEIGHT], > 0 when ``positive``."""
    why = "a larger weight makes the QP too ill-conditioned for double precision"
    if scalar:
        return bounded(tab, key, default, 0.0, MAX_WEIGHT, why, positive=positive, nonnegative=True)
    return bounded(tab, key, default, 0.0, MAX_WEIGHT, why, many=True, positive=positive, nonnegative=True)


def qp_bytes(horizon: int, n_u: int, formulation: str) -> float:
    """Estimated memory of the IS-MPC QP [bytes]: ~k dense (N n_u)² arrays of doubles (measured k)."""
    return QP_ARRAYS.get(formulation, QP_ARRAYS["condensed"]) * 8.0 * float(horizon * n_u) ** 2


def max_horizon(n_u: int, formulation: str) -> int:
    """The largest horizon whose QP fits in :data:`MAX_QP_BYTES`."""
    return int(math.sqrt(MAX_QP_BYTES / (8.0 * QP_ARRAYS.get(formulation, 17.0))) / n_u)


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} B"


def check_horizon(scenario: Scenario, n_u: int) -> None:
    """The QP of this horizon fits in :data:`MAX_QP_BYTES`."""
    mpc = scenario.mpc
    need = qp_bytes(mpc.horizon, n_u, mpc.formulation)
    if need > MAX_QP_BYTES:
        raise _fail(
            where_of(scenario, "mpc.horizon"),
            f"N = {mpc.horizon} needs about {_size(need)} for the {mpc.formulation} QP ({n_u} inputs a step), "
            f"more than the {_size(MAX_QP_BYTES)} allowed; at most N = {max_horizon(n_u, mpc.formulation)}"
            + (', or formulation = "sparse"' if mpc.formulation == "condensed" else ""),
        )


def step_count(scenario: Scenario) -> int:
    """duration / δ, rounded, after :func:`check_timing` said it is in range."""
    return int(round(scenario.simulation.duration / scenario.mpc.dt))


def check_timing(scenario: Scenario) -> None:
    """δ ≤ duration, the step count within ``max_steps``, the transient shorter than the run.

    Computed in floating point first, so ``dt = 5e-324`` or ``duration = 1e308`` cannot overflow.
    """
    sim, dt = scenario.simulation, scenario.mpc.dt
    duration = sim.duration
    for key, value, integer in (
        ("mpc.horizon", scenario.mpc.horizon, True),
        ("mpc.dt", dt, False),
        ("simulation.duration", duration, False),
        ("simulation.transient", sim.transient, False),
    ):  # what a file's reader checks, for values set from code (run_scenario's overrides)
        number = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or (integer and value != int(value)):
            kind = "a whole number" if integer else "a finite number"
            raise _fail(where_of(scenario, key), f"must be {kind}, got {value!r}")
        if value < 0 or (value == 0 and key != "simulation.transient"):
            raise _fail(
                where_of(scenario, key), f"must be {'≥ 0' if key == 'simulation.transient' else '> 0'}, got {value!r}"
            )
    if dt > duration:
        blame_duration = _set_by_option(scenario, "simulation.duration") and not _set_by_option(scenario, "mpc.dt")
        raise _fail(
            where_of(scenario, "simulation.duration" if blame_duration else "mpc.dt"),
            f"δ = {dt:g} s is longer than the run ({name_of(scenario, 'simulation.duration')} = {duration:g} s): "
            "not one control step would be simulated",
        )
    sd = getattr(scenario.mpc, "stage_dt", None)
    if sd is not None and not stage_dt_in_range(sd, dt):
        raise _fail(
            where_of(scenario, "mpc.stage_dt"),
            f"{sd:g} s must be in [δ, {MAX_STAGE_RATIO:g} δ] = [{dt:g}, {MAX_STAGE_RATIO * dt:g}] s "
            f"({name_of(scenario, 'mpc.dt')} = {dt:g} s): a prediction stage is at least one control step",
        )
    steps = duration / dt
    limit = getattr(sim, "max_steps", MAX_STEPS)
    if not steps <= limit:
        key = "simulation.max_steps" if "simulation.max_steps" in scenario.origins else "simulation.duration"
        raise _fail(
            where_of(scenario, key),
            f"{duration:g} s at δ = {dt:g} s is {steps:.3g} control steps, more than "
            f"{name_of(scenario, 'simulation.max_steps')} = {limit}; shorten the run, lengthen δ or raise "
            "[simulation] max_steps (--max-steps)",
        )
    code_override = scenario.origins.get("simulation.duration") == OVERRIDE  # library callers shorten runs
    if sim.transient >= duration and not code_override:
        duration_set = scenario.origins.get("simulation.duration") and "simulation.transient" not in scenario.origins
        key, other = ("simulation.duration", "simulation.transient") if duration_set else ("simulation.transient", "")
        value = duration if duration_set else sim.transient
        other_name = name_of(scenario, "simulation.transient" if duration_set else "simulation.duration")
        relation = "is not longer than" if duration_set else "is not shorter than"
        raise _fail(
            where_of(scenario, key),
            f"{value:g} s {relation} {other_name} = {sim.transient if duration_set else duration:g} s: "
            "no sample would be left for the tracking metrics"
            + (
                f"; {'add --transient T' if where_of(scenario, key).startswith('--') else 'set transient'} below it"
                if other
                else ""
            ),
        )
    delay = scenario.disturbances.delay_steps
    if delay > step_count(scenario):
        raise _fail(
            where_of(scenario, "disturbances.delay_steps"),
            f"{delay} steps is longer than the run ({step_count(scenario)} steps)",
        )
    for push in scenario.disturbances.pushes:
        origin = getattr(push, "origin", "") or where_of(scenario, "disturbances.push")
        if push.time_s >= duration:
            raise _fail(
                origin,
                f"starts at {push.time_s:g} s, not before the end of the run "
                f"({name_of(scenario, 'simulation.duration')} = {duration:g} s): it would never be applied",
            )


def check_latency(scenario: Scenario) -> None:
    """The known latency is a whole number of steps in [0, N] and agrees with ``[estimator] delay_steps``.

    Beyond the horizon the prediction over the latency would look further ahead than the plan.
    """
    d, horizon = scenario.mpc.latency_steps, scenario.mpc.horizon
    where = where_of(scenario, "mpc.latency_steps")
    if isinstance(d, bool) or not isinstance(d, int) or d < 0:
        raise _fail(where, f"must be a whole number of control steps ≥ 0, got {shown(d)}")
    if d > horizon:
        raise _fail(
            where,
            f"{d} steps is longer than the horizon ({name_of(scenario, 'mpc.horizon')} = {horizon}): "
            "the prediction over the latency would look further ahead than the plan",
        )
    estimator_delay = scenario.estimator.delay_steps
    if d and estimator_delay not in (0, d):
        raise _fail(
            where,
            f"{d} contradicts [estimator] delay_steps = {estimator_delay}: one latency, give it once "
            "(latency_steps sets the estimator's too)",
        )


def check_initial_pitch(scenario: Scenario, phi: float) -> None:
    """The initial pitch (given or the equilibrium φ*) is inside the fall threshold."""
    fall = scenario.simulation.fall_pitch
    if abs(phi) >= fall:
        key = "initial_state.phi" if scenario.initial_state.phi is not None else "initial_state.q_a"
        what = "φ" if scenario.initial_state.phi is not None else "the static pitch φ* of this arm posture"
        raise _fail(
            where_of(scenario, key),
            f"{what} = {phi:.3g} rad is already at or beyond fall_pitch = {fall:g} rad: the run would end at t = 0",
        )


def check_posture(scenario: Scenario, names: tuple[str, ...], q_a: Any, lower: Any, upper: Any) -> None:
    """The initial arm posture is inside the joint limits the run is held to."""
    for name, value, lo, hi in zip(names, q_a, lower, upper):
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise _fail(
                where_of(scenario, "initial_state.q_a"),
                f"{name} = {value:g} rad is outside its joint limits [{lo:g}, {hi:g}]",
            )


def check_noise(scenario: Scenario, n_a: int) -> None:
    """The noise's standard deviations have one entry per component of q and ν of this robot."""
    try:
        scenario.disturbances.noise.std(n_a)
    except ConfigError as e:
        raise _fail(where_of(scenario, "disturbances.noise"), e.what) from e
