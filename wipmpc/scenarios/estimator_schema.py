"""The ``[estimator]`` section of a scenario file (disturbance estimation, :mod:`wipmpc.ismpc.estimator`).

Every key is optional::

    [estimator]
    enabled = true                # offset-free IS-MPC: estimate and compensate w
    process_noise = 1e-2          # Q [N², (N·m)²] per control step: one number or one per ν entry
    base_process_noise = 0.1      # opt-in: Q of v, ω, v_φ when process_noise is one number [default: the same]
    measurement_noise = 1.0       # R, the same shapes (> 0); with velocity_noise untold, R's upper end
    measurement_noise_min = 0.1   # with velocity_noise untold, R's lower end (light joints, ≥ 0, ≤ measurement_noise)
    initial_covariance = 1e4      # P₀, the same shapes (the default: a diffuse prior)
    velocity_noise = 0.01         # σ of the measured ν, if known: R follows from it (one number or one per ν entry)
    delay_steps = 0               # the sensor latency [control steps], if known ([mpc] latency_steps sets it too)
    identify_delay = true         # identify an untold latency from the residuals (wipmpc.ismpc.latency_id)
    max_delay_steps = 3           # the largest latency identified [control steps] (1..50)
    delay_filter_s = 0.5          # time constant of the identification's scores [s] (> 0)
    initial_delay_steps = 0       # the latency assumed until one is identified (≤ max_delay_steps)
    friction = true               # also estimate joint damping/friction [default: iff model_joint_friction = false]
    friction_process_noise = 1e-6 # their random walk per step [(N·m·s/rad)², (N·m)²] (≥ 0)
    friction_initial_covariance = 0.25  # the prior variance of their corrections 0 (> 0)
    friction_impulse_gate = 4.0   # corrections frozen when the 0.1-s innovation exceeds this × its 1-s RMS (0: never)
    friction_impulse_hold_s = 0.3 # for this long after [s] (≥ 0)
    observer = false              # filter ν with the model, a Kalman filter on (ν, w) (wipmpc.ismpc.observer)
    observer_process_noise = 1e-6 # its process noise on ν [(m/s)², (rad/s)²] per step (≥ 0; a number or one per ν)
    observer_disturbance_noise = 0.1  # its random walk of w [N², (N·m)²] per step (≥ 0; the same shapes)
    posture_extrapolation = false # opt-in: the arm rows of ŵ extrapolated to the measured posture, (1 − ŝ) Δg_a
    load_scale_bounds = [0.5, 2.0]  # the clip of ŝ (0 < low ≤ 1 ≤ high)
    load_scale_prior = 0.3        # λ [(N·m)²] of each arm's ŝ fit, its pull to 1 while the arm hangs (≥ 0)
    load_scale_memory_s = 2.0     # the time constant of that fit's forgetting [s] (≥ 0; 0: the last step)
    warmup_steps = 3              # updates before ŵ enters the model (a whole number ≥ 0; the first are the noisiest)

    [estimator.adaptation]        # online inertial parameters (wipmpc.ismpc.adaptation), every key optional
    enabled = true                # unset: on unless observer or friction is (docs/ROBUSTNESS.md)
    bodies = ["body"]             # mass and first moment of each ("body": the root link; or frame names)
    payloads = ["left", "right"]  # a point mass at each frame (hand labels or frame names); default: every hand
    scale = true                  # one factor on the links not adapted one by one (arms, wheels)
    process_noise = 1e-5          # random walk of θ per step, in units of θ's typical size (≥ 0)
    initial_covariance = 1.0      # prior variance of θ = 0, same units (> 0)
    refresh_threshold = 0.01      # rewrite the model when θ̂ moved by more (≥ 0)
    measurement_noise = 1.0       # R of the low-pass filtered residual (> 0)
    filter_s = 1.0                # time constant of that low-pass filter [s] (≥ 0)
    static = false                # θ's columns from gravity alone, Y(q, 0, 0)
    bias_process_noise = 1e-3     # random walk of the filter's bias b per step [N², (N·m)²] (≥ 0; unset: process_noise)
    impulse_gate = 4.0            # θ̂ frozen when the 0.1-s innovation exceeds this × its 1-s RMS (a push; 0: never)
    impulse_hold_s = 0.3          # for this long after [s] (≥ 0)

The sizes of lists are checked against the robot (ν has 3 + n_a entries) by :func:`check_sizes`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.ismpc.adaptation import AdaptationConfig
from wipmpc.ismpc.estimator import EstimatorConfig

if TYPE_CHECKING:
    from wipmpc.robot.description import Robot
    from wipmpc.scenarios.schema import Table

KEYS = ("process_noise", "measurement_noise", "initial_covariance")
OBSERVER_KEYS = ("observer_process_noise", "observer_disturbance_noise")
SIZED = (*KEYS, "velocity_noise", *OBSERVER_KEYS)


MAX_VARIANCE = 1e8  # a variance beyond it leaves the filters' P/(P + R) and their inverses without digits
MAX_VELOCITY_NOISE = 1000.0  # σ of ν [m/s, rad/s], as the command line's --velocity-noise


def _bounded(tab: Table, values: dict, keys: tuple[str, ...], bound: float, why: str) -> None:
    """Each of ``keys`` in ``values`` (a number or a list of them) at most ``bound``, else an error saying ``why``."""
    for key in keys:
        value = values.get(key)
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if item is not None and item > bound:
                raise tab.error(key, f"{item:g} is above {bound:g}{why}")


VARIANCE_WHY = ": the filter's matrices would lose their digits"


def estimator_from_table(tab: Table) -> EstimatorConfig:
    """Validates an ``[estimator]`` table: variances in [0, 10⁸] (R > 0), unknown keys are errors."""
    default = EstimatorConfig()
    values = {}
    for key in KEYS:
        value = tab.numbers(
            key, getattr(default, key), nonnegative=key != "measurement_noise", positive=key == "measurement_noise"
        )
        values[key] = tuple(value) if isinstance(value, list) else value
    r_min = tab.number("measurement_noise_min", default.measurement_noise_min, nonnegative=True)
    if tab.has("measurement_noise_min") and r_min > float(np.min(values["measurement_noise"])):
        raise tab.error("measurement_noise_min", f"{r_min} is above measurement_noise (R's upper end)")
    values["measurement_noise_min"] = r_min  # unset, the cap wins where measurement_noise is below it
    if tab.has("base_process_noise"):
        values["base_process_noise"] = tab.number("base_process_noise", 0.0, nonnegative=True)
    enabled = tab.boolean("enabled", True)
    if tab.has("velocity_noise"):
        sigma = tab.numbers("velocity_noise", 0.0, positive=True)
        values["velocity_noise"] = tuple(sigma) if isinstance(sigma, list) else sigma
    delay = tab.number("delay_steps", 0, integer=True, nonnegative=True)
    identify = tab.boolean("identify_delay", default.identify_delay)
    max_delay = tab.number("max_delay_steps", default.max_delay_steps, integer=True, positive=True)
    delay_filter = tab.number("delay_filter_s", default.delay_filter_s, positive=True)
    if max_delay > 50:
        raise tab.error("max_delay_steps", f"must be ≤ 50 control steps, got {max_delay}")
    initial_delay = tab.number("initial_delay_steps", default.initial_delay_steps, integer=True, nonnegative=True)
    if initial_delay > max_delay:
        bound = f"must be ≤ max_delay_steps ({int(max_delay)})"
        raise tab.error("initial_delay_steps", f"{bound}, got {int(initial_delay)}")
    friction = tab.boolean("friction") if tab.has("friction") else None
    values["friction_process_noise"] = tab.number(
        "friction_process_noise", default.friction_process_noise, nonnegative=True
    )
    values["friction_initial_covariance"] = tab.number(
        "friction_initial_covariance", default.friction_initial_covariance, positive=True
    )
    values["friction_impulse_gate"] = (
        (tab.number("friction_impulse_gate", 0.0, nonnegative=True) or None)  # 0: no gate
        if tab.has("friction_impulse_gate")
        else default.friction_impulse_gate
    )
    values["friction_impulse_hold_s"] = tab.number(
        "friction_impulse_hold_s", default.friction_impulse_hold_s, nonnegative=True
    )
    observer = tab.boolean("observer", default.observer)
    for key in OBSERVER_KEYS:
        noise = tab.numbers(key, getattr(default, key), nonnegative=True)
        values[key] = tuple(noise) if isinstance(noise, list) else noise
    extrapolation = tab.boolean("posture_extrapolation", default.posture_extrapolation)
    bounds = tab.numbers(
        "load_scale_bounds", list(default.load_scale_bounds), size=2, positive=True, allow_scalar=False
    )
    prior = tab.number("load_scale_prior", default.load_scale_prior, nonnegative=True)
    memory = tab.number("load_scale_memory_s", default.load_scale_memory_s, nonnegative=True)
    warmup = tab.number("warmup_steps", default.warmup_steps, integer=True, nonnegative=True)
    if not bounds[0] <= 1.0 <= bounds[1]:
        raise tab.error("load_scale_bounds", f"must be [low, high] with 0 < low ≤ 1 ≤ high, got {bounds!r}")
    variances = (*KEYS, "base_process_noise", "friction_process_noise", "friction_initial_covariance", *OBSERVER_KEYS)
    _bounded(tab, values, variances, MAX_VARIANCE, VARIANCE_WHY)
    _bounded(tab, values, ("velocity_noise",), MAX_VELOCITY_NOISE, " (σ of ν)")
    adaptation = adaptation_from_table(tab.table("adaptation"))
    if observer and adaptation.enabled:
        raise tab.error("observer", "does not combine with the inertial adaptation ([estimator.adaptation] enabled)")
    tab.finish()
    return EstimatorConfig(
        enabled=enabled,
        delay_steps=delay,
        identify_delay=identify,
        max_delay_steps=int(max_delay),
        delay_filter_s=delay_filter,
        initial_delay_steps=int(initial_delay),
        friction=friction,
        adaptation=adaptation,
        observer=observer,
        posture_extrapolation=extrapolation,
        load_scale_bounds=(float(bounds[0]), float(bounds[1])),
        load_scale_prior=prior,
        load_scale_memory_s=memory,
        warmup_steps=warmup,
        **values,  # type: ignore[arg-type]
    )


def adaptation_from_table(tab: Table) -> AdaptationConfig:
    """Validates an ``[estimator.adaptation]`` table; frame names are checked with the robot (:func:`check_names`)."""
    default = AdaptationConfig()
    names = {}
    for key in ("bodies", "payloads"):
        if not tab.has(key) and getattr(default, key) is None:
            continue
        value = tab.get(key, list(getattr(default, key) or ()))
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise tab.error(key, f"must be a list of frame names, got {value!r}")
        if len(set(value)) != len(value):
            raise tab.error(key, f"names a frame twice: {value!r}")
        names[key] = tuple(value)
    config = AdaptationConfig(
        enabled=tab.boolean("enabled") if tab.has("enabled") else None,
        scale=tab.boolean("scale", default.scale),
        process_noise=tab.number("process_noise", default.process_noise, nonnegative=True),
        initial_covariance=tab.number("initial_covariance", default.initial_covariance, positive=True),
        refresh_threshold=tab.number("refresh_threshold", default.refresh_threshold, nonnegative=True),
        measurement_noise=tab.number("measurement_noise", default.measurement_noise, positive=True),
        filter_s=tab.number("filter_s", default.filter_s, nonnegative=True),
        static=tab.boolean("static", default.static),
        bias_process_noise=(
            tab.number("bias_process_noise", 0.0, nonnegative=True)
            if tab.has("bias_process_noise")
            else default.bias_process_noise
        ),
        impulse_gate=(
            (tab.number("impulse_gate", 0.0, nonnegative=True) or None)  # 0: no gate
            if tab.has("impulse_gate")
            else default.impulse_gate
        ),
        impulse_hold_s=tab.number("impulse_hold_s", default.impulse_hold_s, nonnegative=True),
        **names,
    )
    variances = ("process_noise", "initial_covariance", "measurement_noise", "bias_process_noise")
    _bounded(tab, {key: getattr(config, key) for key in variances}, variances, MAX_VARIANCE, VARIANCE_WHY)
    tab.finish()
    return config


def check_names(config: AdaptationConfig, robot: Robot, where: str) -> None:
    """Every frame ``[estimator.adaptation]`` names exists ("body", a hand label or a frame of the model).

    Raises:
        UnknownNameError: A name is none of them (the valid frames listed).
    """
    for key, names in (("bodies", config.bodies), ("payloads", config.payloads or ())):
        for name in names:
            if not (key == "bodies" and name == "body"):
                robot.hand_frame(name, f"{where}: [estimator.adaptation] {key}")


def check_sizes(config: EstimatorConfig, nv: int, where: str) -> None:
    """Every list in ``config`` has ``nv`` entries (one per ν coordinate: v, ω, v_φ, v_a).

    Raises:
        ConfigError: A list has another length.
    """
    for key in SIZED:
        value = getattr(config, key)
        if isinstance(value, tuple) and len(value) != nv:
            raise ConfigError(
                where, f"[estimator] {key} needs {nv} entries (v, ω, v_φ, v_a) for this robot, got {len(value)}"
            )
