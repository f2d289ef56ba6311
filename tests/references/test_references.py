"""Reference trajectories: the ``line`` type (a line at constant velocity, optional sinusoid)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wipmpc.errors import ConfigError
from wipmpc.references import REFERENCE_TYPES
from wipmpc.references.trajectories import Line
from wipmpc.scenarios.schema import SCENARIO_DIR, scenario_from_dict


def test_line_is_start_plus_velocity_times_t() -> None:
    ref = Line(start=(0.2, -0.1), velocity=(0.3, 0.1))
    t = np.array([0.0, 1.0, 2.5])
    r, r_dot = ref.evaluate(t)
    assert ref.dim == 2 and REFERENCE_TYPES["line"] is Line
    np.testing.assert_allclose(r, [[0.2, -0.1], [0.5, 0.0], [0.95, 0.15]])
    np.testing.assert_allclose(r_dot, np.tile([0.3, 0.1], (3, 1)))


def test_line_with_sinusoid_and_its_derivative() -> None:
    ref = Line(start=(0.37, -0.189, 0.85), velocity=(0.3, 0.0, 0.0), amplitude=(0.0, 0.0, 0.1), period=5 / 3)
    r, r_dot = ref.evaluate(np.array([0.0, 5 / 12, 5 / 6]))  # start, top of the stroke, back on the line
    assert ref.dim == 3
    np.testing.assert_allclose(r[:, 2], [0.85, 0.95, 0.85], atol=1e-12)
    np.testing.assert_allclose(r[:, 0], [0.37, 0.37 + 0.125, 0.37 + 0.25])
    np.testing.assert_allclose(r_dot[0], [0.3, 0.0, 0.1 * 2 * np.pi / (5 / 3)])
    t = np.linspace(0.0, 4.0, 41)
    eps = 1e-6
    fd = (ref.evaluate(t + eps)[0] - ref.evaluate(t - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(ref.evaluate(t)[1], fd, atol=1e-8)


def _raw(**reference) -> dict:
    import tomllib

    raw = tomllib.loads((SCENARIO_DIR / "hand-sine.toml").read_text())
    raw["reference"] = {"type": "line", **reference}
    return raw


def test_line_scenario_validation() -> None:
    path = Path("x.toml")
    ok = scenario_from_dict(_raw(start=[0.3, 0.0, 0.8], velocity=[0.3, 0.0, 0.0]), path)
    assert ok.reference.params == {"start": (0.3, 0.0, 0.8), "velocity": (0.3, 0.0, 0.0)}
    with pytest.raises(ConfigError, match="velocity: missing key"):
        scenario_from_dict(_raw(start=[0.3, 0.0, 0.8]), path)
    with pytest.raises(ConfigError, match="velocity: needs 3 entries"):
        scenario_from_dict(_raw(start=[0.3, 0.0, 0.8], velocity=[0.3, 0.0]), path)
    with pytest.raises(ConfigError, match="amplitude: needs 3 entries"):
        scenario_from_dict(_raw(start=[0.3, 0.0, 0.8], velocity=[0.3, 0.0, 0.0], amplitude=[0.1]), path)
    with pytest.raises(ConfigError, match="period: must be nonzero"):
        scenario_from_dict(_raw(start=[0.3, 0.0, 0.8], velocity=[0.3, 0.0, 0.0], period=0.0), path)
