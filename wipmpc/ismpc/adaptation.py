"""Online adaptation of the controller's inertial parameters (issue 9: an explicit CoM and payload estimate).

A constant generalized force ŵ (:mod:`wipmpc.ismpc.estimator`) removes a constant model error,
but a payload in a hand or a torso CoM offset makes a force that changes with the posture (its
gravity moment) and with the accelerations (its inertia). Those are linear in a few inertial
parameters θ (:mod:`wipmpc.dynamics.inertial_parameters`, π = π₀ + C θ), so the estimator's
residual of eq. (2) over the last interval is too:

    y₀ = M̄₀ (ν₁ − ν₀)/Δt + c̄₀ − E τ = G_pinᵀ Ȳ π₀ − E τ = w − Φ θ,   Φ = G_pinᵀ Ȳ C,

with the subscript 0 for the *nominal* model, Ȳ the mean of the regressor at the interval's two
states (the trapezoidal rule of the estimator) and w what θ does not explain.

y₀ and Φ hold the measured acceleration (ν₁ − ν₀)/Δt, whose sensor noise is large and enters
both: fitted as they are, the noise pulls θ toward the values that cancel it (errors in
variables: a mass scale toward −1). Both are passed through the same first-order low-pass
filter (time constant ``filter_s``, 1 s), which keeps y₀,f = b − Φ_f θ exact for a constant θ and
a constant b, and averages the noise: the velocity differences telescope, so the filtered
acceleration carries σ_ν √2 / ``filter_s`` of it. Both filters start at zero, which keeps the
relation exact from the first interval (started at the first residual, the filter held that
one noisy interval for a time constant: with the default sensor noise, navigation-sine #66 of
the known-latency campaign, whose body is 0.9 kg heavier, read −2.4 kg at 0.4 s). A Kalman
filter on (b, θ) — b a slow random walk (``bias_process_noise``), θ a slower one (a forgetting
factor) from a prior θ ~ N(0, P_θ) (a regularization toward the URDF) — estimates θ. A push is
a force no inertial parameter explains: θ̂ is frozen while one acts
(:meth:`InertialAdaptation.impulsive`). The estimator's ŵ filter then runs on the residual of
the model the controller holds, y₀ + Φ θ̂_model, as it did on y₀ (so that with θ̂ = 0 nothing
changes), and moves by Φ Δθ̂ when that model is rewritten. The controller writes
π₀ + C θ̂ into its own copy of the Pinocchio model whenever θ̂ has moved by more than a
threshold, so that everything downstream — Ψ, α, f̄_η of (9), φ*, the tail (11) and the target
of (13), the torque rows (15) and eq. (17) — uses the adapted model; ŵ keeps only the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wipmpc.dynamics.inertial_parameters import (
    InertialParameterSet,
    inertia_is_physical,
    parameter_set,
    reduced_regressor,
    set_dynamic_parameters,
)
from wipmpc.ismpc.impulse_gate import ImpulseGate
from wipmpc.ismpc.kalman import measurement_update
from wipmpc.jit import kernel
from wipmpc.robot.description import Robot


@dataclass(frozen=True)
class AdaptationConfig:
    """Settings of the inertial-parameter adaptation (``[estimator.adaptation]`` of a scenario).

    Attributes:
        enabled: Whether the controller adapts its inertial parameters (needs the estimator on);
            None: exactly when neither the state observer nor the friction estimate is on (the
            observer filters (ν, w) with the nominal model; a friction estimate beside θ̂ leaves
            both fitting the same velocity-correlated force: with θ̂ fitted to the residual less
            the friction estimate, navigation-sine with unknown wheel damping 1.6 N·m·s/rad stays
            up, but θ̂ reads 1.3 kg of body mass that is not there).
        bodies: "body" (the root link and the links locked to it) or frame names: the mass and
            first moment (m, m c) of each one's joint are adapted.
        payloads: Hand labels or frame names: a point mass at each frame's origin is adapted; None:
            every hand of the robot's joint map (none for a robot without hands).
        scale: Whether one factor on the inertial parameters of every link but the adapted bodies
            (arms, wheels) is adapted (:func:`~wipmpc.dynamics.inertial_parameters.parameter_set`). With links
            lighter than the URDF the body and the hands' point masses (≥ 0) cannot say that the
            arms are lighter; with the scale, 7 of the 10 known-latency campaign runs that the
            adaptation without it lost (masses × 0.71-0.78 among them) track again.
        process_noise: Variance of θ's random walk per control step, in units of θ's typical size
            (30 % of a body's mass, 5 cm of its CoM, 5 % of the robot's mass for a payload, 0.3
            for the scale): the forgetting factor.
        initial_covariance: Prior variance of θ = 0 in the same units: the regularization.
        refresh_threshold: The model is rewritten when an entry of θ̂ has moved by more than this
            (same units) since it last was.
        measurement_noise: R of the filtered residual [N², (N·m)²] per ν entry.
        filter_s: Time constant of the low-pass filter on the residual and the regressor [s]. The
            filtered acceleration's sensor noise falls as 1/``filter_s`` while y₀,f = b − Φ_f θ stays
            exact; 1 s against 0.2 s took navigation-sine with 2 kg in the left hand and the default
            sensor noise from 10.1 to 7.6 mm (reduced plant, measured before the zero start and the
            impulse gate, docs/ROBUSTNESS.md).
        static: θ's columns from the gravity part of the regressor alone, Y(q, 0, 0) (no measured
            velocity or acceleration in them: sensor noise and latency do not bias θ̂); False: the
            full Y(q, ν, ν̇).
        bias_process_noise: Variance of b's random walk per step [N², (N·m)²]; None: the
            estimator's ``process_noise`` (ŵ's, 0.01). A b as fast as ŵ takes the share of the
            acceleration-correlated force that θ should explain: 1e-3 against 0.01 took the run
            of ``filter_s`` from 7.6 to 6.3 mm.
        impulse_gate: An interval whose innovation (the adapted model's residual less ŵ), low-passed
            over :data:`~wipmpc.ismpc.impulse_gate.IMPULSE_FILTER_S`, exceeds this many times its
            running RMS on any coordinate is an impulsive force (a push, a collision) that no inertial
            parameter explains: θ̂ is not updated from it nor for ``impulse_hold_s`` after (ŵ still
            is). None: no gate.
        impulse_hold_s: How long θ̂ stays frozen after an impulsive interval [s].
    """

    enabled: bool | None = None
    bodies: tuple[str, ...] = ("body",)
    payloads: tuple[str, ...] | None = None
    scale: bool = True
    process_noise: float = 1e-5
    initial_covariance: float = 1.0
    refresh_threshold: float = 0.01
    measurement_noise: float = 1.0
    filter_s: float = 1.0
    static: bool = False
    bias_process_noise: float | None = 1e-3
    impulse_gate: float | None = 4.0
    impulse_hold_s: float = 0.3


class InertialAdaptation:
    """The regressor columns of θ and the write-back of θ̂ into a model.

    Args:
        robot: The nominal robot (π₀, and the Pinocchio data of the regressor).
        config: Which parameters, their covariances, the refresh threshold.
        bias_process_noise: Variance of b's random walk per step, per ν entry (the estimator's Q).
    """

    def __init__(self, robot: Robot, config: AdaptationConfig, bias_process_noise: np.ndarray | None = None) -> None:
        self.robot = robot
        self.config = config
        nv = robot.nv
        self.parameters: InertialParameterSet = parameter_set(
            robot, config.bodies, tuple(robot.hands) if config.payloads is None else config.payloads, config.scale
        )
        self._data = robot.model.createData()
        self._CS = self.parameters.C * self.parameters.size  # π = π₀ + C S ξ, ξ = θ / size
        self._pi_CS = np.column_stack([self.parameters.pi_nominal, self._CS])
        if config.bias_process_noise is not None:
            Q_b = np.full(nv, config.bias_process_noise)
        else:
            Q_b = np.full(nv, 1e-2) if bias_process_noise is None else np.asarray(bias_process_noise, dtype=float)
        self._Q = np.r_[Q_b, np.full(self.parameters.p, config.process_noise)]
        self._P0 = np.diag(np.r_[np.full(nv, 1.0), np.full(self.parameters.p, config.initial_covariance)])
        self._R = np.full(nv, config.measurement_noise)
        self._H = np.hstack([np.eye(nv), np.zeros((nv, self.parameters.p))])  # the measurement matrix's buffer
        self._lo, self._hi = self.bounds()
        self.gate = ImpulseGate(config.impulse_gate, config.impulse_hold_s)
        self.reset()

    @property
    def p(self) -> int:
        """Number of adapted parameters."""
        return self.parameters.p

    def reset(self) -> None:
        """Forgets the estimate (θ̂ = 0, b̂ = 0, P = P₀) and what was written: the next :meth:`apply` writes."""
        self._applied: np.ndarray | None = None
        self.restarts = 0
        self.gate.reset()
        self._restart()

    def _restart(self) -> None:
        """θ̂ = 0, b̂ = 0, P = P₀ and the filters from zero (what was written stays until the next :meth:`apply`)."""
        nv = self.robot.nv
        self.state = np.zeros(nv + self.p)  # (b, ξ)
        self.P = self._P0.copy()
        self._y_f = np.zeros(nv)  # both filters start at 0: y₀,f = b − Φ_f S ξ holds from the first interval
        self._Phi_f = np.zeros((nv, self.p))

    @property
    def xi(self) -> np.ndarray:
        """ξ̂ = θ̂ / size."""
        return self.state[self.robot.nv :]

    def impulsive(self, t: float, innovation: np.ndarray, dt: float) -> bool:
        """Whether θ̂ is frozen at ``t``: the impulse gate (:class:`~wipmpc.ismpc.impulse_gate.ImpulseGate`)."""
        return self.gate.closed(t, innovation, dt)

    def update(self, y0: np.ndarray, columns: np.ndarray, dt: float) -> None:
        """Folds in one interval: the nominal residual y₀ and θ's columns Φ S (both low-pass filtered)."""
        beta = dt / (self.config.filter_s + dt)
        state = self.state.copy()  # a new array, as before: a caller may hold the last one
        # at a bound other than 0 (half or twice a body's mass, its CoM 20 cm off, a scale of ½ or 2)
        # the estimate has run away along a direction the motion does not excite (with sensor noise,
        # navigation-sine at masses × 0.72 took the body to −6.6 kg and the scale to +1.0 and fell):
        # it starts over from the prior; else ξ̂ is clipped to its bounds (a payload's mass ≥ 0, ...)
        far = _filtered_update(
            y0, columns, beta, self._y_f, self._Phi_f, self._H, self.P, self._Q, self._R, state, self._lo, self._hi
        )  # fmt: skip
        if far:
            self.restarts += 1
            self._restart()
            return
        self.state = state

    def residual_and_columns(
        self, q0: np.ndarray, nu0: np.ndarray, q1: np.ndarray, nu1: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(G_pinᵀ Ȳ π₀, Φ S) over the interval: M̄₀ ν̇ + c̄₀ of the nominal model and θ's columns (scaled).

        Ȳ = (Y(q₀, ν₀, ν̇) + Y(q₁, ν₁, ν̇))/2 with ν̇ = (ν₁ − ν₀)/Δt: the trapezoidal rule of the residual.
        """
        robot, data = self.robot, self._data
        G = robot.G_pin
        a_pin = G @ ((nu1 - nu0) / dt)
        regressor = pin.computeJointTorqueRegressor
        Y = np.array(regressor(robot.model, data, robot.pin_configuration(q0), G @ nu0, a_pin))  # Y(q₀, ν₀, ν̇)
        Y += regressor(robot.model, data, robot.pin_configuration(q1), G @ nu1, a_pin)  # + Y(q₁, ν₁, ν̇)
        if self.config.static:
            Y_pi = 0.5 * G.T @ (Y @ self.parameters.pi_nominal)
            zero = np.zeros(robot.nv)
            Y0, Y1 = reduced_regressor(robot, data, q0, zero, zero), reduced_regressor(robot, data, q1, zero, zero)
            return Y_pi, 0.5 * (Y0 + Y1) @ self._CS
        Z = G.T @ (Y @ self._pi_CS)  # (π₀ | C S) first: 1 + p columns instead of 10 (njoints − 1)
        Z *= 0.5
        return Z[:, 0], np.ascontiguousarray(Z[:, 1:])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The physical bounds of ξ = θ / size."""
        s = self.parameters.size
        return self.parameters.lower / s, self.parameters.upper / s

    def physical(self, xi: np.ndarray) -> np.ndarray:
        """θ = size · ξ, in the parameters' units."""
        return self.parameters.size * xi

    def apply(self, model: object, xi: np.ndarray) -> bool:
        """Writes π₀ + C θ̂ into ``model`` if θ̂ moved by more than the threshold; whether it did.

        A θ̂ that would make a body unphysical (its inertia at the CoM not positive definite) is
        not written.
        """
        if (
            self._applied is not None
            and np.max(np.abs(xi - self._applied), initial=0.0) <= self.config.refresh_threshold
        ):
            return False
        pi = self.parameters.pi_nominal + self._CS @ xi
        joints = self.parameters.joints
        if not all(inertia_is_physical(pi[10 * (j - 1) : 10 * j]) for j in joints):
            return False
        set_dynamic_parameters(model, pi, joints)
        self._applied = np.array(xi, dtype=float)
        return True

    def estimate(self, xi: np.ndarray) -> dict[str, float]:
        """θ̂ by name, in the parameters' units."""
        return {name: float(v) for name, v in zip(self.parameters.names, self.physical(xi), strict=True)}


def make_adaptation(
    robot: Robot,
    config: AdaptationConfig | None,
    bias_process_noise: np.ndarray | None = None,
    by_default: bool = True,
) -> InertialAdaptation | None:
    """The adaptation of ``config``, or None when it is absent, disabled or adapts nothing.

    ``by_default``: whether ``enabled = None`` (unset) means on.
    """
    if config is None or not (by_default if config.enabled is None else config.enabled):
        return None
    adaptation = InertialAdaptation(robot, config, bias_process_noise)
    return adaptation if adaptation.p > 0 else None


@kernel("b1(f8[:], f8[:, :], f8, f8[:], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:], f8[:], f8[:], f8[:])")
def _filtered_update(y0, columns, beta, y_f, Phi_f, H, P, Q, R, state, lo, hi):
    """:meth:`InertialAdaptation.update` in place; whether ξ̂ reached a bound other than 0 (then ξ̂ is not clipped).

    y₀,f += β (y₀ − y₀,f), Φ_f += β (Φ S − Φ_f), H = [I | −Φ_f], P += diag Q, the Kalman update of
    (b, ξ) from y₀,f = b − Φ_f S ξ (:func:`~wipmpc.ismpc.kalman.measurement_update`).
    """
    nv, p = Phi_f.shape
    for i in range(nv):
        y_f[i] += beta * (y0[i] - y_f[i])
        for j in range(p):
            Phi_f[i, j] += beta * (columns[i, j] - Phi_f[i, j])
            H[i, nv + j] = -Phi_f[i, j]
    for i in range(nv + p):
        P[i, i] += Q[i]
    measurement_update(state, P, H, R, y_f)
    far = False
    for j in range(p):
        x = state[nv + j]
        if (x <= lo[j] and lo[j] != 0.0) or (x >= hi[j] and hi[j] != 0.0):
            far = True
    if not far:
        for j in range(p):
            state[nv + j] = min(max(state[nv + j], lo[j]), hi[j])
    return far
