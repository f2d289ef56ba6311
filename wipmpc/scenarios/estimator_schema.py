"""The ``[estimator]`` section of a scenario file (disturbance estimation, :mod:`wipmpc.ismpc.estimator`).

Every key is optional::

    [estimator]
    enabled = true                # offset-free IS-MPC: estimate and compensate w
    process_noise = 1e-2          # Q [N², (N·m)²] per control step: one number or one per ν entry
    measurement_noise = 1.0       # R, the same shapes (> 0)
    initial_covariance = 0.05     # P₀, the same shapes
    delay_steps = 0               # the sensor latency [control steps], if known ([mpc] latency_steps sets it too)
    friction = true               # also estimate joint damping/friction [default: iff model_joint_friction = false]

The sizes of lists are checked against the robot (ν has 3 + n_a entries) by :func:`check_sizes`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from wipmpc.errors import ConfigError
from wipmpc.ismpc.estimator import EstimatorConfig

if TYPE_CHECKING:
    from wipmpc.scenarios.schema import Table

KEYS = ("process_noise", "measurement_noise", "initial_covariance")


def estimator_from_table(tab: Table) -> EstimatorConfig:
    """Validates an ``[estimator]`` table: variances ≥ 0 (R > 0), unknown keys are errors."""
    default = EstimatorConfig()
    values = {}
    for key in KEYS:
        value = tab.numbers(
            key, getattr(default, key), nonnegative=key != "measurement_noise", positive=key == "measurement_noise"
        )
        values[key] = tuple(value) if isinstance(value, list) else value
    enabled = tab.boolean("enabled", True)
    delay = tab.number("delay_steps", 0, integer=True, nonnegative=True)
    friction = tab.boolean("friction") if tab.has("friction") else None
    tab.finish()
    return EstimatorConfig(enabled=enabled, delay_steps=delay, friction=friction, **values)  # type: ignore[arg-type]


def check_sizes(config: EstimatorConfig, nv: int, where: str) -> None:
    """Every list in ``config`` has ``nv`` entries (one per ν coordinate: v, ω, v_φ, v_a).

    Raises:
        ConfigError: A list has another length.
    """
    for key in KEYS:
        value = getattr(config, key)
        if isinstance(value, tuple) and len(value) != nv:
            raise ConfigError(
                where, f"[estimator] {key} needs {nv} entries (v, ω, v_φ, v_a) for this robot, got {len(value)}"
            )
