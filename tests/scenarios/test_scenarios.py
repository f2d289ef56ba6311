"""Every shipped scenario loads, validates, builds and uses the paper's constants (Sect. V)."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from wipmpc.cli.main import main
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import SCENARIO_DIR, builtin_scenarios, load_scenario

REQUIRED = (
    "navigation-sine",
    "navigation-circle",
    "navigation-setpoint",
    "helix",
    "hand-circle",
    "hand-posture",
    "arm-limit",
)
# Sect. V-A (navigation) and V-B (loco-manipulation): W_r, W_u, W_p, W_v; K = I everywhere.
PAPER_WEIGHTS = {
    "navigation": (50.0, [0.05, 0.05, 1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 1]),
    "hand_position": (20.0, [0.1, 0.025, 0.05, 0.01, 1, 1], [1e-4, 0.8, 1, 1], [0.01, 0.1, 1, 1]),
}


def test_the_required_scenarios_are_shipped_and_listed() -> None:
    assert set(REQUIRED) <= set(builtin_scenarios())
    res = CliRunner().invoke(main, ["list"])
    assert res.exit_code == 0, res.output
    for name in REQUIRED:
        assert name in res.output


@pytest.mark.parametrize("name", builtin_scenarios())
def test_scenario_loads_validates_and_builds(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.name == name
    assert scenario.description
    problem = build_problem(scenario)
    assert problem.reference.dim == problem.task.dim
    r_d, r_d_dot = problem.reference.evaluate(np.linspace(0.0, scenario.simulation.duration, 7))
    assert np.all(np.isfinite(r_d)) and np.all(np.isfinite(r_d_dot))
    assert problem.config.stability_constraint  # the ablation is a run flag, not a file
    assert problem.config.state_limits is not None
    assert 0.0 <= scenario.simulation.transient < scenario.simulation.duration


@pytest.mark.parametrize("name", builtin_scenarios())
def test_scenario_uses_the_paper_constants(name: str) -> None:
    problem = build_problem(load_scenario(name))
    cfg = problem.config
    assert cfg.horizon == 25 and cfg.dt == pytest.approx(0.02)  # T_c = 0.5 s, δ = 0.02 s
    np.testing.assert_allclose(cfg.K, 2.0)  # ours: K = 2 I (the paper: I; docs/LARGE_MOTIONS.md)
    W_r, W_u, W_p, W_v = PAPER_WEIGHTS[problem.task.kind]
    np.testing.assert_allclose(cfg.W_r, W_r)
    np.testing.assert_allclose(cfg.W_u, W_u)
    np.testing.assert_allclose(cfg.W_p, W_p)
    np.testing.assert_allclose(cfg.W_v, W_v)
    np.testing.assert_allclose(cfg.q_a_preferred, 0.0)
    assert cfg.W_pitch == 0.0  # the paper's cost: no pitch term (the horizon study's baseline adds one)
    if problem.task.kind == "navigation":
        assert problem.task.d == pytest.approx(0.2)


def test_pitch_weight_is_read_from_the_weights_table() -> None:
    """[weights] W_pitch (the pitch-regulation baseline) defaults to 0, the paper's cost, and must be ≥ 0."""
    import tomllib

    from wipmpc.errors import ConfigError
    from wipmpc.scenarios.schema import scenario_from_dict

    raw = tomllib.loads((SCENARIO_DIR / "navigation-sine.toml").read_text())
    assert build_problem(scenario_from_dict(raw, SCENARIO_DIR / "x.toml")).config.W_pitch == 0.0
    raw["weights"]["W_pitch"] = 2.5
    assert build_problem(scenario_from_dict(raw, SCENARIO_DIR / "x.toml")).config.W_pitch == 2.5
    raw["weights"]["W_pitch"] = -1.0
    with pytest.raises(ConfigError, match="W_pitch: must be ≥ 0"):
        scenario_from_dict(raw, SCENARIO_DIR / "x.toml")


@pytest.mark.parametrize("name", builtin_scenarios())
def test_scenario_file_explains_its_choices(name: str) -> None:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    comments = [line for line in text.splitlines() if "#" in line]
    assert len(comments) >= 3, "a scenario file says (in comments) where its parameters come from"


def test_reference_starts_where_the_scenario_says() -> None:
    # navigation-circle: P starts on the circle at (0.2, 0) heading +x.
    problem = build_problem(load_scenario("navigation-circle"))
    r, r_dot = problem.reference.evaluate(np.array([0.0]))
    np.testing.assert_allclose(r[0], problem.task.value(problem.initial_state.q), atol=1e-9)
    assert r_dot[0, 0] > 0 and abs(r_dot[0, 1]) < 1e-9
    # arm-limit: the target is above what the arm can reach with the shoulder at its limit.
    problem = build_problem(load_scenario("arm-limit"))
    q = problem.initial_state.q.copy()
    q[4:6] = [problem.robot.q_a_upper[0], 0.14]  # shoulder at its limit, forearm vertical
    highest = problem.task.value(q)[2]
    assert problem.reference.evaluate(np.array([0.0]))[0][0, 2] > highest + 0.03


@pytest.mark.parametrize("name", ["navigation-setpoint", "hand-circle"])
def test_short_closed_loop_runs_are_balanced(name: str) -> None:
    from wipmpc.simulation import simulate

    problem = build_problem(load_scenario(name))
    result = simulate(problem, duration_s=0.4)
    assert result.status == "ok", result.message
    assert result.qp_failures == 0
    assert np.all(np.abs(result.log.tau) <= problem.robot.tau_limit + 1e-9)


@pytest.mark.parametrize("name", builtin_scenarios())
def test_without_the_stability_constraint_the_robot_falls_at_n_25(name: str) -> None:
    import warnings

    from wipmpc.simulation import simulate

    scenario = load_scenario(name).with_overrides(mpc={"stability_constraint": False})
    assert scenario.mpc.horizon == 25
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the linearization overflows as it falls
        result = simulate(build_problem(scenario), duration_s=2.0)
    assert result.status == "fell", f"{name} stayed up for 2 s without the stability constraint"


def test_hand_sine_holds_the_right_elbow_at_its_torque_limit() -> None:
    """The saturation demo: the first strokes put the elbow at +τ_M, exactly, balanced (Fig. 7)."""
    from wipmpc.simulation import simulate

    problem = build_problem(load_scenario("hand-sine"))
    result = simulate(problem, duration_s=5.0)
    assert result.status == "ok", result.message
    assert result.qp_failures == 0
    log = result.log
    elbow = problem.robot.actuator_names.index("right_elbow_joint")
    limit = problem.robot.tau_limit[elbow]
    at_limit = log.tau[:, elbow] >= limit * (1 - 1e-6)
    assert at_limit.sum() >= 20  # ≥ 0.4 s at the limit in the first 5 s (the 10 s run: 23 %)
    assert np.all(np.abs(log.tau_commanded) <= problem.robot.tau_limit + 1e-6)  # (15) holds: no clipping needed
