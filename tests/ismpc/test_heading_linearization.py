"""The task velocity linearized in the heading too (``heading_linearization``, docs/LARGE_MOTIONS.md).

J(q)ν ≈ J(q̄)ν + ∂(Jν̄)/∂θ (θ − θ̄): the closed form of ∂(Jν)/∂θ against finite differences, the
condensed, sparse and per-stage QPs with the term on and off, and the long-horizon runs that
cycled without it.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from conftest import paper_rows
from oracles import lockstep

from wipmpc.chatter import alternating_share
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario, resolve_scenario, scenario_from_dict
from wipmpc.simulation import simulate
from wipmpc.tasks.task import Task


@pytest.mark.parametrize("name", ["navigation-sine", "helix"])
def test_closed_form_heading_derivative_equals_finite_differences(name):
    """World-point tasks: ∂(J ν)/∂θ = E J ν and ∂h/∂θ = E (h − base) equal the Task base's central differences."""
    problem = build_problem(load_scenario(name))
    task, robot = problem.task, problem.robot
    rng = np.random.default_rng(3)
    q = np.tile(problem.initial_state.q, (6, 1))
    q[:, :3] += rng.uniform(-1, 1, (6, 3))
    q[:, 3] += rng.uniform(-0.3, 0.3, 6)
    q[:, 4:] += rng.uniform(-0.5, 0.5, (6, robot.n_a))
    nu = rng.normal(size=(6, robot.nv))
    _, J = task.values_and_jacobians(q)
    closed = task.heading_derivative(q, nu, J)
    generic = Task.heading_derivative(task, q, nu, J)
    assert np.max(np.abs(closed)) > 0.1  # not a vacuous comparison
    np.testing.assert_allclose(closed, generic, atol=1e-6)
    h, _ = task.values_and_jacobians(q)
    closed = task.heading_position_derivative(q, h)
    generic = Task.heading_position_derivative(task, q, h)
    assert np.max(np.abs(closed)) > 0.1
    np.testing.assert_allclose(closed, generic, atol=1e-6)


@pytest.mark.parametrize("on", [True, False])
def test_every_formulation_builds_the_same_qp_with_and_without_the_term(on):
    """On a fast turn (θ moves 0.05 rad a step) the three QPs agree, and the term changes the plan."""
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["reference"] = {"type": "sine", "speed": 1.2, "amplitude": 0.2, "wavelength": 2.0, "start": [0.1, 0.0]}
    problem = build_problem(scenario_from_dict(raw, path))
    base = dataclasses.replace(paper_rows(problem.config), heading_linearization=on)
    configs = {
        "reference": dataclasses.replace(base, solver="quadprog"),
        "fast": base,
        "sparse": dataclasses.replace(base, formulation="sparse", solver="piqp"),
        "other": dataclasses.replace(base, heading_linearization=not on),
    }
    plans = lockstep(problem, configs, steps=40)
    for k, ref in enumerate(plans["reference"]):
        np.testing.assert_allclose(plans["fast"][k].U, ref.U, atol=1e-8)
        np.testing.assert_allclose(plans["sparse"][k].tau_commanded, ref.tau_commanded, atol=2e-5)
    gap = max(np.max(np.abs(o.U - r.U)) for o, r in zip(plans["other"], plans["reference"]))
    assert gap > 1e-3


def test_long_horizon_fast_sine_does_not_cycle():
    """N = 50 on a 1.2 m/s sine from rest: without the term the plans cycle (a test of the contrast
    would double the time; docs/LARGE_MOTIONS.md has 646 mm and 99 % alternation); with it, ≤ 20 mm."""
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["reference"] = {"type": "sine", "speed": 1.2, "amplitude": 0.2, "wavelength": 2.0, "start": [0.1, 0.0]}
    raw["mpc"]["horizon"] = 50
    problem = build_problem(scenario_from_dict(raw, path))
    assert problem.config.heading_linearization  # the default
    log = simulate(problem, duration_s=10.0).log
    err = log.tracking_error[log.t >= 5.0]
    assert float(np.sqrt(np.mean(err**2))) <= 0.020
    assert alternating_share(log.tau_commanded) <= 0.02
