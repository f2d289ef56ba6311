"""Arm joints resting on a mechanical stop that carries their load (``[mpc] joint_stops``).

A URDF position limit is a hard stop on most real arms and on the MuJoCo plant. A joint pressed
into its stop by a load its motor cannot lift (a forearm heavier than the model's, a payload)
stays there, and the stop gives what the motor does not:

    (M ν̇ + c − w)_j = τ_j + λ_j,   λ_j ≥ 0 pushing away from the stop, λ_j > 0 only while q_j is on it.

The paper's model (eqs. (2), (15)) has no stop: it reads the joint as one its motor alone must
hold. A plan that moves the rest of the arm (raising the shoulder raises the forearm's gravity
moment about the elbow) then needs an elbow torque beyond τ_M on the row (15), and the QP keeps
the shoulder where it is: helix with links × 1.2 on MuJoCo, even on the plant's exact model, the
hand 0.26 m below its path, the shoulder at 4.8 of its 6 N·m, the elbow straight on its stop at
its 1.1 N·m.

A joint is *held* when it is within ``band`` of a limit, not moving off it faster than
``speed_tolerance``, and the torque the model says holds it there at rest (eq. (17) with u = 0 at
x^k, ŵ included) presses it into the stop with at least ``hold`` τ_M: its motor can barely hold it
off the stop, and a plan that moves the rest of the arm would need more. While held, the step's QP
(:class:`~wipmpc.ismpc.condensed.CondensedQPBuilder`)

* fixes the joint's input at zero over the horizon (equality rows u_j^{k+i} = 0): the plan keeps it
  where it is, on or within ``band`` of the stop; it cannot count on the stop to drive the joint off
  it (a prototype of 2026-12-25 that only dropped the row let plans lift an elbow off its stop with
  torque no motor had, and the robot fell);
* drops its torque row (15) on the stop's side: what the motor does not give there, λ_j ≥ 0 does;
  the row on the other side stays;
* applies ``motor`` τ_M (by default all of τ_M) away from the stop on that joint instead of eq.
  (17)'s row: a load beyond it settles the joint on its stop, which then takes the rest, and a load
  that falls below it lifts the joint off;
* keeps the joint's rows of the disturbance estimate out of the update (its residual is λ_j, not a
  model error: :meth:`~wipmpc.ismpc.estimator.DisturbanceEstimator.hold_rows`).

It is released when its holding torque falls below ``release`` τ_M (the motor alone holds it with
margin: the paper's rows apply again), or when it leaves the band (whatever its speed inside it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StopSettings:
    """When an arm joint counts as resting on its stop.

    Attributes:
        band: A joint within this of a limit may rest on it [rad].
        speed_tolerance: ... unless it moves off the stop faster than this [rad/s] (a held joint
            stays held, whatever its speed, until it leaves the band).
        hold: Held from this share of τ_M of holding torque into the stop on.
        release: Released below this share (hysteresis: ``release`` < ``hold``).
        motor: The held joint's motor torque away from the stop, as a share of τ_M.
    """

    band: float = 0.05
    speed_tolerance: float = 0.1
    hold: float = 0.95
    release: float = 0.8
    motor: float = 1.0


class JointStops:
    """Which arm joints are held on a stop, step by step (see the module docstring).

    Args:
        lower, upper: The arm joints' limits [rad], shape (n_a,) (±inf: no stop on that side).
        tau_limit: Their τ_M [N·m], shape (n_a,).
        settings: The thresholds.
    """

    def __init__(
        self, lower: np.ndarray, upper: np.ndarray, tau_limit: np.ndarray, settings: StopSettings | None = None
    ) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.tau_limit = np.asarray(tau_limit, dtype=float)
        self.settings = settings or StopSettings()
        self.reset()

    def reset(self) -> None:
        """No joint held."""
        self.side = np.zeros(self.lower.size, dtype=int)  # +1: held on its lower stop (the stop pushes +), −1: upper
        self.holds = 0  # how many times a joint was taken as held

    def update(self, q: np.ndarray, nu: np.ndarray, holding_torque: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """The joints held at this step, from the state and the model's holding torques; returns :attr:`side`.

        Args:
            q: q^k (reduced coordinates: q_a from entry 4).
            nu: ν^k (v_a from entry 3).
            holding_torque: The arm torques that hold a configuration at rest [N·m] (eq. (17) at
                ν = 0, u = 0), called only when an arm joint is near a limit.
        """
        q_a, v_a = q[4:], nu[3:]
        if not (np.isfinite(q_a).all() and np.isfinite(v_a).all()):
            self.side[:] = 0
            return self.side
        s = self.settings
        # a joint moving off a stop faster than the tolerance is not taken as resting; one held stays
        # held while in the band (MuJoCo's soft stop lets a loaded joint bounce off at 0.1-0.3 rad/s)
        near_lo = (q_a - self.lower <= s.band) & ((v_a <= s.speed_tolerance) | (self.side == 1))
        near_hi = (self.upper - q_a <= s.band) & ((v_a >= -s.speed_tolerance) | (self.side == -1))
        if not (near_lo.any() or near_hi.any()):
            self.side[:] = 0
            return self.side
        tau_hold = holding_torque(q)
        load = tau_hold / self.tau_limit  # > 0: into the lower stop (the motor pushes +)
        held_lo = self.side == 1
        held_hi = self.side == -1
        lo = near_lo & (load >= np.where(held_lo, s.release, s.hold))
        hi = near_hi & (-load >= np.where(held_hi, s.release, s.hold))
        self.holds += int(np.count_nonzero((lo & ~held_lo) | (hi & ~held_hi)))
        self.side = np.where(lo, 1, np.where(hi, -1, 0))
        return self.side

    def motor_torques(self) -> np.ndarray:
        """The held joints' torques: ``motor`` τ_M away from the stop (0 for the free ones)."""
        return self.side * (self.settings.motor * self.tau_limit)


def pinned_rows(side: np.ndarray, N: int, n_u: int) -> np.ndarray:
    """Equality rows u_j^{k+i} = 0 (i = 0..N−1) for each held arm joint j, over U = (u^k, ..., u^{k+N−1}).

    Returns shape (N · n_held, N n_u); u's entries are (v̇, ω̇, q̈_a), so arm joint j is entry 2 + j.
    """
    held = np.flatnonzero(side)
    rows = np.zeros((N * held.size, N * n_u))
    for r, (i, j) in enumerate((i, j) for j in held for i in range(N)):
        rows[r, i * n_u + 2 + j] = 1.0
    return rows
