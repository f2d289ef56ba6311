"""Large motions (docs/LARGE_MOTIONS.md): alternation metric, bounded reference, trust region,
heading-aware term, step budget; far targets reached without chatter."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from conftest import paper_rows
from oracles import ReferenceISMPC

from wipmpc.chatter import alternating_share
from wipmpc.errors import ConfigError
from wipmpc.ismpc.budget import StepBudget, saturated_stability_projection, stability_projection
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.heading import HeadingSettings, heading_cost, heading_terms
from wipmpc.ismpc.task_reference import ReferenceLimits, bounded_velocity_reference
from wipmpc.ismpc.trust_region import TrustRegion
from wipmpc.metrics import summarize
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import resolve_scenario, scenario_from_dict
from wipmpc.simulation import simulate
from wipmpc.solvers.registry import available_solvers


def _variant(base: str, reference: dict, **mpc: object):
    path = resolve_scenario(base)
    raw = tomllib.loads(path.read_text())
    raw["reference"] = reference
    raw["mpc"] = {**raw.get("mpc", {}), **mpc}
    return build_problem(scenario_from_dict(raw, path))


def _far_setpoint(heading_deg: float, distance: float, **mpc: object):
    a = math.radians(heading_deg)  # P starts at (0.2, 0)
    target = [0.2 + distance * math.cos(a), distance * math.sin(a)]
    return _variant("navigation-setpoint", {"type": "setpoint", "target": target}, **mpc)


# --- the alternation metric ---------------------------------------------------------------------


def test_alternating_share_on_synthetic_signals():
    T = 101
    k = np.arange(T)
    square = np.where(k % 2 == 0, 1.0, -1.0)  # Δτ = ±2 every step
    tau = np.zeros((T, 6))
    tau[:, 0] = square
    assert alternating_share(tau) == pytest.approx(1.0)
    assert alternating_share(0.05 * tau) == 0.0  # |Δτ| = 0.1 < 0.2 N·m
    assert alternating_share(np.c_[np.linspace(0, 10, T), np.sin(k / 10)]) == 0.0  # smooth
    spike = np.zeros((T, 2))
    spike[50, 1] = 1.0  # up then down: one alternating step out of T − 2
    assert alternating_share(spike) == pytest.approx(1 / (T - 2))
    arms = np.zeros((T, 6))
    arms[:, 3] = square  # an arm joint alternating: not a wheel
    assert alternating_share(arms) == 0.0
    assert alternating_share(arms, columns=None) == pytest.approx(1.0)
    assert alternating_share(np.zeros((2, 2))) == 0.0


# --- the bounded velocity reference (16) -----------------------------------------------------------


def test_bounded_reference_respects_its_bounds():
    rng = np.random.default_rng(3)
    N, m, dt = 25, 3, 0.02
    limits = ReferenceLimits(speed=1.5, accel=3.0)
    for _ in range(20):
        r_d = rng.normal(0, 2, (N, m))
        h = rng.normal(0, 2, (N, m))
        r_d_dot = rng.normal(0, 0.5, (N, m))
        r_d_dot *= np.minimum(1.0, 1.2 / np.linalg.norm(r_d_dot, axis=1))[:, None]  # ‖ṙ_d‖ within the speed
        K = rng.uniform(0.5, 2.0, m)
        r_dot0 = rng.normal(0, 1.0, m)
        out = bounded_velocity_reference(r_d, r_d_dot, h, K, r_dot0, dt, limits)
        speed_only = bounded_velocity_reference(r_d, r_d_dot, h, K, r_dot0, dt, ReferenceLimits(speed=1.5))
        assert np.all(np.linalg.norm(speed_only, axis=1) <= 1.5 + 1e-9)
        # the feedback part keeps its direction, only its length changes
        fb, fb_free = speed_only - r_d_dot, K * (r_d - h)
        cos = np.einsum("im,im->i", fb, fb_free) / (np.linalg.norm(fb, axis=1) * np.linalg.norm(fb_free, axis=1))
        np.testing.assert_allclose(cos[np.linalg.norm(fb, axis=1) > 1e-9], 1.0, atol=1e-9)
        # the feedback part moves by at most accel δ per stage, from r_dot0 − ṙ_d(first stage)
        fb = out - r_d_dot
        steps = np.diff(np.vstack([r_dot0 - r_d_dot[0], fb]), axis=0)
        assert np.all(np.linalg.norm(steps, axis=1) <= 3.0 * dt + 1e-9)
    free = bounded_velocity_reference(r_d, r_d_dot, h, K, r_dot0, dt, ReferenceLimits())
    np.testing.assert_allclose(free, r_d_dot + K * (r_d - h))  # no bound: eq. (16)


# --- trust region and heading term ------------------------------------------------------------------


def test_trust_region_grows_on_a_cycle_and_decays_after():
    N, n_u = 10, 3
    tr = TrustRegion(4.0, adaptive=True, W_u=np.ones(n_u))
    u_bar = np.zeros((N, n_u))
    d = np.ones((N, n_u))
    tr.update(u_bar + d, u_bar)
    assert tr.rho == 0.0  # one correction: nothing to compare with
    for k in range(4):  # corrections of alternating sign: a period-2 cycle
        tr.update(u_bar + (-1) ** (k + 1) * d, u_bar)
    assert tr.rho == pytest.approx(4.0)
    for _ in range(200):  # corrections that agree
        tr.update(u_bar + d, u_bar)
    assert tr.rho == 0.0
    fixed = TrustRegion(2.0, adaptive=False, W_u=np.ones(n_u))
    fixed.update(u_bar + d, u_bar)
    assert fixed.rho == 2.0


def test_heading_term_off_in_front_on_behind_and_its_cost_is_the_sum():
    settings = HeadingSettings(weight=5.0)
    q = np.zeros(8)
    theta_bar = np.zeros(25)
    front = np.tile([3.0, 0.2], (25, 1))
    assert heading_terms(q, theta_bar, front, np.array([0.2, 0.0]), settings) is None
    behind = np.tile([-3.0, 0.1], (25, 1))
    beta, omega_r = heading_terms(q, theta_bar, behind, np.array([0.2, 0.0]), settings)
    assert beta == pytest.approx(1.0) and np.all(np.abs(omega_r) == settings.omega_max)
    near = np.tile([0.1, 0.03], (25, 1))  # behind the axle but 0.1 m from P: tracking, no turn
    assert heading_terms(q, theta_bar, near, np.array([0.2, 0.0]), settings) is None
    # (H, g) against the sum Σ w (ω^{k+i} − ω_r)² evaluated directly
    rng = np.random.default_rng(0)
    N, n_u, dt = 25, 6, 0.02
    w, om_r, om0 = rng.uniform(0, 2, N), rng.normal(size=N), 0.3
    H, g = heading_cost(om0, w, om_r, N, n_u, dt)
    for _ in range(3):
        U = rng.normal(size=(N, n_u))
        omega = om0 + dt * np.cumsum(U[:, 1])
        cost = np.sum(w * (omega - om_r) ** 2)
        const = np.sum(w * (om0 - om_r) ** 2)
        x = U.reshape(-1)
        assert 0.5 * x @ H @ x + g @ x == pytest.approx(0.5 * (cost - const), rel=1e-10, abs=1e-12)


# --- closed loop: far targets in any direction --------------------------------------------------------


def test_far_setpoint_behind_reached_without_alternation():
    problem = _far_setpoint(135.0, 3.0)
    result = simulate(problem, duration_s=20.0)
    log = result.log
    assert result.status == "ok", result.message
    assert log.tracking_error[-1] < 5e-3
    assert alternating_share(log.tau_commanded) <= 0.02
    assert np.all(np.abs(log.tau_commanded) <= log.tau_limit + 1e-6)


def test_paper_controller_alternates_on_the_same_setpoint():
    """The same run without the bounded reference and trust region: the chatter the options remove."""
    # the paper's controller on the paper's grid (δ_p = δ): on the files' coarser grid the unbounded
    # velocity reference (16) cycles even with the heading linearization (docs/LARGE_MOTIONS.md)
    paper = {"reference_speed": 0, "reference_accel": 0, "trust_region": 0, "heading_weight": 0, "stage_dt": 0.02}
    paper["K"] = 1.0  # K = I, the paper's (16)
    problem = _far_setpoint(45.0, 3.0, heading_linearization=False, **paper)
    log = simulate(problem, duration_s=4.0).log
    assert alternating_share(log.tau_commanded) > 0.3
    # the heading linearization alone takes most of it away
    log = simulate(_far_setpoint(45.0, 3.0, **paper), duration_s=4.0).log
    assert alternating_share(log.tau_commanded) < 0.1


def test_hand_target_behind_reached():
    problem = _variant("hand-posture", {"type": "setpoint", "target": [-0.6, 0.0, 0.9]})
    result = simulate(problem, duration_s=8.0)
    assert result.status == "ok", result.message
    assert result.log.tracking_error[-1] < 0.01
    assert alternating_share(result.log.tau_commanded) <= 0.02


# --- paths agree with the options active ---------------------------------------------------------------


def test_paths_agree_with_trust_region_and_heading_active():
    problem = _far_setpoint(150.0, 3.0, trust_region_adaptive=False, trust_region=1.0)
    base = paper_rows(problem.config)
    configs = {"fast": base, "reference": dataclasses.replace(base, solver="quadprog")}
    if "piqp" in available_solvers():
        configs["sparse"] = dataclasses.replace(base, formulation="sparse", solver="piqp")
    ctrls = {
        k: (ReferenceISMPC if k == "reference" else ISMPC)(problem.robot, problem.task, problem.reference, c)
        for k, c in configs.items()
    }
    plant = ReducedModelPlant(problem.robot)
    plant.reset(problem.initial_state)
    state = plant.state
    r_d = problem.reference.evaluate(np.zeros(1))[0]
    h0 = problem.task.value(state.q)
    assert heading_terms(state.q, np.zeros(25), np.tile(r_d, (25, 1)), h0, base.heading) is not None  # it acts
    for k in range(15):
        previous = ctrls["fast"].previous
        plans = {}
        for name, c in ctrls.items():
            c.restore(previous)
            plans[name] = c.plan(k * base.dt, state)
        np.testing.assert_allclose(plans["reference"].tau_commanded, plans["fast"].tau_commanded, atol=1e-7)
        if "sparse" in plans:
            np.testing.assert_allclose(plans["sparse"].tau_commanded, plans["fast"].tau_commanded, atol=1e-5)
        state = plant.step(plans["fast"].tau, base.dt)


# --- the step budget ------------------------------------------------------------------------------------


def test_over_budget_steps_fall_back_and_keep_the_stability_row():
    problem = _far_setpoint(90.0, 2.0)
    config = dataclasses.replace(problem.config, step_budget=StepBudget(budget_ms=1e-9, hard=True))
    ctrl = ISMPC(problem.robot, problem.task, problem.reference, config)
    plant = ReducedModelPlant(problem.robot)
    plant.reset(problem.initial_state)
    state = plant.state
    for k in range(10):
        plan = ctrl.plan(k * config.dt, state)
        if k == 0:  # no previous plan to fall back on: the first step solves, and counts as an overrun
            assert plan.qp_ok
        else:
            assert not plan.qp_ok and plan.qp_status == "over budget"
        A, b = plan.qp.A[:, : plan.U.size], plan.qp.b
        np.testing.assert_allclose(A @ plan.U.reshape(-1), b, atol=1e-8)  # eq. (13) holds
        assert np.all(np.abs(plan.tau) <= problem.robot.tau_limit)
        state = plant.step(plan.tau, config.dt)
    assert ctrl.overruns == 10 and ctrl.qp_failures == 0
    assert abs(state.q[3]) < 0.5
    budget_problem = dataclasses.replace(problem, config=config)
    result = simulate(budget_problem, duration_s=0.2)
    summary = summarize(result, budget_problem)
    assert summary.overruns == result.log.t.size and summary.qp_failures == 0
    assert summary.to_dict()["overruns"] == summary.overruns


def test_stability_projection_is_the_closest_point_on_the_row():
    rng = np.random.default_rng(1)
    U_bar, a, W = rng.normal(size=(5, 3)), rng.normal(size=15), rng.uniform(0.1, 2, 3)
    U = stability_projection(U_bar, a, 0.7, W)
    assert a @ U.reshape(-1) == pytest.approx(0.7)
    w = np.tile(W, 5)
    for _ in range(5):  # any other point of the row is farther in the W metric
        z = rng.normal(size=15)
        z -= (a @ z) / (a @ a) * a
        other = U.reshape(-1) + 0.1 * z
        assert np.sum(w * (other - U_bar.reshape(-1)) ** 2) >= np.sum(w * (U - U_bar).reshape(-1) ** 2) - 1e-12
    np.testing.assert_array_equal(stability_projection(U_bar, None, None, W), U_bar)


def test_a_saturated_first_torque_stays_on_the_stability_row():
    """The fallback's first input is the one of the torque the motors give (saturated), the rest meets (13)."""
    rng = np.random.default_rng(4)
    N, n_u = 6, 4
    U_bar, a, W = rng.normal(size=(N, n_u)), rng.normal(size=N * n_u), rng.uniform(0.1, 2, n_u)
    P = np.eye(n_u) + 0.1 * rng.normal(size=(n_u, n_u))  # Ψ̄₀⁻¹
    Pa = rng.normal(size=n_u)  # Ψ̄₀⁻¹ᾱ₀
    limit = np.full(n_u, 0.5)
    b = 40.0  # far from Ū: the plain projection's first torque is past its limits
    plain = stability_projection(U_bar, a, b, W)
    assert np.any(np.abs(P @ plain[0] - Pa) > limit)
    U = saturated_stability_projection(U_bar, a, b, W, P, Pa, limit)
    tau0 = P @ U[0] - Pa
    np.testing.assert_allclose(tau0, np.clip(P @ plain[0] - Pa, -limit, limit), atol=1e-12)
    assert a @ U.reshape(-1) == pytest.approx(b)
    # the later inputs: the closest to Ū's on the row given u⁰
    np.testing.assert_allclose(U[1:], stability_projection(U_bar[1:], a[n_u:], b - a[:n_u] @ U[0], W), atol=1e-12)
    # within its limits the first torque is left as the plain projection has it
    near = saturated_stability_projection(U_bar, a, a @ U_bar.reshape(-1) + 0.01, W, P, Pa, np.full(n_u, 1e3))
    np.testing.assert_array_equal(near, stability_projection(U_bar, a, a @ U_bar.reshape(-1) + 0.01, W))


def test_new_mpc_keys_are_validated():
    with pytest.raises(ConfigError, match="reference_speed"):
        _far_setpoint(0.0, 2.0, reference_speed=-1.0)
    with pytest.raises(ConfigError, match="solver_iterations"):
        _far_setpoint(0.0, 2.0, solver_iterations=2.5)
    p = _far_setpoint(0.0, 2.0, reference_speed=0, step_budget_ms=4.0, heading_weight=0)
    assert not np.isfinite(p.config.reference_limits.speed)
    assert p.config.step_budget.budget_ms == 4.0 and p.config.heading.weight == 0.0
