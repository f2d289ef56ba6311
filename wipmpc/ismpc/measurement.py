"""What the controller receives each step: a checked (t, x), and sensor dropouts bridged.

A real-time loop hands :meth:`ISMPC.step` whatever its state estimator produced. A state of the
wrong size or a time that is not finite is a programming error of the caller and raises at once,
saying which field and what was expected. A state with a non-finite entry is a fault of the
sensing (a dropped packet, an encoder glitch): with it the step would plan from nothing, and a
zero torque for a few steps lets a balancing robot fall (measured: helix on the reduced plant
with one measurement in ten lost falls at 3.3 s). Instead the controller bridges up to
``dropout_steps`` consecutive such measurements with its own prediction (dead reckoning): the
state the last plan started from, x̂(t_{k−1}), integrated through the torque it applied, with
the model of that plan (eqs. (1)-(2) with ŵ and the modelled joint friction, classical RK4 per
control interval, as the latency prediction of :mod:`wipmpc.ismpc.latency`),

    x̂(t_k) = Φ_RK4(x̂(t_{k−1}), τ_{k−1}, t_k − t_{k−1}).

The prediction is open loop (the pitch mode is unstable), so the bridge is kept short; past
``dropout_steps`` the measurement is used as it is, and the step returns a zero torque marked
``no measurement`` (:class:`~wipmpc.ismpc.controller.Plan`; not counted as a QP failure).
A simulation reports how many measurements were lost and how many of those were bridged
(summary.json ``disturbances.measurements_lost`` / ``measurements_bridged``).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from wipmpc.dynamics.forward_dynamics import ReducedDynamics
from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.latency import integrate_held
from wipmpc.robot.description import Robot
from wipmpc.robot.joint_dynamics import JointFriction

#: Consecutive lost measurements bridged by default: 0.1 s of open-loop prediction at δ = 0.02 s.
DEFAULT_DROPOUT_STEPS = 5


def _real_vector(value: object, name: str) -> np.ndarray:
    """``value`` as a float array, or a ValueError naming ``name`` (strings, complex numbers, objects)."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"ISMPC.step: {name} must hold real numbers, got an array of {raw.dtype}")
    return np.array(raw, dtype=float)


def checked_input(robot: Robot, t: float, state: RobotState) -> tuple[float, RobotState]:
    """(t, a float copy of ``state``) once both have the robot's shapes and t is finite.

    Raises:
        ValueError: t is not a finite real number, ``state`` has no q and ν, they hold other than
            real numbers, or they do not have 4 + n_a / 3 + n_a entries.
    """
    if isinstance(t, np.ndarray) and t.ndim == 0 and t.dtype.kind in "iuf":  # a 0-d array, e.g. a clock's
        t = t.item()
    if isinstance(t, (bool, np.bool_)) or not isinstance(t, numbers.Real):
        raise ValueError(f"ISMPC.step: t must be a time in seconds (a real number), got {t!r}")
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"ISMPC.step: t must be a finite time in seconds, got {t!r}")
    if not (hasattr(state, "q") and hasattr(state, "nu")):
        raise ValueError(f"ISMPC.step: state must be a RobotState(q=..., nu=...), got a {type(state).__name__}")
    q, nu = _real_vector(state.q, "state.q"), _real_vector(state.nu, "state.nu")
    n_a = robot.n_a
    if q.shape != (robot.nq,):
        raise ValueError(
            f"ISMPC.step: state.q has shape {q.shape}; this robot's q = (x, y, θ, φ, q_a) has "
            f"{robot.nq} entries (4 + n_a, n_a = {n_a})"
        )
    if nu.shape != (robot.nv,):
        raise ValueError(
            f"ISMPC.step: state.nu has shape {nu.shape}; this robot's ν = (v, ω, v_φ, v_a) has "
            f"{robot.nv} entries (3 + n_a, n_a = {n_a})"
        )
    return t, RobotState(q=q, nu=nu)


class DropoutBridge:
    """Replaces a non-finite measurement by the prediction of the last plan (module docstring).

    Args:
        robot: The controller's robot model.
        max_steps: The most consecutive measurements bridged (``dropout_steps``); 0: none.
        dt: δ, the control period [s]: one RK4 step per period of the prediction.
    """

    def __init__(self, robot: Robot, max_steps: int, dt: float) -> None:
        self.max_steps = int(max_steps)
        self.dt = float(dt)
        self._dynamics = ReducedDynamics(robot) if self.max_steps > 0 else None
        self.consecutive = 0

    def reset(self) -> None:
        """Forgets the count of consecutive bridged steps."""
        self.consecutive = 0

    def bridge(
        self,
        t: float,
        state: RobotState,
        last_plan: Any | None,
        w: np.ndarray | None,
        friction: JointFriction | None,
    ) -> RobotState | None:
        """x̂(t) when ``state`` is not finite and the last plan allows a prediction; else None.

        None also for a finite state (which resets the count of consecutive dropouts).
        """
        if np.isfinite(state.q).all() and np.isfinite(state.nu).all():
            self.consecutive = 0
            return None
        if self._dynamics is None or last_plan is None or self.consecutive >= self.max_steps:
            return None
        q0, nu0 = last_plan.prediction.q[0], last_plan.prediction.nu[0]
        tau = np.asarray(last_plan.tau, dtype=float)
        duration = t - float(last_plan.t)
        if not (duration > 0.0 and np.isfinite(q0).all() and np.isfinite(nu0).all() and np.isfinite(tau).all()):
            return None
        q0, nu0 = np.array(q0, dtype=float), np.array(nu0, dtype=float)
        x = integrate_held(self._dynamics, q0, nu0, [(tau, duration)], self.dt, w, friction)
        if x is None:
            return None
        self.consecutive += 1
        return RobotState(q=x[0], nu=x[1])
