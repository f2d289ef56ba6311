"""Known-latency compensation: the measured (old) state predicted forward to now (a Smith predictor).

With a measurement latency of d control steps the state x̃_k that reaches the controller at
t_k is x(t_{k−d}); the torques τ_{k−d}, ..., τ_{k−1} that the controller itself applied since
are known. Planning from x̃_k would plan d steps in the past. Instead the controller integrates
its own model, eqs. (1)-(2) with the disturbance estimate and the modelled joint friction,

    M(q) ν̇ + c(q, ν) + G_pinᵀ τ_f = E τ_j + ŵ,   τ_j held over [t_j, t_{j+1}),   j = k−d .. k−1,

from x̃_k to x̂(t_k) (classical RK4, :data:`SUBSTEPS` steps per interval) and plans from x̂(t_k).
On the exact model (ŵ = 0, no noise) x̂(t_k) = x(t_k) up to the integration error (a test
checks 2e-5 against the reduced plant, 1e-9 with the plant's own substeps). Before d torques
have been applied (the first steps after a reset) the measurement is at most as old as the
controller's start, and the prediction runs through the torques there are.

Delay compensation by forward prediction is the standard MPC practice (e.g. Findeisen & Allgöwer
2004, "Computational delay in nonlinear model predictive control"; the Smith predictor for linear
plants). The estimator (:mod:`wipmpc.ismpc.estimator`) keeps comparing measurements with
measurements: its residual pairs x̃_{k−1}, x̃_k with τ_{k−1−d} (``delay_steps = d``).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable

import numpy as np

from wipmpc.dynamics.forward_dynamics import ReducedDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import JointFriction

#: RK4 steps per control interval of the prediction (4 model evaluations, ~75 µs, each).
#: Measured on navigation-sine: one 20-ms step per interval agrees with the reduced plant's 5-ms
#: RK4 to 6e-6 after 2 intervals, 3 orders below the sensor noise (2 mrad); 4 agree to 1e-10.
SUBSTEPS = 1


def integrate_held(
    dynamics: ReducedDynamics,
    q: np.ndarray,
    nu: np.ndarray,
    held: Iterable[tuple[np.ndarray, float]],
    dt: float,
    w: np.ndarray | None,
    friction: JointFriction | None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(q, ν) after each (τ, duration) of ``held`` in turn: eqs. (1)-(2) with ŵ and the friction.

    Classical RK4 with ⌈duration / δ⌉ (at least :data:`SUBSTEPS`) steps per torque; None when the
    result is not finite.
    """
    force = None if w is None or not np.any(w) else np.asarray(w, dtype=float)
    for tau, duration in held:
        substeps = max(SUBSTEPS, math.ceil(duration / dt - 1e-9))
        q, nu = dynamics.rk4(q, nu, tau, duration, substeps, force, friction)
    if not (np.isfinite(q).all() and np.isfinite(nu).all()):
        return None
    return q, nu


class LatencyCompensation:
    """Keeps the last ``steps`` torques and predicts a measured state forward through them.

    Args:
        robot: The controller's robot model.
        steps: The latency d [control steps], ≥ 1.
        dt: δ, the control period [s].
    """

    def __init__(self, robot: Robot, steps: int, dt: float) -> None:
        self.steps = int(steps)
        self.active = self.steps  # the prediction runs through the last `active` torques (≤ steps; identified)
        self.dt = float(dt)
        self.dynamics = ReducedDynamics(robot)
        self._torques: collections.deque[np.ndarray] = collections.deque(maxlen=self.steps)

    def reset(self) -> None:
        """Forgets the applied torques."""
        self._torques.clear()

    def record(self, tau: np.ndarray) -> None:
        """Remembers the torque applied over the coming interval [N·m] (call once per step)."""
        self._torques.append(np.array(tau, dtype=float))

    @property
    def torques(self) -> tuple[np.ndarray, ...]:
        """The torques the prediction runs through, oldest first."""
        return tuple(self._torques)

    def predict(self, measured: RobotState, w: np.ndarray | None, friction: JointFriction | None) -> RobotState:
        """x̂(t_k): ``measured`` (x(t_{k−d})) integrated through the kept torques with ŵ and the friction.

        A non-finite measurement or prediction is returned as the measurement (the controller's
        own checks handle it).
        """
        q = np.asarray(measured.q, dtype=float)
        nu = np.asarray(measured.nu, dtype=float)
        torques = list(self._torques)[max(0, len(self._torques) - self.active) :] if self.active > 0 else []
        if not torques or not (np.isfinite(q).all() and np.isfinite(nu).all()):
            return RobotState(q=q, nu=nu)
        x = integrate_held(self.dynamics, q, nu, ((tau, self.dt) for tau in torques), self.dt, w, friction)
        return RobotState(q=q, nu=nu) if x is None else RobotState(q=x[0], nu=x[1])
