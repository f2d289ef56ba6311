"""The next step's work that waits for no measurement (the real-time iteration's preparation phase).

Eq. (8) makes the auxiliary trajectory of step k + 1 from the current state x^{k+1} and the
prediction of step k shifted by one: samples 1..N do not depend on the measurement. So neither do
Pinocchio's passes of eq. (9) at samples 1..N − 1 (sample 0 is x^{k+1}, sample N the pitch
equilibrium φ* of eq. (10), which the disturbance estimate moves), the task's h and J there, nor the
reference at the next step's stage times. :meth:`~wipmpc.ismpc.controller.ISMPC.prepare` computes
them after the torque of step k has been sent, as acados' real-time iteration does, and step k + 1
only adds the measured sample, the estimate's update and the QP (the feedback phase).

The estimate ŵ (and the joint friction's) is updated from x^{k+1}, after the preparation: it enters
the linearization only through v̇_φ, and the prepared ∂rnea/∂q is moved to the new v̇_φ exactly
(:class:`~wipmpc.dynamics.feedback_linearization.RigidBodySamples`). The step is therefore the same
function of its inputs with or without the preparation, to rounding (a test runs both closed
loops). The inertial adaptation writes its θ̂ into the model between steps, before the
preparation; a model rewritten after it voids the preparation, and so does anything that replaces
the previous plan (``reset``, ``restore``, a non-finite prediction).

The paper names Real Time Iteration among its future work (Sect. VI); this is its preparation /
feedback split applied to the paper's one QP per step, not an SQP iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wipmpc.dynamics.feedback_linearization import RigidBodySamples
from wipmpc.ismpc.prediction import Trajectory


@dataclass(frozen=True)
class Preparation:
    """What :meth:`ISMPC.prepare` computed for the step at ``t`` from the plan ``previous``.

    Attributes:
        previous: The prediction it was made from (the next step's eq. (8) shifts it).
        reference, task: The controller's reference and task it was made with (one replaced
            since voids it: its r_d, h and J are theirs).
        t: The step time it is for [s] (the reference is evaluated at its stage times).
        model_version: The linearization model's :attr:`~PitchDynamics.model_version` then.
        samples: Pinocchio's passes at the linearization samples 0..N, made at 1..N − 1 (with the
            sensitivity that moves them to the next estimate); 0 (x^{k+1}) and N (φ*) pending.
        h, J: The task's value and Jacobian at the auxiliary samples 1..N.
        r_d, r_d_dot: The reference at the next step's stage times (from stage 0 with the reference
            feed-forward, else from stage 1).
        J_theta: The heading Jacobians of the cost at samples 1..N, or None.
        milliseconds: The wall time the preparation took [ms].
    """

    previous: Trajectory
    reference: object
    task: object
    t: float
    model_version: int
    samples: RigidBodySamples
    h: np.ndarray
    J: np.ndarray
    r_d: np.ndarray
    r_d_dot: np.ndarray
    J_theta: np.ndarray | None
    milliseconds: float

    def serves(self, previous: Trajectory | None, model_version: int, estimate_version: int) -> bool:
        """Whether the step about to run linearizes along what this was made from, with its model.

        Samples made without the sensitivity (no estimator) serve only the estimate they were made at.
        """
        movable = self.samples.dq_dvphi is not None or self.samples.estimate_version == estimate_version
        return previous is self.previous and model_version == self.model_version and movable
