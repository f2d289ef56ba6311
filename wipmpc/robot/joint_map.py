"""The joint map: which URDF joints are the wheels, the actuated body joints and the hands.

A small TOML file beside the makers' URDF (see ``wipmpc/robot/data/alter_ego.toml``); read,
checked and resolved (built-in robot names, paths) here, before any model is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.robot.joint_dynamics import model_friction_flag
from wipmpc.scenarios.checks import is_finite_number, shown

DATA_DIR = Path(__file__).parent / "data"


@dataclass(frozen=True)
class JointMap:
    """Which joints of a URDF are the wheels, the actuated body joints and the hands.

    Attributes:
        urdf_path: The URDF file.
        wheel_right: Joint name of the wheel at negative body y.
        wheel_left: Joint name of the wheel at positive body y.
        actuated: Names of the actuated body joints q_a, in order.
        hands: Hand frame names by label ("right", "left", ...).
        locked: Values [rad or m] of joints to lock; unnamed joints are locked at 0.
        wheel_radius: Override of R [m], or None to read the wheel's collision geometry.
        half_track: Override of a [m], or None to use the wheel joint origins.
        torque_limits: Overrides of τ_M by joint name [N·m] (the fix for a URDF's placeholder efforts).
        velocity_limits: Overrides of the URDF's <limit velocity> by joint name [rad/s].
        source: The map file, for messages.
        model_joint_friction: Whether the controller models the URDF's joint damping and friction
            (else only the plants apply them and the disturbance estimator must absorb them).
    """

    urdf_path: Path
    wheel_right: str
    wheel_left: str
    actuated: tuple[str, ...]
    hands: dict[str, str]
    locked: dict[str, float]
    wheel_radius: float | None = None
    half_track: float | None = None
    torque_limits: dict[str, float] | None = None
    source: str = "<code>"
    velocity_limits: dict[str, float] | None = None
    model_joint_friction: bool = True


def builtin_robots() -> list[str]:
    """Names of the robot descriptions shipped with wipmpc."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def resolve_robot_file(name_or_path: str, relative_to: Path | None = None, where: str = "") -> Path:
    """Returns the joint-map file of a built-in robot name or of a path.

    Args:
        name_or_path: A built-in robot name or a joint-map path.
        relative_to: The folder a relative path is resolved from (the scenario file's).
        where: Who named it (the scenario file and key), for messages.

    Raises:
        UnknownNameError: Neither a built-in name nor an existing file.
        ConfigError: A path (with a folder or a .toml suffix) that does not exist.
    """
    if name_or_path in builtin_robots():
        return DATA_DIR / f"{name_or_path}.toml"
    path = Path(name_or_path)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if path.is_file():
        return path
    if path.suffix == ".toml" or "/" in name_or_path or path.is_dir():
        folder = (
            f" (resolved from {relative_to})"
            if relative_to is not None and not Path(name_or_path).is_absolute()
            else ""
        )
        raise ConfigError(
            where or name_or_path, f"no joint-map file {path}{folder}; built-in robots: {', '.join(builtin_robots())}"
        )
    raise UnknownNameError("robot", name_or_path, builtin_robots() + ["<path to a joint-map .toml>"], where)


def _positive(where: str, key: str, value: object) -> float:
    if not is_finite_number(value) or float(value) <= 0:  # type: ignore[arg-type]
        raise ConfigError(where, f"'{key}' must be a positive number, got {shown(value)}")
    return float(value)  # type: ignore[arg-type]


def load_joint_map(path: Path) -> JointMap:
    """Reads and validates a joint-map TOML file.

    Raises:
        ConfigError: The file is unreadable, malformed or lacks a key.
    """
    from wipmpc.scenarios.table import read_toml

    raw = read_toml(Path(path), "robot joint map")
    return joint_map_from_dict(raw, base_dir=Path(path).parent, where=str(path))


def joint_map_from_dict(raw: dict, base_dir: Path, where: str) -> JointMap:
    """Validates a joint map given as a dictionary (a TOML table)."""
    known = {"urdf", "wheels", "actuated", "hands", "locked", "wheel_radius", "half_track"}
    known |= {"torque_limits", "velocity_limits"}
    known |= {"model_joint_friction"}
    for key in raw:
        if key not in known:
            raise ConfigError(where, f"unknown key '{key}'; valid: {', '.join(sorted(known))}")
    if not isinstance(raw.get("urdf"), str):
        raise ConfigError(where, "missing key 'urdf' (path of the URDF file, relative to this file)")
    wheels = raw.get("wheels")
    if (
        not isinstance(wheels, dict)
        or not isinstance(wheels.get("right"), str)
        or not isinstance(wheels.get("left"), str)
    ):
        raise ConfigError(where, "[wheels] needs 'right' and 'left' joint names")
    extra = sorted(set(wheels) - {"right", "left"})
    if extra:
        raise ConfigError(where, f"unknown key '{extra[0]}' in [wheels]; valid: right, left")
    actuated = raw.get("actuated", [])
    if not isinstance(actuated, list) or not all(isinstance(a, str) for a in actuated):
        raise ConfigError(where, "'actuated' must be a list of joint names")
    if len(set(actuated)) != len(actuated):
        raise ConfigError(where, "'actuated' names a joint twice")
    hands = raw.get("hands", {})
    if not isinstance(hands, dict) or not all(isinstance(v, str) for v in hands.values()):
        raise ConfigError(where, "[hands] must map labels to frame names")
    locked = raw.get("locked", {})
    if not isinstance(locked, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in locked.values()
    ):
        raise ConfigError(where, "[locked] must map joint names to numbers")
    limits = raw.get("torque_limits")
    if limits is not None:
        if not isinstance(limits, dict):
            raise ConfigError(where, "[torque_limits] must map joint names to numbers")
        limits = {k: _positive(where, f"torque_limits.{k}", v) for k, v in limits.items()}
    speeds = raw.get("velocity_limits")
    if speeds is not None:
        if not isinstance(speeds, dict):
            raise ConfigError(where, "[velocity_limits] must map joint names to numbers [rad/s]")
        speeds = {k: _positive(where, f"velocity_limits.{k}", v) for k, v in speeds.items()}
    if not all(is_finite_number(v) and abs(v) <= 100 for v in locked.values()):
        raise ConfigError(where, "[locked] values must be finite joint positions within ±100 [rad or m]")
    radius = raw.get("wheel_radius")
    track = raw.get("half_track")
    return JointMap(
        urdf_path=(base_dir / raw["urdf"]).resolve(),
        wheel_right=wheels["right"],
        wheel_left=wheels["left"],
        actuated=tuple(actuated),
        hands=dict(hands),
        locked={k: float(v) for k, v in locked.items()},
        wheel_radius=None if radius is None else _positive(where, "wheel_radius", radius),
        half_track=None if track is None else _positive(where, "half_track", track),
        torque_limits=limits,
        source=where,
        velocity_limits=speeds,
        model_joint_friction=model_friction_flag(raw, where),
    )
