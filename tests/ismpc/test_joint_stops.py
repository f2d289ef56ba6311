"""Arm joints held on a mechanical stop (``[mpc] joint_stops``, :mod:`wipmpc.ismpc.joint_stops`).

A joint its load presses into a stop with about its motor's most is kept there in the plan (input
fixed at 0, its torque row on the stop's side dropped: λ ≥ 0 gives the rest), its motor applies τ_M
away from the stop, and the estimator does not learn the stop's reaction as a model error.
"""

from __future__ import annotations

import numpy as np
import pytest

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.adaptation import AdaptationConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.estimator import EstimatorConfig, make_estimator
from wipmpc.ismpc.joint_stops import JointStops, StopSettings, pinned_rows
from wipmpc.problem import build_problem
from wipmpc.run import apply_overrides
from wipmpc.scenarios.schema import load_scenario

LOWER, UPPER, TAU = np.array([-1.0, -0.2]), np.array([3.0, 2.0]), np.array([6.0, 1.1])


def _stops(load: list[float], q_a=(0.0, -0.19), v_a=(0.0, 0.0), stops: JointStops | None = None) -> np.ndarray:
    stops = stops or JointStops(LOWER, UPPER, TAU)
    q = np.r_[np.zeros(4), q_a]
    nu = np.r_[np.zeros(3), v_a]
    return stops.update(q, nu, lambda _: np.asarray(load, dtype=float) * TAU)


def test_a_joint_pressed_into_its_stop_at_its_motors_most_is_held():
    assert list(_stops([0.0, 0.96])) == [0, 1]  # the elbow, 0.01 rad above its lower limit
    assert list(_stops([0.0, 0.9])) == [0, 0]  # its motor holds it with margin
    assert list(_stops([0.0, -0.96])) == [0, 0]  # pulled away from the stop: the motor's
    assert list(_stops([0.0, 0.96], q_a=(0.0, -0.1))) == [0, 0]  # 0.1 rad away: not on it
    assert list(_stops([0.0, 0.96], v_a=(0.0, 0.5))) == [0, 0]  # moving off it
    assert list(_stops([0.0, -0.96], q_a=(0.0, 1.98))) == [0, -1]  # the upper stop, pushing −


def test_a_held_joint_is_released_below_the_release_share_or_out_of_the_band():
    s = StopSettings()
    stops = JointStops(LOWER, UPPER, TAU, s)
    _stops([0.0, 0.96], stops=stops)
    assert stops.side[1] == 1 and stops.holds == 1
    assert _stops([0.0, 0.85], stops=stops)[1] == 1  # hysteresis: still held between release and hold
    assert _stops([0.0, 0.85], v_a=(0.0, 0.3), stops=stops)[1] == 1  # bouncing on the soft stop: held
    assert _stops([0.0, s.release - 0.01], stops=stops)[1] == 0
    _stops([0.0, 0.96], stops=stops)
    assert _stops([0.0, 0.96], q_a=(0.0, -0.2 + s.band + 0.01), stops=stops)[1] == 0
    assert stops.holds == 2
    stops.reset()
    assert not stops.side.any() and stops.holds == 0


def test_the_holding_torque_is_only_computed_near_a_limit():
    stops = JointStops(LOWER, UPPER, TAU)

    def never(_):
        raise AssertionError("called far from every limit")

    assert not stops.update(np.r_[np.zeros(4), 1.0, 0.5], np.zeros(5), never).any()
    assert not stops.update(np.r_[np.zeros(4), np.nan, 0.5], np.zeros(5), never).any()


def test_pinned_rows_select_each_held_input_at_every_stage():
    N, n_u = 3, 6
    rows = pinned_rows(np.array([0, 1, 0, -1]), N, n_u)
    assert rows.shape == (2 * N, N * n_u)
    U = np.arange(N * n_u, dtype=float).reshape(N, n_u)
    np.testing.assert_array_equal(rows @ U.reshape(-1), np.r_[U[:, 3], U[:, 5]])


def _raised_arm(joint_stops: bool):
    """helix's controller on links × 1.3 (its own model), the right arm straight forward, the elbow on its stop."""
    scenario = apply_overrides(
        load_scenario("helix"), joint_stops=joint_stops, controller_model="plant", mass_scale=1.3, inertia_scale=1.3
    )
    problem = build_problem(scenario)
    robot = problem.controller_robot
    ctrl = ISMPC(robot, problem.controller_task, problem.reference, problem.config)
    q = problem.initial_state.q.copy()
    q[4], q[5] = np.pi / 2, robot.q_a_lower[1]  # the right shoulder horizontal, the elbow straight on its limit
    q[3] = ctrl.pitch.equilibrium_pitch(q)
    return ctrl, ctrl.plan(0.0, RobotState(q=q, nu=np.zeros(robot.nv))), robot


def test_the_plan_keeps_a_held_elbow_on_its_stop_and_lets_the_stop_carry_it():
    _, plan, robot = _raised_arm(True)
    assert plan.qp_ok
    assert list(plan.on_stop) == [0, 1, 0, 0]
    np.testing.assert_allclose(plan.U[:, 3], 0.0, atol=1e-9)  # u of the right elbow at every stage
    assert plan.tau[3] == pytest.approx(robot.tau_limit[3])  # its motor's most, away from the stop
    # the QP's rows hold (the elbow's upper rows are out of it), and the first stage's modelled elbow
    # torque, eq. (17), is beyond τ_M: what the stop gives
    assert plan.qp.max_violation(plan.qp_solution) < 1e-6
    tau_0 = plan.model.Psi_inv[0] @ plan.U[0] - plan.model.Psi_inv_alpha[0]
    assert tau_0[3] > 1.05 * robot.tau_limit[3]
    others = [0, 1, 2, 4, 5]
    assert np.all(np.abs(tau_0[others]) <= robot.tau_limit[others] + 1e-6)


def test_without_stops_the_plan_holds_every_load_with_the_motors():
    _, plan, robot = _raised_arm(False)
    assert plan.on_stop is None
    assert plan.qp.max_violation(plan.qp_solution) < 1e-6
    tau_0 = plan.model.Psi_inv[0] @ plan.U[0] - plan.model.Psi_inv_alpha[0]
    assert np.all(np.abs(tau_0) <= robot.tau_limit + 1e-6)
    assert tau_0[3] == pytest.approx(robot.tau_limit[3], abs=1e-6)  # the elbow's row binds: it shapes the plan


def _offset(residual, force):
    return lambda *a: residual(*a) + force


def test_held_rows_keep_the_stops_reaction_out_of_the_estimate():
    """A constant extra force on the elbow row and on v: ŵ learns both, or v's only while the elbow is held."""
    problem = build_problem(load_scenario("helix"))
    robot = problem.robot
    q, nu = problem.initial_state.q.copy(), np.zeros(robot.nv)

    class _Plan:
        def __init__(self, t):
            self.t, self.tau, self.measured, self.predicted_state = t, np.zeros(robot.n_u), RobotState(q, nu), False

    force = np.zeros(robot.nv)
    force[0], force[4] = 5.0, 0.5  # [N] on v, [N·m] on the right elbow (ŵ is bounded by τ_M there)
    for held in (False, True):
        est = make_estimator(robot, EstimatorConfig(adaptation=AdaptationConfig(enabled=False)))
        if held:
            est.hold_rows(np.array([4]))
        dt = 0.02
        est.residual = _offset(est.residual, force)  # the plant as the model plus `force`
        for k in range(100):
            est.update((k + 1) * dt, RobotState(q, nu), _Plan(k * dt))
        assert est.w[0] == pytest.approx(5.0, rel=0.05)
        assert est.w[4] == (pytest.approx(0.0, abs=1e-9) if held else pytest.approx(0.5, rel=0.05))


@pytest.mark.parametrize("joint_stops", [True, False])
def test_helix_under_heavy_links_raises_the_arm_straight_on_the_elbows_stop(joint_stops):
    """MuJoCo, links × 1.25, 1.7 kg in the idle hand, unknown joint friction (estimated): with the stops the
    straight arm rises onto the path (RMS after 5 s 13.4 mm when measured), without them the shoulder stays
    where the elbow's motor alone can hold the forearm (298 mm)."""
    from wipmpc.run import run_scenario

    summary = run_scenario(
        "helix",
        plant="mujoco",
        joint_stops=joint_stops,
        mass_scale=1.25,
        inertia_scale=1.25,
        payload_kg=1.7,
        payload_frame="left",
        wheel_damping=0.9,
        wheel_friction=0.4,
        arm_damping=0.09,
        arm_friction=0.04,
        friction_estimate=True,
        plots=False,
    ).summary
    rms = summary.tracking_error_m.rms_after_transient
    assert summary.joint_stops["enabled"] is joint_stops
    if joint_stops:
        assert summary.status == "ok", summary.message
        assert rms < 0.025
        assert summary.joint_stops["held_s"]["right_elbow_joint"] > 3.0  # the straight arm on its stop
    else:
        assert summary.status == "off-track"
        assert rms > 0.1
        assert summary.joint_stops["held_s"] == {}
