"""L_u about the base inputs the reference needs (``[mpc] reference_feedforward``, wipmpc.ismpc.feedforward).

The closed form of ν_b = J_b⁻¹ ṙ_d, u_r = 0 for a set-point (the paper's L_u), the yaw acceleration
a tight crest needs, the slow tight sines of issue 10 that lagged without it, and the key's checks.
(The QP with the term equals the per-stage oracle's: tests/ismpc/test_controller_equals_oracle.py,
navigation-sine, where the option is on by default.)
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from wipmpc.chatter import alternating_share
from wipmpc.errors import ConfigError
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.ismpc.feedforward import base_velocities, reference_inputs
from wipmpc.problem import build_problem
from wipmpc.scenarios.schema import load_scenario, resolve_scenario, scenario_from_dict
from wipmpc.simulation import simulate


def test_base_velocities_invert_the_navigation_jacobian():
    """J_b ν_b = ṙ_d, and ν_b = (c ẋ + s ẏ, (−s ẋ + c ẏ)/d): P's velocity in the heading frame."""
    problem = build_problem(load_scenario("navigation-sine"))
    task, d = problem.task, problem.task.d
    rng = np.random.default_rng(0)
    q = np.tile(problem.initial_state.q, (8, 1))
    q[:, :3] += rng.uniform(-3, 3, (8, 3))
    r_dot = rng.normal(size=(8, 2))
    _, J = task.values_and_jacobians(q)
    nu_b = base_velocities(J[:, :, :2], r_dot)
    np.testing.assert_allclose(np.einsum("kmi,ki->km", J[:, :, :2], nu_b), r_dot, atol=1e-12)
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    np.testing.assert_allclose(nu_b[:, 0], c * r_dot[:, 0] + s * r_dot[:, 1], atol=1e-12)
    np.testing.assert_allclose(nu_b[:, 1], (-s * r_dot[:, 0] + c * r_dot[:, 1]) / d, atol=1e-12)


def test_a_setpoint_needs_no_input():
    """ṙ_d = 0: u_r = 0 at any auxiliary trajectory, so L_u is the paper's."""
    J = np.random.default_rng(1).normal(size=(26, 2, 2)) + 2 * np.eye(2)
    u = reference_inputs(J, np.zeros((26, 2)), 0.036, 6)
    assert u.shape == (25, 6) and not np.any(u)


def _trailer(v, A, lam, d=0.2, dt=1e-3, T=8.0):
    """The base under P tracking the sine exactly: θ̇ = (ṙ_d · e_⊥) / d, from θ = 0 (the reduced kinematics)."""
    t = np.arange(0.0, T, dt)
    k = 2 * math.pi / lam
    r_dot = np.stack([np.full_like(t, v), A * k * v * np.cos(k * v * t)], axis=1)
    th = np.zeros_like(t)
    for i in range(1, t.size):
        c, s = math.cos(th[i - 1]), math.sin(th[i - 1])
        th[i] = th[i - 1] + dt * (-s * r_dot[i - 1, 0] + c * r_dot[i - 1, 1]) / d
    return t, th, r_dot


def test_a_tight_crest_needs_twelve_rad_per_s2_of_yaw_acceleration():
    """v 0.3 m/s, A 0.1 m, λ 0.344 m (3 m/s² lateral): along the exact motion, u_r's ω̇ peaks at ~12-13 rad/s².

    That is the input L_u = Σ ‖u‖²_{W_u} (W_u = 0.05 on ω̇) charged for, the cause of the lag.
    """
    d, dt = 0.2, 0.036
    _, th, r_dot = _trailer(0.3, 0.1, 0.344, d)
    step = int(round(dt / 1e-3))
    sel = slice(int(5.0 / 1e-3), None, step)  # after the start-up, samples δ_p apart
    c, s = np.cos(th[sel]), np.sin(th[sel])
    J_b = np.stack([np.stack([c, -d * s], 1), np.stack([s, d * c], 1)], 1)
    u = reference_inputs(J_b, r_dot[sel], dt, 6)
    assert 11.0 < np.max(np.abs(u[:, 1])) < 14.0
    assert np.max(np.abs(u[:, 2:])) == 0.0


def _sine(v, A, lam, **mpc):
    path = resolve_scenario("navigation-sine")
    raw = tomllib.loads(path.read_text())
    raw["reference"] = {"type": "sine", "speed": v, "amplitude": A, "wavelength": lam, "start": [0.1, 0.0]}
    raw["mpc"] = {**raw["mpc"], **mpc}
    return build_problem(scenario_from_dict(raw, path))


@pytest.mark.parametrize("case", [(0.3, 0.3, 0.596), (0.3, 0.1, 0.344)])
def test_slow_tight_sines_track_with_the_feedforward_and_lag_without(case):
    """Issue 10's slow tight corners at 3 m/s² (crest radius 3-4 cm): RMS after 5 s 24.9 / 26.5 mm with L_u
    about zero, 5.2 / 3.0 mm with it (reduced plant, 10 s); no torque alternation either way."""
    rms = {}
    for ff in (False, True):
        problem = _sine(*case, reference_feedforward=ff)
        assert problem.config.reference_feedforward is ff
        log = simulate(problem, duration_s=10.0).log
        after = log.tracking_error[log.t >= 5.0]
        rms[ff] = float(np.sqrt(np.mean(after**2)))
        assert alternating_share(log.tau_commanded) <= 0.02
    assert rms[True] <= 0.008 and rms[False] > 0.02, rms


def test_the_default_is_on_for_ground_tasks_only():
    assert build_problem(load_scenario("navigation-sine")).config.reference_feedforward
    assert not build_problem(load_scenario("helix")).config.reference_feedforward


def test_bad_values_are_one_line_errors():
    with pytest.raises(ConfigError, match=r"reference_feedforward.*true or false"):
        _sine(0.3, 0.2, 1.0, reference_feedforward=1)
    helix = load_scenario("helix").with_overrides(mpc={"reference_feedforward": True})
    with pytest.raises(ConfigError, match=r"\[mpc\] reference_feedforward: needs a ground task") as e:
        build_problem(helix)
    assert "\n" not in str(e.value)
    problem = build_problem(load_scenario("helix"))
    cfg = ISMPCConfig.make(3, problem.robot.n_a, reference_feedforward=True)
    with pytest.raises(ConfigError, match=r"ISMPCConfig\.reference_feedforward"):
        ISMPC(problem.robot, problem.task, problem.reference, cfg)
