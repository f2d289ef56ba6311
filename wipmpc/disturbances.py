"""Disturbances of a run: pushes, model mismatch and payload, sensor noise and delay (data only).

A :class:`Disturbances` is part of a scenario (its ``[disturbances]`` section, read by
:func:`wipmpc.scenarios.disturbances_schema.disturbances_from_table`) and can be changed from the
command line (:mod:`wipmpc.cli.disturbance_options`, then :func:`with_overrides`).
:func:`wipmpc.simulation.simulate` applies the pushes through
``Plant.set_external_force`` and the sensing between plant and controller; the plant is built on
the perturbed model (:func:`wipmpc.simulation.make_plant`).

A scenario file may hold, every key optional::

    [disturbances]
    seed = 0                 # of the sensor-noise generator
    delay_steps = 0          # the controller sees the state measured this many steps ago
    dropout = 0.0            # the chance that a measurement is lost (the controller gets NaN)
    noise = 1.0              # a scale of DEFAULT_NOISE_Q / DEFAULT_NOISE_NU, or a table:
    # noise = { q = [...], nu = [...] }   # per-component standard deviations (or one number each)

    [disturbances.mismatch]  # the plant differs from the controller's model by this
    mass_scale = 1.2
    inertia_scale = 0.8
    com_offset = [0.01, 0.0, 0.0]   # [m] body frame
    wheel_radius_scale = 1.0
    friction_scale = 1.0     # x the URDF's joint damping and friction (<dynamics>) in the plant
    wheel_damping = 1.0      # [N·m·s/rad] the plant adds on each wheel joint (the model does not know)
    wheel_friction = 0.5     # [N·m] Coulomb, the same (smooth tanh model on the reduced plant)
    arm_damping = 0.1        # [N·m·s/rad] on each joint of q_a
    arm_friction = 0.05      # [N·m]

    [disturbances.payload]   # a mass in a hand that the controller does not know
    mass = 0.5               # [kg]
    frame = "right"          # hand label or frame name

    [[disturbances.push]]
    time = 3.0               # [s]
    force = 40.0             # [N] magnitude (or impulse = ... [N·s], force = impulse / duration)
    duration = 0.1           # [s]
    direction = "forward"    # forward/backward/left/right of the initial heading, or [x, y] in world
    body = "body"            # "body" (the URDF's root link), a frame or link name, or a hand label
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.robot.perturbation import ModelPerturbation

if TYPE_CHECKING:
    pass

DIRECTIONS = ("forward", "backward", "left", "right")
NOISE_WHY = "standard deviations [m, rad, m/s, rad/s] or their scale"
COM_WHY = "a shift of the centre of mass [m], within the robot"
SCALE_WHY = "a factor on the model"
FORCE_WHY = "beyond any push a ~50 kg robot can meet [N]"
#: Bounds of the plant's extra joint friction: 100 N·m·s/rad brakes a wheel at 1 rad/s with ten
#: times a 10 N·m motor; 100 N·m of Coulomb friction is ten times it at any speed.
MAX_JOINT_DAMPING = 100.0
MAX_JOINT_FRICTION = 100.0
JOINT_DAMPING_WHY = "damping in [0, 100] N·m·s/rad"
JOINT_FRICTION_WHY = "Coulomb friction in [0, 100] N·m"

#: Standard deviations of the measurement noise at ``noise = 1``, per component of
#: q = (x [m], y [m], θ, φ, q_a... [rad]): odometry-grade position, IMU-grade pitch, encoder-grade joints.
DEFAULT_NOISE_Q = {"x": 2e-3, "y": 2e-3, "theta": 2e-3, "phi": 2e-3, "q_a": 1e-3}
#: ... and of ν = (v [m/s], ω, v_φ, v_a... [rad/s]).
DEFAULT_NOISE_NU = {"v": 1e-2, "omega": 1e-2, "v_phi": 1e-2, "v_a": 1e-2}


@dataclass(frozen=True)
class Push:
    """A horizontal force held on a body for a while.

    Attributes:
        time_s: Start [s].
        force_n: Magnitude [N] (> 0).
        duration_s: How long it is held [s] (> 0).
        direction: "forward", "backward", "left", "right" (relative to the robot's heading at
            t = 0) or a horizontal world vector (x, y) (normalized).
        body: Frame or body name of the URDF, or a hand label; the force acts at its origin.
    """

    time_s: float
    force_n: float
    duration_s: float
    direction: str | tuple[float, float] = "forward"
    body: str = "body"
    origin: str = field(default="", compare=False, repr=False)  # the file key or option, for messages

    @property
    def impulse_ns(self) -> float:
        """F · duration [N·s]."""
        return self.force_n * self.duration_s

    @property
    def end_s(self) -> float:
        """When the force is removed [s]."""
        return self.time_s + self.duration_s

    def force_world(self, heading_rad: float) -> np.ndarray:
        """The force vector [N] in world axes, for a robot whose initial heading is ``heading_rad``."""
        if isinstance(self.direction, str):
            c, s = math.cos(heading_rad), math.sin(heading_rad)
            unit = {"forward": (c, s), "backward": (-c, -s), "left": (-s, c), "right": (s, -c)}[self.direction]
        else:
            unit = tuple(np.asarray(self.direction, dtype=float) / np.linalg.norm(self.direction))
        return self.force_n * np.array([unit[0], unit[1], 0.0])


@dataclass(frozen=True)
class SensorNoise:
    """Zero-mean Gaussian noise added to the measured state.

    Attributes:
        scale: Factor on :data:`DEFAULT_NOISE_Q` and :data:`DEFAULT_NOISE_NU` (0 = no noise); used
            for the components that ``q_std`` / ``nu_std`` leave unset.
        q_std: Standard deviation per component of q, or one number for all, or None.
        nu_std: The same for ν.
    """

    scale: float = 0.0
    q_std: tuple[float, ...] | float | None = None
    nu_std: tuple[float, ...] | float | None = None

    def std(self, n_a: int) -> tuple[np.ndarray, np.ndarray]:
        """The standard deviations of q (4 + n_a) and ν (3 + n_a)."""
        dq, dv = DEFAULT_NOISE_Q, DEFAULT_NOISE_NU
        default_q = self.scale * np.r_[dq["x"], dq["y"], dq["theta"], dq["phi"], np.full(n_a, dq["q_a"])]
        default_nu = self.scale * np.r_[dv["v"], dv["omega"], dv["v_phi"], np.full(n_a, dv["v_a"])]
        return _std(self.q_std, default_q, "q"), _std(self.nu_std, default_nu, "nu")

    @property
    def is_zero(self) -> bool:
        """True when no component has noise."""
        return self.scale == 0.0 and not np.any(self.q_std or 0.0) and not np.any(self.nu_std or 0.0)


def _std(value: tuple[float, ...] | float | None, default: np.ndarray, name: str) -> np.ndarray:
    if value is None:
        return default
    if isinstance(value, (int, float)):
        return np.full(default.size, float(value))
    if len(value) != default.size:
        raise ConfigError("noise", f"{name} needs {default.size} standard deviations for this robot, got {len(value)}")
    return np.asarray(value, dtype=float)


@dataclass(frozen=True)
class Disturbances:
    """What happens to a run besides the reference: pushes, mismatch, payload, sensing.

    Attributes:
        pushes: The pushes, in any order.
        perturbation: Mismatch and payload of the plant (the controller keeps the nominal model).
        noise: Measurement noise.
        delay_steps: The controller at step k sees the measurement of step max(0, k − delay_steps).
        dropout: The chance that a step's measurement is lost: the controller gets a state of NaN
            (a dropped packet), independently at each step (the controller bridges it,
            :mod:`wipmpc.ismpc.measurement`).
        seed: Seed of the noise generator (runs are reproducible).
    """

    pushes: tuple[Push, ...] = ()
    perturbation: ModelPerturbation = field(default_factory=ModelPerturbation)
    noise: SensorNoise = field(default_factory=SensorNoise)
    delay_steps: int = 0
    dropout: float = 0.0
    seed: int = 0

    @property
    def ideal_sensing(self) -> bool:
        """True when the controller sees the plant's state as it is."""
        return self.noise.is_zero and self.delay_steps == 0 and self.dropout == 0.0

    def summary(self, n_a: int, heading_rad: float, dt: float) -> dict[str, Any]:
        """The ``disturbances`` block of summary.json."""
        p = self.perturbation
        q_std, nu_std = self.noise.std(n_a)
        return {
            "pushes": [
                {
                    "time_s": push.time_s,
                    "duration_s": push.duration_s,
                    "force_n": push.force_n,
                    "direction": push.direction if isinstance(push.direction, str) else list(push.direction),
                    "force_world_n": push.force_world(heading_rad).tolist(),
                    "body": push.body,
                    "impulse_ns": push.impulse_ns,
                }
                for push in self.pushes
            ],
            "total_impulse_ns": float(sum(push.impulse_ns for push in self.pushes)),
            "payload": {"mass_kg": p.payload_mass, "frame": p.payload_frame},
            "mismatch": {
                "mass_scale": p.mass_scale,
                "inertia_scale": p.inertia_scale,
                "com_offset_m": list(p.com_offset),
                "wheel_radius_scale": p.wheel_radius_scale,
                "friction_scale": p.friction_scale,
                "wheel_damping_nm_s_per_rad": p.wheel_damping,
                "wheel_friction_nm": p.wheel_friction,
                "arm_damping_nm_s_per_rad": p.arm_damping,
                "arm_friction_nm": p.arm_friction,
            },
            "noise": {"q_std": q_std.tolist(), "nu_std": nu_std.tolist()},
            "delay_steps": self.delay_steps,
            "delay_s": self.delay_steps * dt,
            "dropout": self.dropout,
            "seed": self.seed,
        }


# ---------------------------------------------------------------------------------------------
# Parsing: the [disturbances] section of a scenario file and the `wipmpc run` options.


def parse_push_option(text: str) -> Push:
    """Reads ``TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]`` (the ``--push`` option).

    FORCE_N is signed (positive: forward, negative: backward) or a world vector "FX,FY";
    DIRECTION (forward/backward/left/right, of the initial heading) applies to |FORCE_N|.

    Raises:
        ConfigError: A field is missing or malformed.
    """
    where = f"--push {text}"
    parts = text.split(":")
    if not 3 <= len(parts) <= 5:
        raise ConfigError(where, "expected TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]")
    try:
        time_s, duration = float(parts[0]), float(parts[2])
        components = [float(v) for v in parts[1].split(",")]
    except ValueError as e:
        raise ConfigError(where, f"TIME, FORCE_N and DURATION_S must be numbers ({e})") from e
    if not (math.isfinite(time_s) and time_s >= 0):
        raise ConfigError(where, f"TIME must be ≥ 0, got {parts[0]}")
    if not (math.isfinite(duration) and 0 < duration <= 1e7):
        raise ConfigError(where, f"DURATION_S must be > 0 and ≤ 1e7 s, got {parts[2]}")
    if len(components) not in (1, 2) or not all(math.isfinite(c) for c in components) or not any(components):
        raise ConfigError(where, f"FORCE_N must be a nonzero number or FX,FY, got {parts[1]}")
    if math.hypot(*components) > 1e5:
        raise ConfigError(where, f"FORCE_N must be ≤ 1e5 N (beyond any push a ~50 kg robot can meet), got {parts[1]}")
    body = parts[3] if len(parts) > 3 and parts[3] else "body"
    if len(components) == 2:
        if len(parts) == 5:
            raise ConfigError(where, "give a DIRECTION or a vector FX,FY, not both")
        return Push(time_s, math.hypot(*components), duration, (components[0], components[1]), body, where)
    force = components[0]
    if len(parts) == 5:
        if parts[4] not in DIRECTIONS:
            raise ConfigError(where, f"DIRECTION '{parts[4]}' is not one of: {', '.join(DIRECTIONS)}")
        direction = parts[4] if force > 0 else _opposite(parts[4])
    else:
        direction = "forward" if force > 0 else "backward"
    return Push(time_s, abs(force), duration, direction, body, where)


def _opposite(direction: str) -> str:
    return {"forward": "backward", "backward": "forward", "left": "right", "right": "left"}[direction]


def with_overrides(
    base: Disturbances,
    *,
    pushes: tuple[Push, ...] = (),
    payload_kg: float | None = None,
    payload_frame: str | None = None,
    mass_scale: float | None = None,
    inertia_scale: float | None = None,
    com_offset: tuple[float, float, float] | None = None,
    wheel_radius_scale: float | None = None,
    friction_scale: float | None = None,
    wheel_damping: float | None = None,
    wheel_friction: float | None = None,
    arm_damping: float | None = None,
    arm_friction: float | None = None,
    noise: SensorNoise | float | None = None,
    delay_steps: int | None = None,
    dropout: float | None = None,
    seed: int | None = None,
) -> Disturbances:
    """``base`` with the given fields replaced; ``pushes`` are added to the base's.

    ``pushes`` are :class:`Push` es or ``--push`` texts (``"TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]"``).

    Raises:
        ConfigError: A value is out of range (named by its command-line option).
    """
    if isinstance(pushes, (str, Push)):
        pushes = (pushes,)
    parsed = []
    for push in pushes:
        if isinstance(push, str):
            push = parse_push_option(push)
        elif not isinstance(push, Push):
            raise ConfigError(
                "pushes", f"each push is a Push or a text 'TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]', got {push!r}"
            )
        parsed.append(push)
    pushes = tuple(parsed)
    checks = {
        "--payload": (payload_kg, lambda v: 0 <= v <= 1e3, "a mass in [0, 1000] kg"),
        "--mass-scale": (mass_scale, lambda v: 0 < v <= 100, "a factor in (0, 100]"),
        "--inertia-scale": (inertia_scale, lambda v: 0 < v <= 100, "a factor in (0, 100]"),
        "--wheel-radius-scale": (wheel_radius_scale, lambda v: 0 < v <= 100, "a factor in (0, 100]"),
        "--delay": (delay_steps, lambda v: 0 <= v <= 10_000, "whole control steps in [0, 10000]"),
        "--dropout": (dropout, lambda v: 0 <= v < 1, "a probability in [0, 1)"),
        "--seed": (seed, lambda v: 0 <= v <= 2**63 - 1, "a 64-bit seed ≥ 0"),
        "--friction-scale": (friction_scale, lambda v: 0 <= v <= 100, "a factor in [0, 100]"),
    }
    damping_ok, friction_ok = (lambda v: 0 <= v <= MAX_JOINT_DAMPING), (lambda v: 0 <= v <= MAX_JOINT_FRICTION)
    checks["--joint-friction (wheel damping)"] = (wheel_damping, damping_ok, JOINT_DAMPING_WHY)
    checks["--joint-friction (wheel Coulomb)"] = (wheel_friction, friction_ok, JOINT_FRICTION_WHY)
    checks["--joint-friction (arm damping)"] = (arm_damping, damping_ok, JOINT_DAMPING_WHY)
    checks["--joint-friction (arm Coulomb)"] = (arm_friction, friction_ok, JOINT_FRICTION_WHY)
    from wipmpc.scenarios import checks as ck

    for option, (value, ok, valid) in checks.items():
        if value is not None and not (ck.is_finite_number(value) and ok(value)):
            raise ConfigError(option, f"out of range: {ck.shown(value)} (valid: {valid})")
    for option, value in (("--seed", seed), ("--delay", delay_steps)):  # whole numbers, not truncated ones
        if value is not None and (isinstance(value, bool) or not float(value).is_integer()):
            raise ConfigError(option, f"must be a whole number, got {ck.shown(value)}")
    if com_offset is not None and (isinstance(com_offset, str) or len(com_offset) != 3):
        raise ConfigError("--com-offset", f"needs 3 components (x, y, z) [m], got {com_offset!r}")
    if com_offset is not None and not all(abs(v) <= 1.0 for v in com_offset):
        raise ConfigError("--com-offset", f"each component must be within ±1 m, got {list(com_offset)}")
    changes: dict[str, Any] = {
        "mass_scale": mass_scale,
        "inertia_scale": inertia_scale,
        "com_offset": com_offset,
        "wheel_radius_scale": wheel_radius_scale,
        "friction_scale": friction_scale,
        "wheel_damping": wheel_damping,
        "wheel_friction": wheel_friction,
        "arm_damping": arm_damping,
        "arm_friction": arm_friction,
        "payload_mass": payload_kg,
        "payload_frame": payload_frame,
    }
    perturbation = dataclasses.replace(base.perturbation, **{k: v for k, v in changes.items() if v is not None})
    return Disturbances(
        pushes=base.pushes + tuple(pushes),
        perturbation=perturbation,
        noise=base.noise if noise is None else _as_noise(noise),
        delay_steps=base.delay_steps if delay_steps is None else int(delay_steps),
        dropout=base.dropout if dropout is None else float(dropout),
        seed=base.seed if seed is None else int(seed),
    )


def _as_noise(noise: SensorNoise | float) -> SensorNoise:
    """A :class:`SensorNoise`, or a number: the scale of the default standard deviations (``--noise SCALE``)."""
    if isinstance(noise, SensorNoise):
        return noise
    from wipmpc.scenarios import checks as ck

    if isinstance(noise, bool) or not (ck.is_finite_number(noise) and 0 <= noise <= 1e3):
        valid = "a scale in [0, 1000] or per-component values"
        raise ConfigError("--noise", f"out of range: {ck.shown(noise)} (valid: {valid})")
    return SensorNoise(scale=float(noise))
