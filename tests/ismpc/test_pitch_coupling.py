"""The coupled pitch model (``[mpc] pitch_coupling``): eq. (9) plus C̄ (z − z̄), z = (q_a, v, ω, v_a).

C̄ against finite differences of f_η, the stage-middle map z_m = Z0 + Z_u U against the roll-out,
the stability row (13) against the roll-out's η^{k+N}, the one-line error of an unsupported
combination, and the closed loop it exists for: modelled wheel damping that the paper's model
(9) and the state-blind torque rows (15) cannot balance.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import random_state

from wipmpc.dynamics.feedback_linearization import BatchPitchDynamics, coupling_coordinates
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.ismpc.condensed import CondensedQPBuilder
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.prediction import CouplingMap, Trajectory, horizon_model, rollout, stage_middles
from wipmpc.ismpc.stability import stability_row, terminal_pitch
from wipmpc.problem import build_problem
from wipmpc.robot.description import DATA_DIR, load_robot
from wipmpc.robot.joint_dynamics import write_with_joint_dynamics
from wipmpc.run import run_scenario
from wipmpc.scenarios.schema import load_scenario

WHEELS = ("right_wheel_joint", "left_wheel_joint")
ARMS = ("right_shoulder_pitch_joint", "right_elbow_joint", "left_shoulder_pitch_joint", "left_elbow_joint")


def _damped_robot_file(tmp_path, damping=2.0, friction=1.0):
    """ALTER-EGO whose URDF gives the wheels damping and friction, the arm joints a tenth of it."""
    values = {j: (damping, friction) for j in WHEELS} | {j: (0.1 * damping, 0.1 * friction) for j in ARMS}
    return write_with_joint_dynamics(DATA_DIR / "alter_ego.toml", tmp_path, values, model_joint_friction=True)


@pytest.fixture(scope="module")
def damped_robot(tmp_path_factory):
    return load_robot(str(_damped_robot_file(tmp_path_factory.mktemp("damped"))))


def test_coupling_matrix_is_the_derivative_of_f_eta(damped_robot):
    """C̄ = ∂v̇_φ/∂z at random states, with joint damping and friction in the model."""
    robot = damped_robot
    pitch = BatchPitchDynamics(robot)
    rng = np.random.default_rng(3)
    iq, inu = coupling_coordinates(robot.n_a)
    for _ in range(3):
        q, nu = random_state(rng, robot)
        u = rng.normal(size=robot.n_u)
        C = pitch.linearize_many(q[None], nu[None], u[None], pitch_coupling=True).C[0]
        e = 1e-6
        fd = []
        for which, idx in [("q", i) for i in iq] + [("nu", i) for i in inu]:
            dq, dnu = np.zeros(robot.nq), np.zeros(robot.nv)
            (dq if which == "q" else dnu)[idx] = e
            plus = pitch.f_eta(q + dq, nu + dnu, u)[1]
            minus = pitch.f_eta(q - dq, nu - dnu, u)[1]
            fd.append((plus - minus) / (2 * e))
        np.testing.assert_allclose(C, fd, rtol=1e-5, atol=1e-6)


def _model_and_state(robot, N, dt, rng):
    """A coupled horizon model along a random auxiliary trajectory, and a current state."""
    pitch = BatchPitchDynamics(robot)
    q0, nu0 = random_state(rng, robot, scale=0.2)
    qs = q0 + 0.01 * rng.normal(size=(N + 1, robot.nq))
    nus = nu0 + 0.05 * rng.normal(size=(N + 1, robot.nv))
    qs[0], nus[0] = q0, nu0
    aux = Trajectory(q=qs, nu=nus, u=0.3 * rng.normal(size=(N, robot.n_u)))
    lin = pitch.linearize_many(qs, nus, np.vstack([aux.u, np.zeros(robot.n_u)]), pitch_coupling=True)
    return pitch, horizon_model(lin, dt, N, aux), q0, nu0, aux


def test_stage_middle_map_is_the_rollout(damped_robot):
    """z_m = Z0(x^k) + Z_u U: the mean of the roll-out's z at both ends of each stage."""
    robot, N, dt = damped_robot, 12, 0.036
    rng = np.random.default_rng(4)
    _, model, q0, nu0, _ = _model_and_state(robot, N, dt, rng)
    cmap = CouplingMap(N, dt, robot.n_a)
    U = rng.normal(size=(N, robot.n_u))
    pred = rollout(q0, nu0, U, model, dt)
    z_map = (cmap.offset(q0, nu0).reshape(-1) + cmap.Zu @ U.reshape(-1)).reshape(N, -1)
    np.testing.assert_allclose(z_map, stage_middles(pred.q, pred.nu, N), atol=1e-12)


def test_stability_row_is_the_rollouts_terminal_unstable_mode(damped_robot):
    """a_s·U − b_s = η_u(η^{k+N}) − η_u target for the roll-out of any U on the coupled model."""
    robot, N, dt = damped_robot, 15, 0.02
    rng = np.random.default_rng(5)
    pitch, model, q0, nu0, aux = _model_and_state(robot, N, dt, rng)
    tail = terminal_pitch(pitch, aux.q[-1])
    cmap = CouplingMap(N, dt, robot.n_a)
    row, rhs = stability_row(model, np.array([q0[3], nu0[2]]), tail, (cmap.offset(q0, nu0), cmap.Zu))
    paper_row, _ = stability_row(dataclasses.replace(model, C=None, z_bar=None), np.array([q0[3], nu0[2]]), tail)
    assert np.abs(row - paper_row).max() > 1e-3  # the coupling changes the row
    for _ in range(3):
        U = rng.normal(size=(N, robot.n_u))
        pred = rollout(q0, nu0, U, model, dt)
        eta_N = np.array([pred.q[-1, 3], pred.nu[-1, 2]])
        assert row @ U.reshape(-1) - rhs == pytest.approx(tail.eta_u(eta_N) - tail.eta_u_target, abs=1e-9)


def test_coupling_needs_the_condensed_formulation_without_pitch_cost():
    for kwargs in ({"formulation": "sparse"}, {"W_pitch": 1.0}):
        with pytest.raises(ConfigError, match="pitch_coupling") as e:
            ISMPCConfig.make(2, 4, pitch_coupling=True, **kwargs)
        assert "\n" not in str(e.value)


def test_the_controller_builds_the_coupled_row_it_plans_with():
    """One controller step: the QP's equality row is the coupled (13) and the plan meets it."""
    problem = build_problem(load_scenario("helix"))
    cfg = dataclasses.replace(problem.config, pitch_coupling=True)
    controller = ISMPC(problem.robot, problem.task, problem.reference, cfg)
    state = problem.initial_state
    for k in range(5):  # along the plan's own prediction, so that the auxiliary trajectory moves
        plan = controller.plan(0.02 * k, state)
        state = RobotState(q=plan.prediction.q[1].copy(), nu=plan.prediction.nu[1].copy())
    assert isinstance(controller._builder, CondensedQPBuilder) and plan.model.C is not None
    pred = plan.prediction
    eta_N = np.array([pred.q[-1, 3], pred.nu[-1, 2]])
    assert plan.qp_ok
    assert plan.tail.eta_u(eta_N) == pytest.approx(plan.tail.eta_u_target, abs=1e-6)  # (13) on the roll-out


def test_modelled_wheel_damping_balances_with_the_state_aware_model(tmp_path):
    """helix on a robot whose URDF has 2 N·m·s/rad and 1 N·m on the wheels (a tenth on the arms):
    with the paper's model (9) and rows (15) it falls within 2 s; the default for a model with
    friction (torque rows and eq. (9) linearized in the state) stays up, within the torque limits,
    and closes on the helix."""
    scenario = dataclasses.replace(load_scenario("helix"), robot=str(_damped_robot_file(tmp_path)))
    cfg = build_problem(scenario).config
    assert cfg.torque_configuration and cfg.pitch_coupling  # on by default with modelled friction
    off = dataclasses.replace(scenario.mpc, torque_configuration=False, pitch_coupling=False, posture_margin=0.0)
    paper = run_scenario(dataclasses.replace(scenario, mpc=off), duration=4.0, transient=2.0)
    assert paper.summary.to_dict()["status"] == "fell"
    run = run_scenario(scenario, duration=4.0, transient=2.0)
    s = run.summary.to_dict()
    assert s["state_aware_model"] == {"torque_rows": True, "pitch_model": True, "posture_margin": 0.7}  # as summarized
    assert s["status"] in ("ok", "off-track")  # balanced (2 s of transient is short for this start)
    assert max(s["torque_nm"]["max_abs"][:2]) <= 10.0 + 1e-6
    err = run.simulation.log.tracking_error
    assert err[0] > 0.5 and err[-1] < 0.05  # from 0.53 m off to within 5 cm in 4 s


def test_state_aware_default_follows_the_friction_in_the_model(tmp_path):
    """pitch_coupling is on when the model carries friction: the URDF's (modelled), or the estimator's
    correction of an unmodelled URDF friction; off without friction, with the estimator off, or when
    set in the file."""
    base = load_scenario("helix")

    def flags(robot_file=None, **mpc):
        scenario = base if robot_file is None else dataclasses.replace(base, robot=str(robot_file))
        return build_problem(scenario.with_overrides(mpc=mpc)).config.pitch_coupling

    modelled = _damped_robot_file(tmp_path / "m")
    values = {j: (1.0, 0.5) for j in WHEELS}
    unmodelled = write_with_joint_dynamics(
        DATA_DIR / "alter_ego.toml", tmp_path / "u", values, model_joint_friction=False
    )
    assert not flags()
    assert flags(modelled)
    assert flags(unmodelled)  # the estimator's friction correction is in the model
    assert not flags(modelled, pitch_coupling=False)
    no_estimator = dataclasses.replace(base, robot=str(unmodelled))
    no_estimator = dataclasses.replace(
        no_estimator, estimator=dataclasses.replace(no_estimator.estimator, enabled=False)
    )
    assert not build_problem(no_estimator).config.pitch_coupling


def test_state_terms_on_the_sparse_formulation_are_a_one_line_error_with_the_file():
    base = load_scenario("navigation-sine")
    for key, value, shown in (
        ("torque_configuration", True, "true"),
        ("pitch_coupling", True, "true"),
        ("posture_margin", 0.5, "0.5"),
    ):
        bad = base.with_overrides(mpc={key: value, "formulation": "sparse", "solver": "piqp"})
        with pytest.raises(ConfigError, match=f"{key}.*: {shown} needs the condensed formulation") as e:
            build_problem(bad)
        assert "\n" not in str(e.value) and "navigation-sine" in str(e.value)
