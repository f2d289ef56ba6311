"""Run i of a campaign: its parameters drawn from ``default_rng([seed, i])``, and the command that repeats it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wipmpc.criterion import Criterion
from wipmpc.disturbances import DIRECTIONS, Disturbances, Push, SensorNoise
from wipmpc.experiments.campaign.spec import Campaign
from wipmpc.robot.perturbation import JOINT_FRICTION_KEYS, ModelPerturbation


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
        criterion: The campaign's acceptance criterion, or None for the scenario's.
        disturbances: The sampled disturbances (its seed draws the sensor noise).
        sampled: The sampled parameters, flat, for the table.
        latency_steps: The latency the controller is told (the drawn delay when the campaign says
            ``latency_known``, else 0).
        estimate_friction: The estimator's ``friction`` setting, or None for the scenario's.
        velocity_noise: The estimator's ``velocity_noise`` (σ_ν), or None for the scenario's.
        observer: The estimator's ``observer`` (the state observer on/off), or None for the scenario's.
        adaptation: The estimator's inertial adaptation on/off, or None for the scenario's.
        identify_delay: The estimator's ``identify_delay`` (an untold latency identified), or None.
        urdf_friction: The joint friction written into the robot's URDF (``friction_known``: the
            drawn values, known to the controller; the disturbances then add none), or None.
        controller_model: The controller's model, "nominal" or "plant" (the campaign's).
    """

    index: int
    base_seed: int
    scenario: str
    plant: str
    duration_s: float | None
    transient_s: float | None
    max_tracking_error_m: float | None
    criterion: Criterion | None
    disturbances: Disturbances
    sampled: dict[str, Any]
    latency_steps: int = 0
    estimate_friction: bool | None = None
    velocity_noise: float | None = None
    observer: bool | None = None
    adaptation: bool | None = None
    identify_delay: bool | None = None
    urdf_friction: dict[str, float] | None = None
    controller_model: str = "nominal"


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
    latency = delay if c.latency_known else 0  # known latency: no draw, run i keeps its parameters
    # the joint friction last, so that the campaigns without it keep their draws (constants draw nothing)
    wheel_damping = c.wheel_damping.sample(rng)
    wheel_friction = c.wheel_friction.sample(rng)
    if c.arm_friction_share is not None:
        arm_damping, arm_friction = c.arm_friction_share * wheel_damping, c.arm_friction_share * wheel_friction
    else:
        arm_damping, arm_friction = c.arm_damping.sample(rng), c.arm_friction.sample(rng)
    dropout = c.dropout.sample(rng)  # after the friction: the campaigns without it keep their draws
    joint = {"wheel_damping": wheel_damping, "wheel_friction": wheel_friction}
    joint |= {"arm_damping": arm_damping, "arm_friction": arm_friction}
    urdf_friction = joint if c.friction_known and any(joint.values()) else None
    extra = {k: 0.0 for k in joint} if c.friction_known else joint  # the plant's friction beyond the URDF's
    disturbances = Disturbances(
        pushes=tuple(pushes),
        perturbation=ModelPerturbation(
            mass_scale=mass_scale,
            inertia_scale=inertia_scale,
            com_offset=com,  # type: ignore[arg-type]
            wheel_radius_scale=wheel,
            payload_mass=payload,
            payload_frame=c.payload_frame,
            **extra,
        ),
        noise=SensorNoise(scale=noise),
        delay_steps=delay,
        dropout=dropout,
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
        "latency_steps": latency,
        "push_impulse_ns": float(sum(p.impulse_ns for p in pushes)),
        "push_time_s": pushes[0].time_s if pushes else None,
        "push_direction": _direction_text(pushes[0].direction) if pushes else None,
    }
    if c.draws_joint_friction:
        sampled.update(joint)
    if dropout > 0:
        sampled["dropout"] = dropout
    return RunSpec(
        index=index,
        base_seed=c.seed,
        scenario=c.scenarios[index % len(c.scenarios)],
        plant=c.plant,
        duration_s=c.duration_s,
        transient_s=c.transient_s,
        max_tracking_error_m=c.max_tracking_error_m,
        criterion=c.criterion,
        disturbances=disturbances,
        sampled=sampled,
        latency_steps=latency,
        estimate_friction=c.estimate_friction,
        velocity_noise=c.velocity_noise,
        observer=c.observer,
        adaptation=c.adaptation,
        identify_delay=c.identify_delay,
        urdf_friction=urdf_friction,
        controller_model=c.controller_model,
    )


def _direction_text(direction: str | tuple[float, float]) -> str:
    if isinstance(direction, str):
        return direction
    return f"{math.degrees(math.atan2(direction[1], direction[0])) % 360:.0f} deg"


def reproduce_command(spec: RunSpec) -> str:
    """A ``wipmpc run`` command line that repeats this run alone."""
    d = spec.disturbances
    p = d.perturbation
    parts = ["wipmpc run", spec.scenario, f"--plant {spec.plant}"]
    if spec.duration_s is not None:
        parts.append(f"--duration {spec.duration_s!r}")
    if spec.transient_s is not None:
        parts.append(f"--transient {spec.transient_s!r}")
    if spec.criterion is not None:
        parts.append(f"--criterion {spec.criterion.kind}:{spec.criterion.bound!r}")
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
    if spec.latency_steps:
        parts.append(f"--latency {spec.latency_steps}")
    if d.dropout > 0:
        parts.append(f"--dropout {d.dropout!r}")
    extra = (p.wheel_damping, p.wheel_friction, p.arm_damping, p.arm_friction)
    if any(extra):
        parts.append("--joint-friction " + ",".join(repr(float(v)) for v in extra))
    if spec.urdf_friction:
        values = (spec.urdf_friction.get(k, 0.0) for k in JOINT_FRICTION_KEYS)
        parts.append("--urdf-friction " + ",".join(repr(float(v)) for v in values))
    if spec.estimate_friction is not None:
        parts.append("--friction-estimate" if spec.estimate_friction else "--no-friction-estimate")
    if spec.velocity_noise is not None:
        parts.append(f"--velocity-noise {spec.velocity_noise!r}")
    if spec.observer is not None:
        parts.append("--observer" if spec.observer else "--no-observer")
    if spec.adaptation is not None:
        parts.append("--adaptation" if spec.adaptation else "--no-adaptation")
    if spec.identify_delay is not None:
        parts.append("--identify-latency" if spec.identify_delay else "--no-identify-latency")
    if spec.controller_model != "nominal":
        parts.append(f"--controller-model {spec.controller_model}")
    return " ".join(parts)
