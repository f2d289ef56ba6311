"""The disturbance options of ``wipmpc run`` (``--push``, ``--noise``, ``--payload``, ...) as text -> overrides."""

from __future__ import annotations

import math
from typing import Any

from wipmpc.disturbances import SensorNoise, parse_push_option
from wipmpc.errors import ConfigError
from wipmpc.robot.perturbation import JOINT_FRICTION_KEYS


def parse_noise_option(text: str, where: str = "--noise") -> SensorNoise:
    """Reads ``SCALE`` or ``Q_1,...,Q_nq/NU_1,...,NU_nv`` (standard deviations per component).

    Raises:
        ConfigError: Not numbers, or negative.
    """
    try:
        if "/" in text:
            q_text, nu_text = text.split("/", 1)
            q = tuple(float(v) for v in q_text.split(","))
            nu = tuple(float(v) for v in nu_text.split(","))
            values = q + nu
        else:
            values = (float(text),)
    except ValueError as e:
        raise ConfigError(where, f"expected SCALE or Q_1,...,Q_nq/NU_1,...,NU_nv, got '{text}'") from e
    if not all(math.isfinite(v) and 0 <= v <= 100 for v in values):
        raise ConfigError(where, f"standard deviations (or their scale) must be in [0, 100], got '{text}'")
    if "/" in text:
        return SensorNoise(q_std=q, nu_std=nu)
    return SensorNoise(scale=values[0])


def parse_joint_friction_option(text: str, where: str = "--joint-friction") -> dict[str, float]:
    """Reads ``DAMPING,COULOMB[,ARM_DAMPING,ARM_COULOMB]``: the plant's extra joint friction.

    DAMPING [N·m·s/rad] and COULOMB [N·m] go on each wheel joint, ARM_DAMPING and ARM_COULOMB
    (default 0) on each joint of q_a; the ranges are checked by :func:`with_overrides`.

    Raises:
        ConfigError: Not 2 or 4 finite numbers.
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as e:
        raise ConfigError(where, f"expected DAMPING,COULOMB[,ARM_DAMPING,ARM_COULOMB], got '{text}'") from e
    if len(values) not in (2, 4) or not all(math.isfinite(v) for v in values):
        raise ConfigError(where, f"expected 2 or 4 finite numbers DAMPING,COULOMB[,ARM_...], got '{text}'")
    values += [0.0] * (4 - len(values))
    return dict(zip(JOINT_FRICTION_KEYS, values, strict=True))


def cli_overrides(
    pushes: tuple[str, ...] = (),
    payload: str | None = None,
    mass_scale: float | None = None,
    inertia_scale: float | None = None,
    com_offset: str | None = None,
    wheel_radius_scale: float | None = None,
    friction_scale: float | None = None,
    joint_friction: str | None = None,
    noise: str | None = None,
    delay: int | None = None,
    dropout: float | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """The keyword arguments of :func:`with_overrides` given by the ``wipmpc run`` options (as text).

    Raises:
        ConfigError: An option is malformed (named in the message).
    """
    out: dict[str, Any] = {}
    if pushes:
        out["pushes"] = tuple(parse_push_option(text) for text in pushes)
    if payload is not None:
        mass_text, _, frame = payload.partition(":")
        try:
            out["payload_kg"] = float(mass_text)
        except ValueError as e:
            raise ConfigError("--payload", f"expected KG[:FRAME], got '{payload}'") from e
        if frame:
            out["payload_frame"] = frame
    if com_offset is not None:
        try:
            offset = tuple(float(v) for v in com_offset.split(","))
        except ValueError as e:
            raise ConfigError("--com-offset", f"expected X,Y,Z [m], got '{com_offset}'") from e
        if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
            raise ConfigError("--com-offset", f"expected 3 finite numbers X,Y,Z [m], got '{com_offset}'")
        out["com_offset"] = offset
    if joint_friction is not None:
        out.update(parse_joint_friction_option(joint_friction))
    if noise is not None:
        out["noise"] = parse_noise_option(noise)
    values = {
        "mass_scale": mass_scale,
        "inertia_scale": inertia_scale,
        "wheel_radius_scale": wheel_radius_scale,
        "friction_scale": friction_scale,
        "delay_steps": delay,
        "dropout": dropout,
        "seed": seed,
    }
    out.update({k: v for k, v in values.items() if v is not None})
    return out
