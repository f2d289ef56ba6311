"""The extension examples run: a figure-eight reference type and a hands-midpoint task, each in one file."""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wipmpc.errors import ConfigError, WipmpcError
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario, scenario_from_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def figure8():
    """The namespace of examples/custom_reference.py, imported (its type registered), not run."""
    from wipmpc.references import REFERENCES

    ns = runpy.run_path(str(EXAMPLES / "custom_reference.py"), run_name="example_custom_reference")
    yield ns
    REFERENCES.remove("figure8")


@pytest.fixture(scope="module")
def midpoint():
    """The namespace of examples/custom_task.py, imported (its type registered), not run."""
    from wipmpc.tasks import TASKS

    ns = runpy.run_path(str(EXAMPLES / "custom_task.py"), run_name="example_custom_task")
    yield ns
    TASKS.remove("hands_midpoint")


def _toml(ns: dict, replace: dict[str, str]) -> dict:
    import tomllib

    text = ns["SCENARIO"]
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return tomllib.loads(text)


def test_figure_eight_is_tracked(figure8):
    """8 s of the figure-eight after a 4 s catch-up: balanced, P within 2 cm RMS of the path."""
    summary = figure8["main"](duration_s=8.0)
    assert summary["status"] == "ok" and summary["sim_time_s"] == pytest.approx(8.0)
    assert summary["tracking_error_m"]["rms_after_transient"] < 0.02
    assert summary["qp_failures"] == 0


def test_figure_eight_velocity_is_the_derivative(figure8):
    """ṙ_d of the registered type against central differences of r_d."""
    ref = figure8["FigureEight"](center=(0.3, -0.1), width=0.8, height=0.5, period=7.0)
    t = np.linspace(0.0, 10.0, 41)
    eps = 1e-6
    fd = (ref.evaluate(t + eps)[0] - ref.evaluate(t - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(ref.evaluate(t)[1], fd, atol=1e-7)
    np.testing.assert_allclose(ref.evaluate(np.array([0.0]))[0][0], (0.3, -0.1))


def test_figure_eight_parameters_are_checked_by_the_type(figure8):
    """The type's own check (positive width) and the schema's generic ones (unknown key) both apply."""
    path = Path("figure8.toml")
    with pytest.raises(ConfigError, match=r"\[reference\] width: must be > 0"):
        scenario_from_dict(_toml(figure8, {"width = 1.0": "width = -1.0"}), path)
    with pytest.raises(ConfigError, match=r"\[reference\] wdth: unknown key"):
        scenario_from_dict(_toml(figure8, {"width = 1.0": "wdth = 1.0"}), path)


def test_box_is_carried(midpoint):
    """3 s of carrying after a 3 s catch-up: balanced, the hands' midpoint within 3 cm RMS."""
    summary = midpoint["main"](duration_s=6.0)
    assert summary["status"] == "ok" and summary["sim_time_s"] == pytest.approx(6.0)
    assert summary["tracking_error_m"]["rms_after_transient"] < 0.03
    assert summary["qp_failures"] == 0


def test_midpoint_jacobian_matches_finite_differences(midpoint, robot):
    """J(q) ν = d/dt h(q) along q̇ of eq. (1), at seeded random configurations."""
    from tests.conftest import random_state
    from wipmpc.dynamics.reduced_model import q_dot

    task = midpoint["HandsMidpointTask"](robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, nu = random_state(rng, robot)
        qd = q_dot(q, nu)
        eps = 1e-6
        fd = (task.value(q + eps * qd) - task.value(q - eps * qd)) / (2 * eps)
        np.testing.assert_allclose(task.jacobian(q) @ nu, fd, atol=1e-6)
    hand = build_problem(load_scenario("hand-sine")).task  # the right hand alone: half of the sum
    q, _ = random_state(rng, robot)
    left = midpoint["HandsMidpointTask"](robot, ("left", "left"))
    np.testing.assert_allclose(0.5 * (hand.value(q) + left.value(q)), task.value(q), atol=1e-12)


def test_midpoint_keys_are_checked_by_the_task(midpoint):
    """The task type validates its own [task] keys; unknown frames fail when the robot is known."""
    path = Path("carry-box.toml")
    with pytest.raises(ConfigError, match=r"\[task\] frames: needs 2 different frames"):
        scenario_from_dict(_toml(midpoint, {'frames = ["right", "left"]': 'frames = ["left", "left"]'}), path)
    with pytest.raises(ConfigError, match=r"\[task\] frames: needs 2 frame names"):
        scenario_from_dict(_toml(midpoint, {'frames = ["right", "left"]': "frames = 3"}), path)
    scenario = scenario_from_dict(_toml(midpoint, {'frames = ["right", "left"]': 'frames = ["right", "nose"]'}), path)
    with pytest.raises(WipmpcError, match=r"\[task\] frames: unknown frame 'nose'"):
        build_problem(scenario)


def test_example_runs_as_a_script():
    """``python examples/custom_task.py`` with the duration from the environment prints its outcome."""
    env = {**os.environ, "WIPMPC_EXAMPLE_DURATION": "3"}
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "custom_task.py")], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("carry-box: ok after 3.0 s, RMS tracking error")  # the criterion met


def test_own_loop_example_balances_and_tracks():
    """``examples/own_loop.py``: the controller alone in a user's loop (no simulator, no CLI)."""
    import re

    out = subprocess.run([sys.executable, str(EXAMPLES / "own_loop.py")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    pitch, error = (
        float(v) for v in re.search(r"pitch ([-+\d.]+) rad, tracking error ([\d.]+) mm", out.stdout).groups()
    )
    assert abs(pitch) < 0.3 and error < 30.0
