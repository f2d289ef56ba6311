"""The ``[disturbances]`` section of a scenario file -> :class:`~wipmpc.disturbances.Disturbances`."""

from __future__ import annotations

import dataclasses
from typing import Any

from wipmpc.disturbances import (
    COM_WHY,
    DIRECTIONS,
    FORCE_WHY,
    JOINT_DAMPING_WHY,
    JOINT_FRICTION_WHY,
    MAX_JOINT_DAMPING,
    MAX_JOINT_FRICTION,
    NOISE_WHY,
    SCALE_WHY,
    Disturbances,
    Push,
    SensorNoise,
)
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.scenarios.table import Table


def disturbances_from_table(tab: Table) -> Disturbances:
    """Validates a ``[disturbances]`` table (see the module docstring); unknown keys are errors."""
    from wipmpc.scenarios import checks as ck

    seed = ck.bounded(tab, "seed", 0, 0, ck.MAX_SEED, "a 64-bit seed", integer=True, nonnegative=True)
    delay = ck.bounded(tab, "delay_steps", 0, 0, ck.MAX_DELAY_STEPS, "whole control steps", integer=True)
    dropout = ck.bounded(tab, "dropout", 0.0, 0, 0.99, "a probability per step", nonnegative=True)
    noise = SensorNoise()
    if tab.has("noise"):
        if isinstance(tab.raw["noise"], dict):
            nt = tab.table("noise")
            noise = SensorNoise(
                scale=ck.bounded(nt, "scale", 0.0, 0, ck.MAX_SCALE, NOISE_WHY, nonnegative=True),
                q_std=_tuple_or_number(ck.bounded(nt, "q", None, 0, 10.0, NOISE_WHY, many=True, nonnegative=True)),
                nu_std=_tuple_or_number(ck.bounded(nt, "nu", None, 0, 10.0, NOISE_WHY, many=True, nonnegative=True)),
            )
            nt.finish()
        else:
            noise = SensorNoise(scale=ck.bounded(tab, "noise", None, 0, ck.MAX_SCALE, NOISE_WHY, nonnegative=True))
    mm = tab.table("mismatch")
    com = ck.bounded(mm, "com_offset", [0.0, 0.0, 0.0], -1.0, 1.0, COM_WHY, many=True, size=3, allow_scalar=False)
    mismatch = {
        key: ck.bounded(mm, key, 1.0, 0, ck.MAX_SCALE, SCALE_WHY, positive=True)
        for key in ("mass_scale", "inertia_scale", "wheel_radius_scale")
    }
    mismatch["com_offset"] = tuple(com)
    mismatch["friction_scale"] = ck.bounded(mm, "friction_scale", 1.0, 0, ck.MAX_SCALE, SCALE_WHY, nonnegative=True)
    for key, hi, why in (
        ("wheel_damping", MAX_JOINT_DAMPING, JOINT_DAMPING_WHY),
        ("wheel_friction", MAX_JOINT_FRICTION, JOINT_FRICTION_WHY),
        ("arm_damping", MAX_JOINT_DAMPING, JOINT_DAMPING_WHY),
        ("arm_friction", MAX_JOINT_FRICTION, JOINT_FRICTION_WHY),
    ):
        mismatch[key] = ck.bounded(mm, key, 0.0, 0, hi, why, nonnegative=True)
    mm.finish()
    pl = tab.table("payload")
    payload_mass = ck.bounded(pl, "mass", 0.0, 0, ck.MAX_MASS, "a payload [kg]", nonnegative=True)
    payload_frame = pl.string("frame", "right")
    pl.finish()
    raw_pushes = tab.get("push", [])
    if not isinstance(raw_pushes, list):
        raise tab.error("push", "must be an array of tables ([[disturbances.push]])")
    pushes = []
    for k, raw in enumerate(raw_pushes):
        sub = _sub(tab, raw, f"push[{k}]")
        pushes.append(dataclasses.replace(_push_from_table(sub), origin=f"{sub.where}: [{sub.name}]"))
    tab.finish()
    return Disturbances(
        pushes=tuple(pushes),
        perturbation=ModelPerturbation(payload_mass=payload_mass, payload_frame=payload_frame, **mismatch),
        noise=noise,
        delay_steps=delay,
        dropout=dropout,
        seed=seed,
    )


def _sub(tab: Table, raw: Any, name: str) -> Table:
    from wipmpc.scenarios.schema import Table

    return Table(raw, tab.where, f"{tab.name}.{name}")


def _tuple_or_number(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _push_from_table(t: Table) -> Push:
    from wipmpc.scenarios import checks as ck

    time_s = ck.bounded(t, "time", dataclasses.MISSING, 0, 1e7, "a time in the run [s]", nonnegative=True)
    duration = ck.bounded(t, "duration", 0.1, 0, 1e7, "a time in the run [s]", positive=True)
    if t.has("force") == t.has("impulse"):
        raise t.error("force", "give exactly one of force [N] and impulse [N·s]")
    if t.has("force"):
        value = t.get("force")
        if ck.is_finite_number(value) and value < 0:
            raise t.error("force", f'must be > 0, got {value}: the sign is the direction\'s (direction = "backward")')
        force = ck.bounded(t, "force", None, 0, ck.MAX_FORCE, FORCE_WHY, positive=True)
    else:
        force = ck.bounded(t, "impulse", None, 0, ck.MAX_FORCE, FORCE_WHY, positive=True) / duration
        ck.in_range(t._loc("impulse"), force, hi=ck.MAX_FORCE, why=f"impulse / duration is a force; {FORCE_WHY}")
    direction = t.get("direction", "forward")
    if isinstance(direction, str):
        direction = t.string("direction", "forward", choices=DIRECTIONS)
    else:
        vec = t.numbers("direction", size=2, allow_scalar=False)
        if not any(vec):
            raise t.error("direction", "the vector must be nonzero")
        direction = (vec[0], vec[1])
    body = t.string("body", "body")
    t.finish()
    return Push(time_s=time_s, force_n=force, duration_s=duration, direction=direction, body=body)
