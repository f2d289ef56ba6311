"""The controller's input: checked shapes and time, and lost measurements bridged (wipmpc.ismpc.measurement)."""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.controller import ISMPC
from wipmpc.problem import build_problem
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario


@pytest.fixture(scope="module")
def helix():
    return build_problem(load_scenario("helix"))


def _controller(problem) -> tuple[ISMPC, RobotState]:
    c = ISMPC(problem.robot, problem.task, problem.reference, problem.config)
    q0 = np.zeros(problem.robot.nq)
    q0[3] = c.pitch.equilibrium_pitch(q0)
    return c, RobotState(q=q0, nu=np.zeros(problem.robot.nv))


@pytest.mark.parametrize(
    ("t", "q_size", "nu_size", "says"),
    [
        (0.0, 5, 7, "state.q has shape (5,); this robot's q = (x, y, θ, φ, q_a) has 8 entries"),
        (0.0, 8, 8, "state.nu has shape (8,); this robot's ν = (v, ω, v_φ, v_a) has 7 entries"),
        (float("nan"), 8, 7, "t must be a finite time in seconds, got nan"),
        ("soon", 8, 7, "t must be a time in seconds (a real number), got 'soon'"),
    ],
)
def test_bad_step_input_raises_one_clear_error(helix, t, q_size, nu_size, says):
    c, x0 = _controller(helix)
    with pytest.raises(ValueError, match=r"^ISMPC\.step: ") as e:
        c.step(t, RobotState(q=np.resize(x0.q, q_size), nu=np.zeros(nu_size)))
    assert says in str(e.value)


def test_lost_first_measurement_does_not_poison_the_controller(helix):
    """A NaN state before any plan (nothing to bridge from) gives zero torque; the next finite step plans."""
    c, x0 = _controller(helix)
    nan = RobotState(q=np.full(x0.q.size, np.nan), nu=np.full(x0.nu.size, np.nan))
    first = c.plan(0.0, nan)
    assert not first.qp_ok and first.qp_status == "no measurement" and np.all(first.tau == 0.0)
    assert c.qp_failures == 0  # a lost measurement is no QP failure
    second = c.plan(0.02, x0)
    assert second.qp_ok and np.all(np.isfinite(second.tau)) and not second.predicted_state
    assert c.posture is None or np.all(np.isfinite(c.posture.p0))


def test_bridged_state_is_the_model_prediction(helix):
    """On the exact model the bridge x̂(t_k) equals what the plant reached, and the plan says it was predicted."""
    from wipmpc.plants.reduced import ReducedModelPlant

    c, x0 = _controller(helix)
    plant = ReducedModelPlant(helix.robot)
    plant.reset(x0)
    dt = helix.config.dt
    for k in range(10):
        plant.step(c.step(k * dt, plant.state), dt)
    nan = RobotState(q=np.full(x0.q.size, np.nan), nu=np.full(x0.nu.size, np.nan))
    plan = c.plan(10 * dt, nan)
    assert plan.predicted_state and plan.measured is None and plan.qp_ok
    np.testing.assert_allclose(plan.prediction.q[0], plant.state.q, atol=1e-4)
    np.testing.assert_allclose(plan.prediction.nu[0], plant.state.nu, atol=1e-3)


def test_bridge_stops_after_dropout_steps(helix):
    c, x0 = _controller(helix)
    c.step(0.0, x0)
    nan = RobotState(q=np.full(x0.q.size, np.nan), nu=np.full(x0.nu.size, np.nan))
    n = helix.config.dropout_steps
    plans = [c.plan((k + 1) * helix.config.dt, nan) for k in range(n + 1)]
    assert all(p.predicted_state and p.qp_ok for p in plans[:n])
    assert not plans[n].predicted_state and not plans[n].qp_ok and np.all(plans[n].tau == 0.0)
    assert plans[n].qp_status == "no measurement"


@pytest.mark.parametrize(("dropout", "bound_mm"), [(0.1, 8.0)])
def test_lost_measurements_with_noise_and_model_error_keep_tracking(dropout, bound_mm):
    """10 % of the measurements lost, with sensor noise, on a plant unlike the model (reduced plant).

    Measured: 4.3 mm at 10 % against 3.3 mm without losses (reduced plant, noise 1, navigation-sine);
    before the estimator paired the measurements across a gap, 15.7 mm; before the bridge, zero torque
    at each loss: helix fell.
    """
    common = dict(noise=1.0, seed=2, mass_scale=1.1, inertia_scale=1.1, com_offset=(0.02, 0.0, 0.0))
    lost = run_scenario("navigation-sine", plots=False, dropout=dropout, **common)
    kept = run_scenario("navigation-sine", plots=False, **common)
    s, s0 = lost.summary.to_dict(), kept.summary.to_dict()
    assert s["status"] == "ok" and not s["fell"]
    assert s["tracking_error_m"]["rms_after_transient"] < bound_mm / 1e3
    assert s["tracking_error_m"]["rms_after_transient"] < 2.0 * s0["tracking_error_m"]["rms_after_transient"]
    assert s["disturbances"]["dropout"] == dropout
    lost, bridged = s["disturbances"]["measurements_lost"], s["disturbances"]["measurements_bridged"]
    assert 0.05 * 500 < lost < 0.15 * 500 and lost - 1 <= bridged <= lost  # only a lost first one is not
    assert s0["disturbances"]["measurements_lost"] == 0


def test_bad_dropout_values_are_one_line_errors(tmp_path):
    from wipmpc.errors import ConfigError
    from wipmpc.scenarios.schema import SCENARIO_DIR

    with pytest.raises(ConfigError, match=r"--dropout: out of range: 1\.5"):
        run_scenario("navigation-sine", plots=False, dropout=1.5, duration=0.1)
    text = (SCENARIO_DIR / "navigation-sine.toml").read_text()
    for edit, says in (
        (text.replace("[mpc]", "[mpc]\ndropout_steps = -1"), "dropout_steps"),
        (text.replace("[mpc]", "[mpc]\ndropout_steps = 2.5"), "dropout_steps"),
        (text + "\n[disturbances]\ndropout = 2\n", "dropout"),
    ):
        path = tmp_path / "s.toml"
        path.write_text(edit)
        with pytest.raises(ConfigError, match=says) as e:
            run_scenario(path, plots=False)
        assert "\n" not in str(e.value)
