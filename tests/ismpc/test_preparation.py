"""The real-time iteration's preparation (ISMPC.prepare): the same step, its feedback shorter."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from wipmpc.criterion import parse_criterion
from wipmpc.ismpc.controller import ISMPC
from wipmpc.problem import build_problem
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario

LOOSE = parse_criterion("rms:10", "test")  # a short run's verdict is not the point (and off-track adds ℓ's grid)

CASES = {
    # a hand task with the torque rows linearized in the posture and the posture margin
    "helix": ("helix", {}),
    # a ground task (reference feed-forward) with a model error: ŵ and θ̂ move every step, the
    # adaptation rewrites the model now and then (before the preparation)
    "navigation-sine, CoM +3 cm, 1 kg": ("navigation-sine", {"com_offset": (0.03, 0.0, 0.0), "payload_kg": 1.0}),
    # the joint friction estimated (the prepared ∂rnea/∂v without it, added at the step)
    "hand-circle, friction": (
        "hand-circle",
        {"wheel_damping": 1.0, "wheel_friction": 0.5, "arm_damping": 0.1, "arm_friction": 0.05},
    ),
    # a prediction stage longer than the control interval (eq. (8) interpolated)
    "navigation-sine, stage_dt": ("navigation-sine", {"stage_dt": 0.04}),
    # a known latency (the state predicted forward) and sensor noise
    "helix, latency, noise": ("helix", {"delay_steps": 1, "latency_steps": 1, "noise": 1.0}),
    # the sparse QP (the same StageData from the prepared and the fresh parts)
    "helix, sparse": ("helix", {"formulation": "sparse"}),
    # no estimator: nothing moves between a preparation and its step (made without the sensitivity)
    "navigation-sine, no estimator": ("navigation-sine", {"estimator": False}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_prepared_loop_commands_the_torques_of_an_unprepared_one(name):
    scenario, overrides = CASES[name]
    runs = [
        run_scenario(
            scenario, duration=1.2, transient=0.6, plant="reduced", plots=False, prepare=p, criterion=LOOSE, **overrides
        )
        for p in (False, True)
    ]
    plain, prepared = (r.simulation.log for r in runs)
    assert plain.t.size == prepared.t.size == round(1.2 / runs[0].problem.config.dt) + 1
    # to rounding as the loop carries it: 2e-14 N·m (navigation-sine, helix) to 1.6e-8 (hand-circle with its
    # friction estimated, over 100 steps); with the prepared ∂rnea/∂q left at the old estimate's v̇_φ instead
    # of moved, 7e-4 and 0.12 N·m
    np.testing.assert_allclose(prepared.tau_commanded, plain.tau_commanded, rtol=0, atol=1e-6)
    used = np.isfinite(prepared.extra["preparation_ms"])
    assert used[1:].all(), "a step found no preparation made for it"  # θ̂ is written between steps
    assert "preparation_ms" not in plain.extra
    summary = runs[1].summary
    assert summary.preparation_ms is not None and summary.preparation_ms.median > 0.0
    assert runs[0].summary.preparation_ms is None


def _controller(name: str = "helix") -> tuple[ISMPC, object]:
    problem = build_problem(load_scenario(name))
    return ISMPC(problem.model_robot, problem.model_task, problem.reference, problem.config), problem


def test_a_preparation_serves_only_the_step_it_was_made_for():
    ctrl, problem = _controller()
    dt, state = problem.config.dt, problem.initial_state
    ctrl.prepare()  # before any step: nothing to prepare from
    assert ctrl._prepared is None
    ctrl.plan(0.0, state)
    ctrl.prepare()
    assert "preparation" in ctrl.plan(dt, state).timing_ms
    previous = ctrl.previous
    ctrl.prepare()
    ctrl.restore(previous)  # another previous plan: linearized afresh
    assert "preparation" not in ctrl.plan(2 * dt, state).timing_ms
    ctrl.prepare()
    ctrl.pitch.model_changed()  # an adaptation rewrote the inertias
    assert "preparation" not in ctrl.plan(3 * dt, state).timing_ms
    ctrl.prepare()
    ctrl.reset()
    assert ctrl._prepared is None
    plain, problem = _controller("navigation-sine")  # no estimator: the samples are made without the sensitivity
    plain = ISMPC(problem.model_robot, problem.model_task, problem.reference, replace(problem.config, estimator=None))
    plain.plan(0.0, problem.initial_state)
    plain.prepare()
    plain.pitch.set_disturbance(np.full(plain.robot.nv, 0.3))  # a model change the samples cannot follow
    assert "preparation" not in plain.plan(dt, problem.initial_state).timing_ms
    # a step at another time than prepared for evaluates its own reference: the same plan as unprepared
    ctrl.plan(0.0, state)
    ctrl.prepare(t_next=dt)
    previous = ctrl.previous
    late = ctrl.plan(1.5 * dt, state)
    ctrl.restore(previous)
    fresh = ctrl.plan(1.5 * dt, state)
    np.testing.assert_allclose(late.tau_commanded, fresh.tau_commanded, rtol=0, atol=1e-10)


def test_the_preparation_moves_work_out_of_the_step():
    """What the step no longer does: the prepared samples' Pinocchio passes and the task's Jacobians."""
    ctrl, problem = _controller()
    dt, state = problem.config.dt, problem.initial_state
    ctrl.plan(0.0, state)
    calls = {"n": 0}
    task = ctrl.task
    original = type(task).values_and_jacobians

    def counted(self, q):
        calls["n"] += q.shape[0]
        return original(self, q)

    type(task).values_and_jacobians = counted
    try:
        ctrl.prepare()
        prepared = calls["n"]
        ctrl.plan(dt, state)
        assert calls["n"] == prepared == problem.config.horizon  # the step evaluated none of them
        assert ctrl._prepared is None  # used once
    finally:
        type(task).values_and_jacobians = original
