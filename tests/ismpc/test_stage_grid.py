"""A prediction grid coarser than the control interval (``[mpc] stage_dt``, δ_p ≥ δ).

The auxiliary trajectory (8) resampled δ later, the three formulations building the same QP on
such a grid, the preview it buys on a fast sine at the paper's N = 25, and the one-line errors of
a stage shorter than a control step.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from conftest import paper_rows
from oracles import lockstep

from wipmpc.errors import ConfigError
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.prediction import Trajectory, auxiliary_trajectory
from wipmpc.problem import build_problem
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario, resolve_scenario, scenario_from_dict
from wipmpc.simulation import simulate


def _linear_trajectory(N: int, dt_p: float, rng: np.random.Generator) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """States affine in time on the grid τ_j = j δ_p, random inputs; (trajectory, q slope, ν slope)."""
    tau = dt_p * np.arange(N + 1)[:, None]
    q0, dq = rng.normal(size=6), rng.normal(size=6)
    nu0, dnu = rng.normal(size=5), rng.normal(size=5)
    traj = Trajectory(q=q0 + tau * dq, nu=nu0 + tau * dnu, u=rng.normal(size=(N, 4)))
    return traj, dq, dnu


def test_unit_shift_is_the_papers_eq_8():
    """shift = 1 (δ_p = δ): samples 2..N then the last repeated, inputs 1..N−1 then the last repeated."""
    rng = np.random.default_rng(0)
    prev, _, _ = _linear_trajectory(10, 0.02, rng)
    q, nu = rng.normal(size=6), rng.normal(size=5)
    aux = auxiliary_trajectory(q, nu, prev)
    np.testing.assert_array_equal(aux.q, np.vstack([q, prev.q[2:], prev.q[-1]]))
    np.testing.assert_array_equal(aux.nu, np.vstack([nu, prev.nu[2:], prev.nu[-1]]))
    np.testing.assert_array_equal(aux.u, np.vstack([prev.u[1:], prev.u[-1]]))


@pytest.mark.parametrize("shift", [0.25, 0.5, 0.02 / 0.036])
def test_fractional_shift_resamples_the_previous_plan_delta_later(shift):
    """On a grid of δ_p the new sample i is the previous plan at time i δ_p + δ: exact for states
    affine in time (clamped at the last sample), and each input is the one in force then (ZOH)."""
    N, dt_p = 12, 0.036
    rng = np.random.default_rng(1)
    prev, dq, dnu = _linear_trajectory(N, dt_p, rng)
    q, nu = rng.normal(size=6), rng.normal(size=5)
    aux = auxiliary_trajectory(q, nu, prev, shift)
    t_new = np.minimum((np.arange(1, N + 1) + shift) * dt_p, N * dt_p)  # on the previous plan's clock
    np.testing.assert_allclose(aux.q[1:], prev.q[0] + t_new[:, None] * dq, atol=1e-12)
    np.testing.assert_allclose(aux.nu[1:], prev.nu[0] + t_new[:, None] * dnu, atol=1e-12)
    np.testing.assert_array_equal(aux.q[0], q)
    starts = (np.arange(N) + shift) * dt_p  # start of new stage i on the previous clock
    held = np.minimum((starts / dt_p + 1e-9).astype(int), N - 1)
    np.testing.assert_array_equal(aux.u, prev.u[held])
    assert held[0] == 0 and held[-1] == N - 1


def test_every_formulation_builds_the_same_qp_on_a_coarse_grid():
    """δ_p = 1.8 δ on the 1.2 m/s sine: the condensed, sparse and per-stage QPs agree step by step."""
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["reference"] = {"type": "sine", "speed": 1.2, "amplitude": 0.2, "wavelength": 2.0, "start": [0.1, 0.0]}
    raw["mpc"]["stage_dt"] = 0.036
    problem = build_problem(scenario_from_dict(raw, path))
    base = paper_rows(problem.config)
    assert base.delta_p == pytest.approx(0.036) and base.dt == pytest.approx(0.02)
    configs = {
        "reference": dataclasses.replace(base, solver="quadprog"),
        "fast": base,
        "sparse": dataclasses.replace(base, formulation="sparse", solver="piqp"),
        "paper-grid": dataclasses.replace(base, stage_dt=None),
    }
    plans = lockstep(problem, configs, steps=30)
    for k, ref in enumerate(plans["reference"]):
        np.testing.assert_allclose(plans["fast"][k].U, ref.U, atol=1e-8)
        np.testing.assert_allclose(plans["sparse"][k].tau_commanded, ref.tau_commanded, atol=2e-5)
    gap = max(np.max(np.abs(o.U - r.U)) for o, r in zip(plans["paper-grid"], plans["reference"]))
    assert gap > 1e-3  # the grid changes the plan


def test_a_scenario_without_stage_dt_gets_the_robots_preview():
    """No ``[mpc] stage_dt``: N δ_p = 3.5 / λ_u* (wipmpc.ismpc.defaults), on ALTER-EGO the shipped files' 0.036 s."""
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    assert raw["mpc"]["stage_dt"] == pytest.approx(0.036)
    del raw["mpc"]["stage_dt"]
    cfg = build_problem(scenario_from_dict(raw, path)).config
    assert cfg.delta_p == pytest.approx(0.036, abs=5e-4) and cfg.preview_s == pytest.approx(25 * cfg.delta_p)


def test_the_prediction_spans_n_stages_of_delta_p():
    """The plan's roll-out is N stages of δ_p: the base moves ≈ v N δ_p over it when driving straight."""
    problem = build_problem(load_scenario("navigation-sine"))
    cfg = problem.config
    assert cfg.delta_p == pytest.approx(0.036) and cfg.preview_s == pytest.approx(25 * 0.036)
    from wipmpc.ismpc.controller import ISMPC

    ctrl = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    state = problem.initial_state
    nu = state.nu.copy()
    nu[0] = 0.5  # driving at 0.5 m/s
    plan = ctrl.plan(0.0, dataclasses.replace(state, nu=nu))
    pred = plan.prediction
    v = pred.nu[:, 0]
    travelled = float(np.sum(np.hypot(*np.diff(pred.q[:, :2], axis=0).T)))  # along the predicted path
    # the trapezoid of the predicted speeds over N stages of δ_p is the distance (to second order)
    assert travelled == pytest.approx(cfg.delta_p * float(np.sum(0.5 * (v[1:] + v[:-1]))), rel=0.02)
    assert travelled > 0.25 * 0.5 * cfg.preview_s


def test_fast_sine_at_n_25_is_tracked_on_the_shipped_files_grid():
    """1.2 m/s, A = 0.2 m, λ = 2 m (2.8 m/s² peak lateral acceleration) from rest at N = 25: RMS after
    5 s ≤ 20 mm with the files' δ_p = 0.036 s (docs/LARGE_MOTIONS.md: 22.3 mm on the paper's grid, δ_p = δ)."""
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["reference"] = {"type": "sine", "speed": 1.2, "amplitude": 0.2, "wavelength": 2.0, "start": [0.1, 0.0]}
    problem = build_problem(scenario_from_dict(raw, path))
    assert problem.config.horizon == 25 and problem.config.delta_p > problem.config.dt
    log = simulate(problem, duration_s=10.0).log
    err = log.tracking_error[log.t >= 5.0]
    assert float(np.sqrt(np.mean(err**2))) <= 0.020


def test_stage_shorter_than_a_control_step_is_a_one_line_error():
    with pytest.raises(ConfigError, match="stage_dt"):
        ISMPCConfig(dt=0.02, stage_dt=0.01)
    with pytest.raises(ConfigError, match="stage_dt"):
        ISMPCConfig(dt=0.02, stage_dt=float("nan"))
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["mpc"]["stage_dt"] = 0.5  # > 10 δ
    with pytest.raises(ConfigError) as e:
        build_problem(scenario_from_dict(raw, path))
    assert "[mpc] stage_dt" in str(e.value) and "\n" not in str(e.value)
    raw["mpc"]["stage_dt"] = "fast"
    with pytest.raises(ConfigError, match="stage_dt"):
        scenario_from_dict(raw, path)


def test_summary_states_the_grid(tmp_path):
    result = run_scenario("navigation-setpoint", duration=0.2, stage_dt=0.03)
    assert result.summary.stage_dt_s == pytest.approx(0.03)
    result = run_scenario("navigation-setpoint", duration=0.2, stage_dt=0.02)
    assert result.summary.stage_dt_s == pytest.approx(0.02)
