"""Disturbance estimation for offset-free IS-MPC (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009).

The controller's model (2) is extended with a constant generalized force w (one entry per ν
coordinate: [N] on v, [N·m] on ω, v_φ and v_a):

    M(q) ν̇ + c(q, ν) = E τ + w                                          (2')

w collects whatever the model lacks: a CoM offset or an unknown payload (gravity moments on the
pitch and the arm joints), friction, a mass error. A random-walk Kalman filter estimates it from
the measured state; the controller puts the estimate into its model (:meth:`PitchDynamics.set_disturbance`),
hence into α and f̄_η of the prediction (9), the pitch equilibrium φ* and the target of the
stability constraint (13), and the torque map τ = Ψ⁻¹(u − α) of eqs. (15)/(17): the part of w
that E can cancel (the actuated rows) is compensated by the torques, the part it cannot (nᵀw,
the moment about the axle) tilts φ*. A constant w then leaves no steady tracking error.

The measurement over a control interval [t_k, t_{k+1}) with τ_k held is the residual of (2')
integrated by the trapezoidal rule,

    y_k = M̄ (ν_{k+1} − ν_k)/Δt + c̄ − E τ_k,   M̄ = (M_k + M_{k+1})/2,   c̄ = (c_k + c_{k+1})/2,

with c including the modelled joint friction. Each entry of w is an independent random walk
(variance Q per step) measured with noise R: P⁻ = P + Q, K = P⁻/(P⁻ + R), ŵ ← ŵ + K (y − ŵ),
P ← (1 − K) P⁻. The steady gain is K∞ ≈ √(Q/R) for Q ≪ R: the defaults give K∞ ≈ 0.095, a time
constant δ/K∞ ≈ 0.2 s at δ = 0.02 s (at R = 1; the light arm joints get a smaller R when σ_ν is
untold, below; ``base_process_noise`` gives the base rows their own Q). With a
measurement latency of d steps the measured states lag the torques; ``delay_steps = d`` pairs
them with the torque applied d steps earlier. The controller's ``latency_steps = d``
(:mod:`wipmpc.ismpc.latency`) sets it, and the residual then pairs two *measured* states
(:attr:`Plan.measured`), not the latency prediction the plan starts from.

Joint friction that the model lacks (``model_joint_friction = false``, or a URDF that is wrong) is
no constant: it follows the joint velocities. With ``friction = true`` (by default: when the joint
map says ``model_joint_friction = false``) the filter
also estimates a correction (Δb_j, Δτ_c,j) of each actuated joint's damping and Coulomb friction
(:mod:`wipmpc.robot.joint_dynamics`): the residual is linear in θ = (w, Δb, Δτ_c),

    y = H(ν̄) θ,   H = [I, −G_jᵀ diag(v_j), −G_jᵀ diag(tanh(v_j/ε))],   v_j = G_j ν̄,

(G_j: the rows of G_pin of the wheels and q_a, ν̄ the interval's mean velocity), and a Kalman
filter with the full covariance of θ estimates it; w's random walk there is scaled so that each
entry of ŵ keeps the residual filter's steady gain
(:meth:`DisturbanceEstimator.friction_filter_process_noise`). The corrected friction enters the
model like the URDF's, so α follows the velocities along the horizon; w is what is left. A joint's damping
and Coulomb friction cannot be negative, so after each update θ̂ is projected onto b_j, τ_c,j ≥ 0
in the P⁻¹ norm (:func:`project_onto_lower_bounds`): ŵ moves with the friction it was fitted with.
Unprojected, a static mismatch (payload, CoM, masses) made the filter fit a negative damping on an
idle arm joint; the model clipped it at 0 but ŵ kept the share fitted with it, and the arm swung to
its limits (the full-mix campaign: 45 → 93 of 200 runs met their criterion, falls 8 → 0,
docs/ROBUSTNESS.md). It is not on
otherwise: inertia errors and latency leak into Δb, Δτ_c (measured: a 2-kg payload or ×0.7 masses
track 2-8 times worse with it), so a model that claims its friction keeps it.

A mass error makes the arm rows of w follow the posture, w_a(q) ≈ (1 − s) g_a(q), and ŵ_a lags
it by the filter's time constant. With ``posture_extrapolation`` (opt-in) the estimator also
filters the model's gravity g(q) with the gains that moved ŵ, fits each arm's load scale ŝ
(1 − ŝ = ĝ_f,aᵀŵ_a/ĝ_f,aᵀĝ_f,a, least squares over the last seconds with a prior ŝ = 1), and
:meth:`DisturbanceEstimator.at_posture` hands the controller ŵ_a + (1 − ŝ)(g_a(q) − ĝ_f,a) at the
measured posture q (the other rows as estimated).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin
import scipy.linalg
import scipy.optimize

from wipmpc.dynamics.reduced_model import RobotState, actuation_matrix, reduced_inertia
from wipmpc.errors import ConfigError
from wipmpc.ismpc.adaptation import AdaptationConfig, InertialAdaptation, make_adaptation
from wipmpc.ismpc.impulse_gate import ImpulseGate
from wipmpc.ismpc.kalman import kalman_gain
from wipmpc.ismpc.latency_id import DelayIdentifier, pairing_residuals
from wipmpc.ismpc.observer import DEFAULT_VELOCITY_NOISE, StateObserver
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import FRICTION_SMOOTHING_RAD_S, JointFriction, friction_in_reduced


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the disturbance estimator (the ``[estimator]`` section of a scenario).

    Attributes:
        enabled: Whether the controller estimates and compensates w.
        process_noise: Q, variance of each entry's random walk per control step
            ([N²] or [(N·m)²]), one number or one per ν entry. One number applies to the arm rows
            (v_a) and, if ``base_process_noise`` is None, to the base rows too.
        base_process_noise: Q of the base and pitch rows (v, ω, v_φ) when ``process_noise`` is one
            number, once the measurement pairing is trusted (:attr:`DisturbanceEstimator.Q`); None
            (the default): ``process_noise`` there too. A payload or a mass error makes a force there
            that follows the accelerations (its inertia), which the constant-w model follows with
            its lag: with Q = 0.01 navigation-sine with 2 kg in the left hand tracks at 11.4 mm
            (10.8 with sensor noise), with 0.1 on these rows at 9.2 (8.8), nominal 1.5 mm either
            way. In the 200-run MuJoCo campaigns 0.1 gave known latency 154 → 159 successes,
            unknown latency 149 → 156, the full mix 103 → 106, the faults campaign 152 → 152, with
            fewer falls. Not the default: the ŵ it gives is noisier, and hand-sine (its elbow at the
            limit for a quarter of the run) with the default sensor noise went off-track in each
            of 3 seeds (28-32 mm against 20-23 and a 25 mm criterion); 0.03 still 24.4 mm, 0.05
            25.8 (docs/ROBUSTNESS.md).
        measurement_noise: R, variance of the measured residual y, one number or one per ν entry.
        initial_covariance: P₀, variance of the initial estimate ŵ = 0, one number or one per ν entry.
            The default, 1e4, is a diffuse prior: the first residuals set ŵ (a running mean), so an
            offset present from the start is estimated within a few steps, not within the
            filter's steady time constant (helix with the torso CoM 5 cm forward: 526 mm RMS with
            P₀ = 0.05, 2.0 mm with 1e4; docs/ROBUSTNESS.md).
        velocity_noise: Standard deviation of the measured ν [m/s, rad/s], one number or one per ν
            entry, if known (the sensor's). Then R is the variance this noise puts on the residual,
            R_i = Σ_j M̄_ij² 2 σ_j²/Δt² (M̄ = (M₀ + M₁)/2, recomputed every step), instead of
            ``measurement_noise``: each coordinate weighs its own noise (275 N² on v, 0.007 (N·m)²
            on an elbow at σ = 0.01, against 1 for all). None: that variance at the default
            σ = 0.01 of ``--noise 1``, clipped to [``measurement_noise_min``, ``measurement_noise``]:
            the base and the pitch keep ``measurement_noise``, while a coordinate of small inertia
            (an arm joint), whose residual cannot be that noisy, gets a faster estimate. With R = 1
            on the arm joints the estimate lagged a posture-dependent error by 0.2 s, and with
            links lighter than the model (the model's gravity compensation then pushes the arm
            away from hanging, a negative stiffness) that lag let the arms drift to their joint
            limits on navigation-sine at masses × 0.85 (docs/ROBUSTNESS.md). The filter that also
            estimates joint friction (``friction``) keeps ``measurement_noise`` when σ_ν is untold
            (:meth:`DisturbanceEstimator.friction_filter_noise`).
        measurement_noise_min: The smallest R of an untold σ_ν (above): the fastest estimate.
            0.1 (a time constant of about 4 control steps at Q = 0.01) is what an untold latency
            allows: at 0.03 every scenario falls with 2 steps of delay the controller is not told;
            0.3 lets helix's arm drift at masses × 0.75 (docs/ROBUSTNESS.md).
        delay_steps: The measurement latency in control steps, if known: the residual of an
            interval then pairs the measured states with the torque applied that many steps before.
        identify_delay: Whether to identify a latency that was not told (``delay_steps = 0``): each
            interval's residual is scored with every candidate d ∈ 0..``max_delay_steps`` and the
            estimator pairs its states with the best one's torque (:mod:`wipmpc.ismpc.latency_id`);
            the controller also predicts the measured state through the last d̂ torques. Not with
            the observer. With the inertial adaptation the candidates are scored on the adapted
            model's residual, and θ̂ starts over at each change of the pairing (it was fitted to
            the wrong torques). On by default: the 200-run MuJoCo campaign with
            0-2 untold steps of delay (``campaigns/offset-free-robustness.toml``) went from 120
            successes and 17 falls to 149 and none (told: 155), identifying the drawn delay in 66 of
            71 runs at 0, 27 of 63 at 1 (34 stayed at 0: arm tasks, whose torques change slowly) and
            62 of 66 at 2; the full mix (latency told, its delay-0 runs identify) stayed at 95.
        max_delay_steps: The largest latency identified [control steps].
        initial_delay_steps: The latency assumed until one is identified [control steps] (≤
            ``max_delay_steps``). One assumed too small can make the robot fall before the evidence
            is in: with 2 untold steps and d̂ = 0 at the start, navigation-setpoint and
            navigation-circle (whose wheels swing from −8 to +10 N·m in their first 0.15 s) fell on
            MuJoCo at 0.36 and 0.5-2.6 s, the pitch past 0.4 rad when 2 steps were identified at
            0.18 s; from 3 they track (0.1, 0.6 mm). One assumed too large costs tracking while it
            lasts: from 3, the unknown-latency campaign went from 149 successes to 138 (a kick of the
            idle arms in the first 0.18 s put 9 navigation-sine runs past an elbow limit), hence 0 by
            default (docs/ROBUSTNESS.md). Above 0 it is a hedge: any better-scoring candidate replaces
            it (:mod:`wipmpc.ismpc.latency_id`).
        delay_filter_s: Time constant of the identification's scores [s].
        friction: Whether to estimate corrections of the joints' damping and Coulomb friction too;
            None: exactly when the joint map does not model the URDF's (``model_joint_friction = false``).
        friction_process_noise: Variance of their random walk per step [(N·m·s/rad)², (N·m)²].
        friction_initial_covariance: Variance of their initial value 0.
        friction_impulse_gate: The impulse gate of the friction corrections
            (:class:`~wipmpc.ismpc.impulse_gate.ImpulseGate`): an interval whose innovation y − H θ̂,
            low-passed over 0.1 s, exceeds this many times its running RMS on any coordinate carries
            an impulsive force (a push, a collision) that no damping or Coulomb friction explains;
            through it and ``friction_impulse_hold_s`` after, the update leaves the corrections
            where they are and moves ŵ alone (the Schmidt-Kalman gain, friction as a consider
            parameter). None: no gate. Without it, the 8.3 N·s push of a full-mix run took a wheel's
            damping estimate from 0.55 to 0.08 N·m·s/rad (true 0.49), and its slow random walk kept it
            there for seconds. The full-mix MuJoCo campaign (200 runs): 122 → 127 successes, no fall.
            Freezing ŵ too through the push (only the state feedback meets it) gave 124 and made the
            arm tasks worse (the gate also closes at torque and joint limits, not only at pushes);
            ŵ given a 10-times faster gain through it, 5 falls in the first 105 runs
            (docs/ROBUSTNESS.md).
        friction_impulse_hold_s: How long the corrections stay frozen after an impulsive interval [s].
        adaptation: The online adaptation of inertial parameters (:mod:`wipmpc.ismpc.adaptation`),
            estimated jointly with w; on by default unless the observer or the friction estimate is.
        observer: Whether to filter ν with the model (:mod:`wipmpc.ismpc.observer`): a Kalman
            filter on (ν, w) replaces the residual of two measured states, and the controller
            plans from the filtered ν̂. Its measurement noise is ``velocity_noise`` (default
            :data:`~wipmpc.ismpc.observer.DEFAULT_VELOCITY_NOISE`); w's random walk is
            ``observer_disturbance_noise`` and its prior ``initial_covariance``
            (``process_noise`` and ``measurement_noise`` belong to the residual filter and are
            not used). The inertial adaptation is then off by default (asked for: an error).
        observer_process_noise: The observer's process noise on ν, variance per control step
            [(m/s)², (rad/s)²] (unmodelled accelerations a: δ² σ_a²), one number or one per ν entry.
            Measured with the default sensor noise: 1e-6 tracks best, 1e-4 is
            noisier (hand-circle 18.5 / 20.5 mm RMS).
        observer_disturbance_noise: The observer's random walk of w, variance per control step
            [N², (N·m)²], one number or one per ν entry. The observer sees w through δ M⁻¹ w,
            against σ_ν: a small value filters the sensor noise out of ŵ, a large one follows a
            model error that varies (a mass error times the accelerations) faster. Measured
            (reduced plant, hand-circle / helix / navigation-sine): with the default sensor noise
            1e-2 gives 18.6 / 8.4 / 10.4 mm RMS, 0.1 22.7 / 11.9 / 11.2, 1 49 / 24 / 14; with
            all masses ×0.7 (no noise) 1e-2 gives 35.8 / 11.5 / 22.9, 0.1 25.2 / 8.0 / 11.7
            (the residual filter: 21.6 / 5.0 / 21.5).
        posture_extrapolation: Whether the controller gets the arm rows of ŵ extrapolated to the
            measured posture (:meth:`DisturbanceEstimator.at_posture`). A mass error makes an arm's
            disturbance follow the posture, w_a(q) ≈ (1 − s) g_a(q) (g_a: the model's gravity
            torques on the arm joints, s: the true load over the model's), and ŵ_a follows it with
            the filter's lag: with links lighter than the model (s < 1) the model's gravity
            compensation is a negative stiffness, and the lag let the idle arm of helix drift to
            its joint limits at masses × 0.7. The estimator filters g(q) with the gains that moved
            ŵ (both then belong to the same lagged posture ĝ_f), fits each arm's ŝ by least
            squares over the last ``load_scale_memory_s``, 1 − ŝ = Σ ρᵏ ĝ_fᵀŵ_a / (Σ ρᵏ ĝ_fᵀĝ_f + λ)
            (over that arm's joints, clipped to ``load_scale_bounds``), and hands the controller
            ŵ_a + (1 − ŝ)(g_a(q) − ĝ_f,a). Nominally ŵ_a ≈ 0, so ŝ = 1 and nothing changes.
            Measured (reduced plant, masses and inertias × 0.7): helix off-track (the idle left
            arm from −1 to 1.83 rad at the shoulder, the elbow beyond its limit, 3.0 mm) → ok
            2.0 mm, that arm within 0.33 rad of hanging; hand-circle off-track 8.9 → ok 8.5 mm
            (docs/ROBUSTNESS.md). One scale per arm, not one for both: with 2 kg in the left hand
            a common ŝ > 1 over-compensated the unloaded right arm (its elbow at its lower limit).
            The pitch row is not extrapolated: with the same ŝ there too hand-circle and
            navigation-sine × 0.7 tracked worse (14.0, 6.8 mm against 8.3, 2.1, measured with one
            ŝ fitted per step). Not with the state observer (ignored there). **Off by default**: in
            the 200-run MuJoCo campaigns (docs/ROBUSTNESS.md) it changed known latency from 151
            successes and 1 fall to 150 and 0, but the full mix (unknown joint friction, friction
            estimate on) from 45 and 8 falls to 32 and 22, and unknown latency from 119 and 17
            falls to 116 and 25 (all at 2 untold delay steps); a payload in the idle hand does not
            follow the gravity shape (hand-circle with 1.3 kg left, noise and a push: 10 → 74 mm).
        load_scale_bounds: The clip of ŝ of ``posture_extrapolation`` (as the torque-margin posture's).
        load_scale_prior: λ [(N·m)²] of that fit: a prior ŝ = 1 that wins while an arm has only
            hung (g_a ≈ 0, where the part of ŵ_a that is no load, ~0.1-0.2 N·m, would set any ŝ:
            without it the first steps of navigation-sine with 2 kg in the left hand fitted
            ŝ = 0.87-1.45). A larger λ trusts the fit later: at 1 the idle elbow of helix × 0.7
            rose to 0.6 rad before ŝ settled, at 0.3 to 0.33, at 0.1 to 0.14, but hand-posture
            × 0.7 put its idle elbow 0.0102 rad past its limit's tolerance at 0.1 (off-track).
        load_scale_memory_s: The time constant [s] of the fit's forgetting, ρ = exp(−Δt/T) per
            interval (0: the last interval alone). The load is a constant of the robot, and an arm
            that hangs near q_pref tells little per step: with the last interval alone (one ŝ
            for both arms, λ = 1) the arms of navigation-sine × 0.7 swung 1.7 rad, with 2 s 0.4.
        warmup_steps: Updates before the estimate enters the controller's model (until then the model is
            the nominal one: ŵ = 0 and the URDF's friction); the filter itself runs from the first
            interval. The first residuals are the noisiest estimate there is: with a diffuse prior ŵ
            is their running mean, whose noise is the residual's over the number of intervals (the
            velocity differences telescope), and the first one alone carries M̄ √2 σ_ν / δ (5.6 N·m on
            the pitch at the default σ_ν with R untold). Acting on it set three helix runs of the
            known-latency campaign off on a branch 525 mm from the path; 3 steps (60 ms) bring that
            noise to a third and let them track (2.9, 2.1, 4.3 mm), while an offset present from the
            start is still caught (helix with the CoM ±5 cm: 1.0 / 2.1 mm). 5 steps tracked as well
            but made three high-friction runs of the full-mix campaign fall at ~1 s, with the
            friction estimate held back as long (docs/ROBUSTNESS.md).
    """

    enabled: bool = True
    process_noise: float | tuple[float, ...] = 1e-2
    base_process_noise: float | None = None
    measurement_noise: float | tuple[float, ...] = 1.0
    measurement_noise_min: float = 0.1
    initial_covariance: float | tuple[float, ...] = 1e4
    velocity_noise: float | tuple[float, ...] | None = None
    delay_steps: int = 0
    identify_delay: bool = True
    max_delay_steps: int = 3
    delay_filter_s: float = 0.5
    initial_delay_steps: int = 0
    friction: bool | None = None
    friction_process_noise: float = 1e-6
    friction_initial_covariance: float = 0.25
    friction_impulse_gate: float | None = 4.0
    friction_impulse_hold_s: float = 0.3
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    observer: bool = False
    observer_process_noise: float | tuple[float, ...] = 1e-6
    observer_disturbance_noise: float | tuple[float, ...] = 0.1
    posture_extrapolation: bool = False
    load_scale_bounds: tuple[float, float] = (0.5, 2.0)
    load_scale_prior: float = 0.3
    load_scale_memory_s: float = 2.0
    warmup_steps: int = 3

    def arrays(self, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Q, R, P₀) as arrays of size ``nv`` (scalars broadcast; Q's base rows: ``base_process_noise``)."""
        Q, R, P0 = (per_coordinate(v, nv) for v in self._values())
        if self.base_process_noise is not None and np.ndim(self.process_noise) == 0:
            Q[: min(3, nv)] = self.base_process_noise  # v, ω, v_φ
        return Q, R, P0

    def _values(self) -> tuple:
        return self.process_noise, self.measurement_noise, self.initial_covariance


#: Time constant of the average of the adaptation's columns that a model write moves ŵ by [s] (ŵ's own, ~0.2 s).
COLUMNS_FILTER_S = 0.2


def per_coordinate(value: float | tuple[float, ...] | np.ndarray, n: int) -> np.ndarray:
    """One number or one per coordinate, as a fresh float array of size ``n`` (scalars broadcast)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()


def kalman_random_walk(
    w: np.ndarray, P: np.ndarray, y: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the elementwise Kalman filter of a random walk measured directly: (ŵ⁺, P⁺)."""
    P_prior = P + Q
    K = P_prior / (P_prior + R)
    return w + K * (y - w), (1.0 - K) * P_prior


def steady_gain(Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K∞ of :func:`kalman_random_walk`: the root of K² R = Q (1 − K), elementwise."""
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    P_prior = 0.5 * (Q + np.sqrt(Q * Q + 4.0 * Q * R))  # P⁻ = P + Q with P = (1 − K) P⁻
    return P_prior / (P_prior + R)


def project_onto_lower_bounds(theta: np.ndarray, P: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """The estimate projection of a Kalman estimate θ̂ onto {θ ≥ lower} in the P⁻¹ norm.

    argmin (θ − θ̂)ᵀ P⁻¹ (θ − θ̂) subject to θ_B ≥ lower_B, B the bounded entries (``lower`` >
    −inf); Simon & Chia 2002 project onto equality constraints, and the inequalities are the
    linear complementarity problem θ = θ̂ + P_{:,B} μ, μ ≥ 0, θ_B ≥ lower_B, μ ⊥ θ_B − lower_B.
    With P_BB = L Lᵀ it is the non-negative least squares min_μ≥0 ‖Lᵀμ + L⁻¹(θ̂_B − lower_B)‖
    (Lawson-Hanson, :func:`scipy.optimize.nnls`). The entries correlated with the bounded ones move
    with them (ŵ with the friction it was estimated with). θ̂ itself when no bound is violated; the
    plain clip when P_BB is singular (a zero prior and random walk).
    """
    theta = np.asarray(theta, dtype=float)
    if not np.any(theta < lower):
        return theta
    B = np.flatnonzero(np.isfinite(lower))
    gap = theta[B] - lower[B]
    try:
        L = np.linalg.cholesky(P[np.ix_(B, B)])
    except np.linalg.LinAlgError:
        return np.maximum(theta, lower)
    mu, _ = scipy.optimize.nnls(L.T, -scipy.linalg.solve_triangular(L, gap, lower=True))
    projected = theta + P[:, B] @ mu
    return np.maximum(projected, lower)  # the active bounds exactly, against rounding


class DisturbanceEstimator:
    """Estimates the generalized disturbance force w of eq. (2') from consecutive measured states.

    Args:
        robot: The controller's robot model (friction included when the joint map models it).
        config: Q, R, P₀.
    """

    def __init__(self, robot: Robot, config: EstimatorConfig) -> None:
        self.robot = robot
        self.config = config
        self._Q_fast, self.R, self.P0 = config.arrays(robot.nv)
        self._Q_slow = per_coordinate(config.process_noise, robot.nv)  # before the pairing is trusted
        sigma = config.velocity_noise
        self._sigma_nu = None if sigma is None else per_coordinate(sigma, robot.nv)
        # σ_ν behind R when the sensor's is not told: the default's, capped by measurement_noise
        self._sigma_cap = per_coordinate(DEFAULT_VELOCITY_NOISE, robot.nv) if sigma is None else None
        self._M_mean: np.ndarray | None = None
        self._dt_last = 1.0
        self.E = actuation_matrix(robot)
        # |ŵ| ≤ |E| τ_M entrywise: the largest generalized force the motors could exert on each
        # coordinate. A larger estimate could not be compensated anyway; the bound keeps a filter
        # that a latency or a fall drives away from running off (measured: 550 N on v).
        self.w_max = np.abs(self.E) @ robot.tau_limit
        friction = robot.friction
        self._friction = friction if friction is not None and friction.modeled and not friction.is_zero else None
        self._data = robot.model.createData()
        # the actuated joints (wheels, q_a): their Pinocchio velocity rows G_j of G_pin
        self._joints = robot.idx_v_actuators
        self._G_j = robot.G_pin[self._joints]
        self._eps = friction.smoothing_rad_s if friction is not None else FRICTION_SMOOTHING_RAD_S
        f_on = config.friction if config.friction is not None else friction is not None and not friction.modeled
        self.estimates_friction = bool(f_on)
        n_f = 2 * robot.n_u if self.estimates_friction else 0
        # the adaptation's bias b gets one Q on every row (its bias_process_noise, else process_noise): a faster
        # b on the base rows took the share of a payload from θ̂ (2 kg in the left hand: m̂ at 1.29 kg after 3 s)
        if config.observer and config.adaptation.enabled:
            raise ConfigError(
                "[estimator] observer", "does not combine with the inertial adaptation ([estimator.adaptation])"
            )
        self.adaptation: InertialAdaptation | None = make_adaptation(
            robot,
            config.adaptation,
            per_coordinate(config.process_noise, robot.nv),
            by_default=not (config.observer or self.estimates_friction),
        )
        self.friction_gate = ImpulseGate(config.friction_impulse_gate, config.friction_impulse_hold_s)
        self._Q_friction = np.full(n_f, config.friction_process_noise)  # (Δb, Δτ_c); w's: friction_filter_process_noise
        self._P0_theta = np.diag(np.r_[self.P0, np.full(n_f, config.friction_initial_covariance)])
        # the corrections keep each joint's damping and Coulomb friction ≥ 0 (w unbounded here)
        b0 = np.zeros(robot.model.nv) if self._friction is None else self._friction.damping
        c0 = np.zeros(robot.model.nv) if self._friction is None else self._friction.coulomb
        lower_f = np.r_[-b0[self._joints], -c0[self._joints]] if self.estimates_friction else np.zeros(0)
        self._theta_lower = np.r_[np.full(robot.nv, -np.inf), lower_f]
        self.arm_chains = arm_chains(robot)
        identify = config.identify_delay and config.delay_steps == 0 and not config.observer
        self.delay_identifier = (
            DelayIdentifier(config.max_delay_steps, config.delay_filter_s, config.initial_delay_steps)
            if identify
            else None
        )
        self.observer: StateObserver | None = None
        if config.observer:
            nv = robot.nv
            sigma_nu = DEFAULT_VELOCITY_NOISE if self._sigma_nu is None else self._sigma_nu
            self.observer = StateObserver(
                self._terms,
                self.E,
                per_coordinate(sigma_nu, nv),
                per_coordinate(config.observer_process_noise, nv),
                np.r_[per_coordinate(config.observer_disturbance_noise, nv), self._Q_friction],
                self._P0_theta,
            )
        self.reset()

    def reset(self) -> None:
        """Forgets the estimate: ŵ = 0, P = P₀."""
        self.w = np.zeros(self.robot.nv)
        self.P = self.P0.copy()
        self.theta = np.zeros(self.robot.nv + self._Q_friction.size)  # (w, Δb, Δτ_c) when friction is estimated
        self.P_theta = self._P0_theta.copy()
        self.updates = 0
        self._held_rows = np.zeros(0, dtype=np.int64)  # rows on a joint stop (hold_rows)
        self.friction_gate.reset()
        self._cache: tuple[bytes, np.ndarray, np.ndarray] | None = None  # (bits of (q, ν), M, c)
        self._inertia_cache: tuple[bytes, np.ndarray] | None = None  # (bits of q, M)
        p = 0 if self.adaptation is None else self.adaptation.p
        self._xi_model = np.zeros(p)  # the ξ̂ written into the controller's model
        self._columns: np.ndarray | None = None  # Φ S over the last COLUMNS_FILTER_S
        kept = self.config.max_delay_steps if self.delay_identifier is not None else self.config.delay_steps
        self._torques: collections.deque = collections.deque(maxlen=kept + 1)
        if self.delay_identifier is not None:
            self.delay_identifier.reset()
        self._paired = self.delay  # the pairing ŵ was last updated with (identify_delay)
        n_candidates = self.config.max_delay_steps + 1
        self._candidate_w = np.zeros((n_candidates, self.robot.nv))  # ŵ of each candidate pairing (identify_delay)
        self._candidate_P = np.tile(self.P0, (n_candidates, 1))
        # a gap of lost measurements: (the last measured state before it, [(torque, Δt) of its intervals])
        self._gap: tuple[RobotState | None, list[tuple[np.ndarray, float]]] | None = None
        self.nu_filtered: np.ndarray | None = None  # ν̂ of the observer at the last measurement
        self.gravity_filtered: np.ndarray | None = None  # g(q) through ŵ's gains (posture_extrapolation)
        self.load_scales = np.ones(self.robot.nv - 3)  # ŝ of posture_extrapolation per q_a: its arm's
        n_chains = len(self.arm_chains)
        self._fit_gg, self._fit_gw = np.zeros(n_chains), np.zeros(n_chains)  # Σ ρᵏ ĝ_fᵀĝ_f, Σ ρᵏ ĝ_fᵀŵ_a per arm
        if self.adaptation is not None:
            self.adaptation.reset()
        if self.observer is not None:
            self.observer.reset()

    @property
    def Q(self) -> np.ndarray:
        """Q of the next update: ``base_process_noise`` on the base rows once the measurement pairing is trusted.

        Trusted: the latency told (or not identified), or its identification past its start or switched
        once (:attr:`DelayIdentifier.trusted`); before, ``process_noise`` on every row. A wrong pairing
        leaves the torque changes in the residual, and a faster estimate follows them faster:
        navigation-circle with 2 untold steps fell at 0.38 s on the reduced plant with the faster base
        rows from the start, and tracks (1.3 mm) with them from its switch to 2 steps at 0.18 s.
        """
        identifier = self.delay_identifier
        return self._Q_fast if identifier is None or identifier.trusted else self._Q_slow

    def _inertia(self, q: np.ndarray, q_pin: np.ndarray | None = None) -> np.ndarray:
        """M(q) of eq. (2); reused for the same configuration (the interval's end is the next one's start).

        ``q_pin``: q's Pinocchio configuration, if the caller has it.
        """
        key = np.asarray(q, dtype=float).tobytes()
        if self._inertia_cache is not None and self._inertia_cache[0] == key:
            return self._inertia_cache[1]
        robot = self.robot
        M = np.empty((robot.nv, robot.nv))
        q_pin = robot.pin_configuration(q) if q_pin is None else q_pin
        reduced_inertia(pin.crba(robot.model, self._data, q_pin), robot.G_pin, M)  # M_pin from its upper triangle
        self._inertia_cache = (key, M)
        return M

    def _terms(self, q: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, c) of eq. (2) at (q, ν), c with the modelled friction; reused for the same state."""
        key = np.asarray(q, dtype=float).tobytes() + np.asarray(nu, dtype=float).tobytes()  # same bits, same (M, c)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        robot = self.robot
        q_pin = robot.pin_configuration(q)
        M = self._inertia(q, q_pin)
        c = robot.G_pin.T @ pin.nonLinearEffects(robot.model, self._data, q_pin, robot.G_pin @ nu)
        c = c + friction_in_reduced(self._friction, robot.G_pin, nu)
        self._cache = (key, M, c)
        return M, c

    def residual(self, q0: np.ndarray, nu0: np.ndarray, tau: np.ndarray, q1: np.ndarray, nu1: np.ndarray, dt: float):
        """y = M̄ (ν₁ − ν₀)/Δt + c̄ − E τ: the generalized force the model missed over the interval."""
        M0, c0 = self._terms(q0, nu0)
        M1, c1 = self._terms(q1, nu1)
        M = 0.5 * (M0 + M1)
        self._M_mean, self._dt_last = M, dt
        return M @ ((nu1 - nu0) / dt) + 0.5 * (c0 + c1) - self.E @ tau

    def residual_noise(self) -> np.ndarray:
        """R of the last residual: ``velocity_noise`` through M̄ (ν₁ − ν₀)/Δt (untold: clipped, see below).

        Untold, the same at the default σ_ν, clipped to [``measurement_noise_min``, ``measurement_noise``]
        (:class:`EstimatorConfig`).
        """
        if self._M_mean is None:
            return self.R
        sigma = self._sigma_nu if self._sigma_nu is not None else self._sigma_cap
        R = np.maximum((self._M_mean**2) @ (2.0 * sigma**2) / self._dt_last**2, 1e-12)
        if self._sigma_nu is not None:
            return R
        return np.minimum(np.maximum(R, self.config.measurement_noise_min), self.R)

    def update(self, t: float, state: RobotState, previous_plan: Any | None) -> np.ndarray:
        """Folds in the interval since ``previous_plan`` (its measured state, torque and time); returns ŵ.

        Without a previous plan (first step, after a reset), or when a state is not finite, the
        estimate is kept as it is. With the observer, :attr:`nu_filtered` is ν̂ at ``state``.
        """
        if self.observer is not None:
            return self._observe(t, state, previous_plan)
        if previous_plan is None:
            return self.w
        q1, nu1 = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        before = getattr(previous_plan, "measured", None)  # measured with measured: not a latency prediction
        if before is None:
            q0, nu0 = previous_plan.prediction.q[0], previous_plan.prediction.nu[0]
        else:
            q0, nu0 = before.q, before.nu
        dt = float(t) - float(previous_plan.t)
        if not dt > 0.0:
            return self.w
        tau = self._applied(previous_plan)  # applied, whatever was measured; None: not known yet
        intervals = 1
        if getattr(previous_plan, "predicted_state", False):  # after a dropout: x_{k−1} was the controller's own
            gap = self._gap
            self._gap = None
            if gap is None or gap[0] is None or tau is None:
                return self.w
            # one interval over the gap, from the last measured state, with the mean torque: the
            # velocity noise still telescopes (skipping the interval would leave its noise in ŵ)
            gap[1].append((tau, dt))
            q0, nu0 = gap[0].q, gap[0].nu
            dt = sum(h for _, h in gap[1])
            tau = np.sum([h * tau_j for tau_j, h in gap[1]], axis=0) / dt
            intervals = len(gap[1])
        finite = np.isfinite(q1).all() and np.isfinite(nu1).all() and np.isfinite(q0).all()
        if not (finite and np.isfinite(nu0).all()) or tau is None:
            return self.w
        noise = None  # R of this interval's residual, once it is known (the filter's below)
        columns = None
        if self.adaptation is None:
            y = self.residual(q0, nu0, tau, q1, nu1, dt)
            base = y + self.E @ tau  # the residual without its torque: scored with every candidate
        else:  # the same residual through the regressor (2''): θ̂ from it, and ŵ from what θ̂ leaves
            self._M_mean, self._dt_last = 0.5 * (self._inertia(q0) + self._inertia(q1)), dt  # for R
            Y_pi, columns = self.adaptation.residual_and_columns(q0, nu0, q1, nu1, dt)
            c_f = 0.5 * (
                friction_in_reduced(self._friction, self.robot.G_pin, nu0)
                + friction_in_reduced(self._friction, self.robot.G_pin, nu1)
            )
            if not np.isfinite(Y_pi.sum() + columns.sum()):  # (a NaN or ±inf anywhere makes the sum one)
                return self.w
            # Φ S averaged like ŵ averages the residual (its 0.2-s filter): what a model write moves ŵ by
            if self._columns is None:
                self._columns = columns.copy()
            else:
                self._columns += (dt / (COLUMNS_FILTER_S + dt)) * (columns - self._columns)
            base = Y_pi + c_f + columns @ self._xi_model  # M̄ ν̇ + c̄ of the model the controller holds
            y = base - self.E @ tau
        identifier = self.delay_identifier
        if identifier is not None and intervals == 1 and len(self._torques) == self._torques.maxlen:
            newest_first = list(reversed(self._torques))
            noise = self.residual_noise()
            Y = pairing_residuals(base, newest_first, self.E)  # for the identifier and the candidate filters
            d_new = identifier.update_residuals(Y, noise, dt)
            # until the initial guess is replaced, ŵ is the best-scoring pairing's (d̂ keeps its hysteresis)
            paired = d_new if identifier.confirmed else identifier.best
            if paired != self._paired:
                self._adopt_candidate(paired)
                self._paired = paired
                if self.adaptation is not None:  # θ̂ was fitted with the wrong torques: start it over
                    self.adaptation.reset()
            tau = newest_first[paired]
            y = base - self.E @ tau
            self._update_candidates(Y, noise)
        if self.adaptation is not None and columns is not None:  # θ̂ from y₀, not from an impulsive force
            y0 = y - columns @ self._xi_model  # y₀ of the nominal model
            # less the friction corrections as estimated so far: fitted by θ too, a wheel damping
            # (a force ∝ ν) ran θ̂ to its bounds and navigation-sine fell within 2 s
            nv = self.robot.nv
            f = self.regressor(0.5 * (nu0 + nu1))[:, nv:] @ self.theta[nv:] if self.estimates_friction else 0.0
            if not self.adaptation.impulsive(float(t), y - f - self.w, dt):
                fit, regressor = y0 - f, columns
                if self._held_rows.size:  # a stop's reaction on these rows: no information on θ
                    fit, regressor = fit.copy(), regressor.copy()
                    fit[self._held_rows] = 0.0
                    regressor[self._held_rows] = 0.0
                self.adaptation.update(fit, regressor, dt)
            y = y0 + columns @ self._xi_model  # ŵ: what the controller's model misses
        if not np.isfinite(y).all():
            return self.w
        if self._held_rows.size:  # rows a stop's reaction λ ≥ 0 entered: the residual says nothing of w there
            y = y.copy()
            rows = self._held_rows
            predicted = self.regressor(0.5 * (nu0 + nu1)) @ self.theta if self.estimates_friction else self.w
            y[rows] = predicted[rows]
        # over a gap of n intervals the mean residual y counts for each of them: n updates with it,
        # each with one interval's R; that keeps the weights of the velocity noise telescoping
        self._dt_last = dt / intervals
        for _ in range(intervals):
            if self.estimates_friction:
                gain = self._update_with_friction(y, 0.5 * (nu0 + nu1), float(t), self._dt_last)
            else:
                R = self.residual_noise() if noise is None else noise  # one interval: the same R
                P_prior = self.P + self.Q
                gain = P_prior / (P_prior + R)
                self.w, self.P = kalman_random_walk(self.w, self.P, y, self.Q, R)
        self.w = self._bounded(self.w)
        if self.config.posture_extrapolation:
            self._filter_gravity(0.5 * (self.gravity(q0) + self.gravity(q1)), gain, dt)
        if self.estimates_friction:
            self.theta[: self.robot.nv] = self.w
        self.updates += 1
        return self.w

    def hold_rows(self, rows: np.ndarray) -> None:
        """ν-rows whose residuals carry a joint stop's reaction (:mod:`wipmpc.ismpc.joint_stops`) until changed.

        The next updates take the model's prediction for those rows' residuals: ŵ (and the friction
        corrections, θ̂) keep what they had there instead of learning the stop's reaction as a model
        error, which would stay in the model once the joint leaves the stop.
        """
        self._held_rows = np.asarray(rows, dtype=np.int64).reshape(-1)

    def _bounded(self, w: np.ndarray) -> np.ndarray:
        """w within ±``w_max`` entrywise (np.clip's numbers)."""
        return np.minimum(np.maximum(w, -self.w_max), self.w_max)

    def _update_candidates(self, Y: np.ndarray, R: np.ndarray) -> None:
        """Advances the residual filter of every candidate pairing j by its residual y_j (row j of Y)."""
        w, P = kalman_random_walk(self._candidate_w, self._candidate_P, Y, self.Q, R)
        self._candidate_w, self._candidate_P = self._bounded(w), P

    def _adopt_candidate(self, d: int) -> None:
        """ŵ and P as the filter of pairing d has them: the identified latency's estimate, not the old pairing's.

        An untold latency pairs each interval with the wrong torque until it is identified, and the
        residuals then carry the torque changes E (τ_{k−1−d} − τ_{k−1}): on navigation-circle, whose
        wheels swing from −8 to +10 N·m in its first 0.15 s, ŵ on v reached 66 N and −47 N before 2
        untold steps were identified at 0.18 s, and the phantom force then decayed over the
        filter's 0.2 s while the arms swung past their limits (reduced plant) or the robot fell
        (MuJoCo, 0.5-1.3 s). Each candidate pairing keeps its own residual filter from the
        identification's first interval on; at a switch the estimate continues from the winner's:
        a few N on v, and the reduced-plant run tracks (1.3 mm). On MuJoCo that start still falls
        (0.7-2.6 s): the first 0.18 s planned without the latency already tilted it past
        0.4 rad (``initial_delay_steps``). With the friction estimated too, w's block of θ̂ takes the
        candidate's ŵ (w's cross-covariances with the friction corrections are dropped): the
        corrections stay where they are, near their start in the first second where switches happen.
        """
        self.w, self.P = self._candidate_w[d].copy(), self._candidate_P[d].copy()
        if self.estimates_friction:
            nv = self.robot.nv
            self.theta[:nv] = self.w
            self.P_theta[:nv, :] = 0.0
            self.P_theta[:, :nv] = 0.0
            self.P_theta[np.arange(nv), np.arange(nv)] = self.P

    def skip(self, t: float, previous_plan: Any | None) -> None:
        """A step without a measurement (a sensor dropout, :mod:`wipmpc.ismpc.measurement`).

        The estimate is kept; the torque applied since ``previous_plan`` is kept in the delay line,
        so that later intervals still pair their states with the right torque. The next measured
        state is paired with the last one before the gap, over the whole gap with its mean torque
        (the residual filter); the observer (if any) restarts at the next measurement.
        """
        if previous_plan is None or not float(t) > float(previous_plan.t):
            self._gap = (None, [])
            return
        if self._gap is None:  # the gap starts: its first state is the last one measured
            self._gap = (getattr(previous_plan, "measured", None), [])
        tau = self._applied(previous_plan)
        if tau is not None:
            self._gap[1].append((tau, float(t) - float(previous_plan.t)))
        else:
            self._gap = (None, [])
        if self.observer is not None:
            self.observer.reset()
            self.nu_filtered = None

    def _observe(self, t: float, state: RobotState, previous_plan: Any | None) -> np.ndarray:
        """:meth:`update` through the state observer: ν̂ and θ̂ from the Kalman filter of (ν, θ)."""
        observer = self.observer
        assert observer is not None
        q1, nu1 = np.asarray(state.q, dtype=float), np.asarray(state.nu, dtype=float)
        dt = 0.0 if previous_plan is None else float(t) - float(previous_plan.t)
        tau = self._applied(previous_plan) if previous_plan is not None and dt > 0.0 else None
        if not (np.all(np.isfinite(q1)) and np.all(np.isfinite(nu1))):
            observer.reset()  # the next finite measurement restarts ν̂
            self.nu_filtered = None
            return self.w
        if previous_plan is None or not dt > 0.0 or observer.nu is None or tau is None:
            observer.start(q1, nu1, self.theta)
            self.nu_filtered = nu1.copy()
            return self.w
        H = self.regressor(observer.nu) if self.estimates_friction else np.eye(self.robot.nv)
        nu_hat, theta = observer.update(q1, nu1, tau, self.theta, H, dt)
        if not (np.all(np.isfinite(nu_hat)) and np.all(np.isfinite(theta))):
            observer.start(q1, nu1, self.theta)
            self.nu_filtered = nu1.copy()
            return self.w
        nv = self.robot.nv
        P = observer.P
        assert P is not None
        self.P_theta = P[nv:, nv:].copy()
        theta = project_onto_lower_bounds(theta, self.P_theta, self._theta_lower)
        theta[:nv] = np.clip(theta[:nv], -self.w_max, self.w_max)
        self.theta, self.w = theta, theta[:nv].copy()
        self.P = np.diag(self.P_theta)[:nv].copy()
        self.nu_filtered = nu_hat.copy()
        self.updates += 1
        return self.w

    def _applied(self, previous_plan: Any) -> np.ndarray | None:
        """τ_{k−1−d}, the torque behind the interval that ends now (None while it is not known).

        Adds the torque applied since ``previous_plan`` to the delay line first (d: :attr:`delay`).
        """
        self._torques.append(np.asarray(previous_plan.tau, dtype=float))
        d = self.delay
        return self._torques[-(d + 1)] if len(self._torques) >= d + 1 else None

    @property
    def delay(self) -> int:
        """The latency the residual pairs with [control steps]: identified (``identify_delay``) or told."""
        return self.delay_identifier.delay if self.delay_identifier is not None else self.config.delay_steps

    @property
    def warmed_up(self) -> bool:
        """Whether the estimate enters the model: ``warmup_steps`` updates done since the last reset."""
        return self.updates >= self.config.warmup_steps

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) of eq. (2): the model's generalized gravity force on each ν coordinate."""
        robot = self.robot
        g = pin.computeGeneralizedGravity(robot.model, self._data, robot.pin_configuration(q))
        return robot.G_pin.T @ np.asarray(g)

    def _filter_gravity(self, g: np.ndarray, gain: np.ndarray, dt: float) -> None:
        """ĝ_f ← ĝ_f + K (g − ĝ_f): the interval's g through the gains that moved ŵ; each arm's ŝ refitted."""
        if not np.all(np.isfinite(g)):
            return
        if self.gravity_filtered is None:
            self.gravity_filtered = g.copy()
        else:
            self.gravity_filtered = self.gravity_filtered + gain * (g - self.gravity_filtered)
        g_a, w_a = self.gravity_filtered[3:], self.w[3:]
        memory = self.config.load_scale_memory_s
        rho = float(np.exp(-dt / memory)) if memory > 0.0 else 0.0
        gg = np.array([float(g_a[c] @ g_a[c]) for c in self.arm_chains])
        gw = np.array([float(g_a[c] @ w_a[c]) for c in self.arm_chains])
        self._fit_gg = rho * self._fit_gg + gg
        self._fit_gw = rho * self._fit_gw + gw
        lo, hi = self.config.load_scale_bounds
        fit = self._fit_gw / (self._fit_gg + self.config.load_scale_prior)  # 1 − ŝ of each arm, λ: ŝ → 1
        for k, c in enumerate(self.arm_chains):
            self.load_scales[c] = np.clip(1.0 - fit[k], lo, hi)

    def at_posture(self, q: np.ndarray) -> np.ndarray:
        """ŵ for the model at the posture q: its arm rows extrapolated.

        ŵ_a + (1 − ŝ)(g_a(q) − ĝ_f,a), ŝ each arm's fitted load scale (:attr:`load_scales`) and ĝ_f the
        model's gravity filtered like ŵ (``posture_extrapolation`` of :class:`EstimatorConfig`); ŵ itself
        when that is off, with the observer, or before an update.
        """
        if not self.config.posture_extrapolation or self.observer is not None or self.gravity_filtered is None:
            return self.w
        q = np.asarray(q, dtype=float)
        if not np.all(np.isfinite(q)):
            return self.w
        w = self.w.copy()
        w[3:] += (1.0 - self.load_scales) * (self.gravity(q) - self.gravity_filtered)[3:]
        return np.clip(w, -self.w_max, self.w_max)

    def regressor(self, nu: np.ndarray) -> np.ndarray:
        """H(ν) of y = H θ, θ = (w, Δb, Δτ_c), shape (nv, nv + 2 n_u)."""
        v = self._G_j @ nu
        GT = self._G_j.T
        return np.hstack([np.eye(self.robot.nv), -GT * v, -GT * np.tanh(v / self._eps)])

    def friction_filter_noise(self) -> np.ndarray:
        """R of the filter on (w, Δb, Δτ_c): :meth:`residual_noise` when σ_ν is told, else ``measurement_noise``.

        Not the faster R of the light joints: with their friction estimated from the same residual it
        made the full-mix campaign (unknown joint friction, friction estimate on) pass 23 of its 200
        runs instead of 43, with 17 falls instead of 9; measured again with the friction projected
        onto ≥ 0, 96 with 1 fall against 93 with none, and with the warm-up 92 against 95, each
        with one fall (docs/ROBUSTNESS.md).
        """
        return self.residual_noise() if self._sigma_nu is not None else self.R

    def friction_filter_process_noise(self, R: np.ndarray) -> np.ndarray:
        """Q of the filter on (w, Δb, Δτ_c) with measurement noise R: ŵ keeps the residual filter's time constant.

        The entries of w get Q_i R_i / R_res,i (R_res: :meth:`residual_noise`), so that each one's Q/R, hence
        its steady gain √(Q/R) (:func:`steady_gain`), is the residual filter's: estimating the friction
        does not slow ŵ. With σ_ν untold the friction filter keeps R = ``measurement_noise`` on the light
        arm joints (:meth:`friction_filter_noise`), and with their Q unscaled ŵ_a lagged a posture-dependent
        error 3 times longer than without the friction estimate: helix with masses × 1.2 on the reduced
        plant folded its arm at the start (the elbow at its torque limit and then at its lower joint
        limit, 286 mm RMS, against 3.4 mm without the friction estimate; 3.7 mm now). The friction
        corrections keep ``friction_process_noise``: a faster w takes more of each innovation, so they
        move no faster than before (a faster R on those rows had moved them too, docs/ROBUSTNESS.md).
        """
        return np.r_[self.Q * R / self.residual_noise(), self._Q_friction]

    def _update_with_friction(self, y: np.ndarray, nu_mean: np.ndarray, t: float, dt: float) -> np.ndarray:
        """One Kalman update of θ = (w, Δb, Δτ_c) with the residual y; ŵ's gains on their own residuals.

        Through an impulsive interval (:attr:`friction_gate`) the corrections' rows of the gain are
        zero (the Schmidt-Kalman filter: Δb, Δτ_c are consider parameters) and P follows the Joseph
        form of that gain, P⁺ = (I − K H) P (I − K H)ᵀ + K R Kᵀ.
        """
        H = self.regressor(nu_mean)
        R = self.friction_filter_noise()
        P = self.P_theta + np.diag(self.friction_filter_process_noise(R))
        PHt = P @ H.T
        S = H @ PHt + np.diag(R)
        K = kalman_gain(PHt, S)
        nv = self.robot.nv
        if self.friction_gate.closed(t, y - H @ self.theta, dt):
            K[nv:, :] = 0.0
            A = np.eye(K.shape[0]) - K @ H
            P = A @ P @ A.T + (K * R) @ K.T
        else:
            P = P - K @ PHt.T
        self.P_theta = 0.5 * (P + P.T)
        self.theta = project_onto_lower_bounds(self.theta + K @ (y - H @ self.theta), self.P_theta, self._theta_lower)
        self.w = self.theta[:nv].copy()
        self.P = np.diag(self.P_theta)[:nv].copy()
        return np.clip(np.diag(K[:nv, :]), 0.0, 1.0)  # ŵ_i's gain on its own residual y_i

    @property
    def inertial_estimate(self) -> np.ndarray | None:
        """θ̂ of the adapted inertial parameters in their units (names: ``adaptation.parameters.names``), or None."""
        if self.adaptation is None:
            return None
        return self.adaptation.physical(self.adaptation.xi)

    def apply_adaptation(self, model: object) -> bool:
        """Writes π₀ + C θ̂ into ``model`` (the controller's copy) if θ̂ moved enough; whether it did.

        While an untold latency's pairing is not trusted (:attr:`DelayIdentifier.trusted`) the model
        stays the nominal one: θ̂ learns from the start but may be fitted to the wrong torques (it
        starts over at a switch). Written from the start, that θ̂ kicked the arms of the
        unknown-latency campaign's 2-step runs past their joint limits in their first 0.2 s.
        """
        if self.adaptation is None:
            return False
        identifier = self.delay_identifier
        trusted = identifier is None or identifier.trusted
        target = self.adaptation.xi if trusted else np.zeros_like(self.adaptation.xi)
        if not self.adaptation.apply(model, target):
            return False
        # bumpless: ŵ runs on the residual of the model the controller holds, y₀ + Φ ξ_model, which
        # moves by Φ Δξ when the model does; ŵ moves with it (by Φ averaged as ŵ averages y: the
        # last interval's Φ carries its acceleration noise) instead of following it with its lag
        if self._columns is not None:
            self.w = self._bounded(self.w + self._columns @ (target - self._xi_model))  # y = y₀ + Φ ξ
            if self.estimates_friction:
                self.theta[: self.robot.nv] = self.w
        self._xi_model = np.array(target, dtype=float)
        return True

    @property
    def friction_estimate(self) -> JointFriction | None:
        """The joints' friction as estimated (the URDF's modelled values + the corrections, ≥ 0).

        None when friction is not estimated (the model keeps the URDF's).
        """
        if not self.estimates_friction:
            return None
        robot, n_u = self.robot, self.robot.n_u
        damping = np.zeros(robot.model.nv) if self._friction is None else self._friction.damping.copy()
        coulomb = np.zeros(robot.model.nv) if self._friction is None else self._friction.coulomb.copy()
        damping[self._joints] = np.maximum(damping[self._joints] + self.theta[robot.nv : robot.nv + n_u], 0.0)
        coulomb[self._joints] = np.maximum(coulomb[self._joints] + self.theta[robot.nv + n_u :], 0.0)
        names = robot.actuator_names
        by_joint = {n: (float(damping[j]), float(coulomb[j])) for n, j in zip(names, self._joints)}
        return JointFriction(damping, coulomb, by_joint, modeled=True, smoothing_rad_s=self._eps)


def arm_chains(robot: Robot) -> list[np.ndarray]:
    """The arm coordinates (indices into q_a) grouped by kinematic chain: one array per arm.

    Two arm joints share a chain when one is an ancestor of the other through arm joints; the
    groups follow the chains' roots (the arm joints whose parent is no arm joint).
    """
    model, G = robot.model, robot.G_pin
    n_a = robot.nv - 3
    v_of = [int(np.flatnonzero(G[:, 3 + i])[0]) for i in range(n_a)]  # each q_a's Pinocchio velocity
    joint_of = {model.joints[j].idx_v: j for j in range(1, model.njoints) if model.joints[j].nv == 1}
    arm_joints = {joint_of[v]: i for i, v in enumerate(v_of) if v in joint_of}
    roots: dict[int, list[int]] = {}
    for j, i in arm_joints.items():
        root = j
        while model.parents[root] in arm_joints:
            root = model.parents[root]
        roots.setdefault(root, []).append(i)
    alone = [[i] for i, v in enumerate(v_of) if v not in joint_of]  # not a one-dof joint: a chain of its own
    return [np.array(sorted(v)) for _, v in sorted(roots.items())] + [np.array(v) for v in alone]


def make_estimator(robot: Robot, config: EstimatorConfig | None) -> DisturbanceEstimator | None:
    """The estimator of ``config``, or None when it is absent or disabled."""
    if config is None or not config.enabled:
        return None
    return DisturbanceEstimator(robot, config)
