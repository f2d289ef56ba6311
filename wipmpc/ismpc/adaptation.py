"""Online adaptation of the controller's inertial parameters (issue 9: an explicit CoM and payload estimate).

A constant generalized force ŵ (:mod:`wipmpc.ismpc.estimator`) removes a constant model error,
but a payload in a hand or a torso CoM offset makes a force that changes with the posture (its
gravity moment) and with the accelerations (its inertia). Those are linear in a few inertial
parameters θ (:mod:`wipmpc.dynamics.inertial_parameters`, π = π₀ + C θ), so the estimator's
residual of eq. (2) over the last interval is too:

    y₀ = M̄₀ (ν₁ − ν₀)/Δt + c̄₀ − E τ = G_pinᵀ Ȳ π₀ − E τ = w − Φ θ,   Φ = G_pinᵀ Ȳ C,

with the subscript 0 for the *nominal* model, Ȳ the mean of the regressor at the interval's two
states (the trapezoidal rule of the estimator) and w what θ does not explain. The estimator's
Kalman filter estimates (w, θ) jointly: θ a slow random walk (a forgetting factor) from a prior
θ ~ N(0, P_θ) (a regularization toward the URDF), w the fast one it was. The controller writes
π₀ + C θ̂ into its own copy of the Pinocchio model whenever θ̂ has moved by more than a
threshold, so that everything downstream — Ψ, α, f̄_η of (9), φ*, the tail (11) and the target
of (13), the torque rows (15) and eq. (17) — uses the adapted model; ŵ keeps only the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.inertial_parameters import (
    InertialParameterSet,
    inertia_is_physical,
    parameter_set,
    reduced_regressor,
    set_dynamic_parameters,
)
from wipmpc.robot.description import Robot


@dataclass(frozen=True)
class AdaptationConfig:
    """Settings of the inertial-parameter adaptation (``[estimator.adaptation]`` of a scenario).

    Attributes:
        enabled: Whether the controller adapts its inertial parameters (needs the estimator on).
        bodies: "body" (the root link and the links locked to it) or frame names: the mass and
            first moment (m, m c) of each one's joint are adapted.
        payloads: Hand labels or frame names: a point mass at each frame's origin is adapted.
        scale: Whether one factor on all the model's inertial parameters is adapted.
        process_noise: Variance of θ's random walk per control step, in units of θ's typical size
            (30 % of a body's mass, 5 cm of its CoM, 5 % of the robot's mass for a payload, 0.3
            for the scale): the forgetting factor.
        initial_covariance: Prior variance of θ = 0 in the same units: the regularization.
        refresh_threshold: The model is rewritten when an entry of θ̂ has moved by more than this
            (same units) since it last was.
    """

    enabled: bool = True
    bodies: tuple[str, ...] = ("body",)
    payloads: tuple[str, ...] = ("left", "right")
    scale: bool = True
    process_noise: float = 1e-5
    initial_covariance: float = 1.0
    refresh_threshold: float = 0.01


class InertialAdaptation:
    """The regressor columns of θ and the write-back of θ̂ into a model.

    Args:
        robot: The nominal robot (π₀, and the Pinocchio data of the regressor).
        config: Which parameters, their covariances, the refresh threshold.
    """

    def __init__(self, robot: Robot, config: AdaptationConfig) -> None:
        self.robot = robot
        self.config = config
        self.parameters: InertialParameterSet = parameter_set(robot, config.bodies, config.payloads, config.scale)
        self._data = robot.model.createData()
        self._CS = self.parameters.C * self.parameters.size  # π = π₀ + C S ξ, ξ = θ / size
        self.reset()

    @property
    def p(self) -> int:
        """Number of adapted parameters."""
        return self.parameters.p

    def reset(self) -> None:
        """Forgets what was written: the next :meth:`apply` writes the current estimate."""
        self._applied: np.ndarray | None = None

    def residual_and_columns(
        self, q0: np.ndarray, nu0: np.ndarray, q1: np.ndarray, nu1: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(G_pinᵀ Ȳ π₀, Φ S) over the interval: M̄₀ ν̇ + c̄₀ of the nominal model and θ's columns (scaled).

        Ȳ = (Y(q₀, ν₀, ν̇) + Y(q₁, ν₁, ν̇))/2 with ν̇ = (ν₁ − ν₀)/Δt: the trapezoidal rule of the residual.
        """
        a = (nu1 - nu0) / dt
        Y = 0.5 * (
            reduced_regressor(self.robot, self._data, q0, nu0, a)
            + reduced_regressor(self.robot, self._data, q1, nu1, a)
        )
        return Y @ self.parameters.pi_nominal, Y @ self._CS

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


def make_adaptation(robot: Robot, config: AdaptationConfig | None) -> InertialAdaptation | None:
    """The adaptation of ``config``, or None when it is absent, disabled or adapts nothing."""
    if config is None or not config.enabled:
        return None
    adaptation = InertialAdaptation(robot, config)
    return adaptation if adaptation.p > 0 else None
