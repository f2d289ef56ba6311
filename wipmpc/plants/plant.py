"""The plant contract: reset / step / state, like upkie's simulation backends."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from wipmpc.dynamics.reduced_model import RobotState


class Plant(Protocol):
    """Something that integrates the robot under held torques.

    ``step`` applies τ (saturated at the limits by the plant) for ``duration_s`` and returns the
    state at the end, in the controller's reduced coordinates.
    """

    name: str

    def reset(self, state: RobotState) -> None:
        """Places the robot in ``state``."""

    def step(self, tau: np.ndarray, duration_s: float) -> RobotState:
        """Applies ``tau`` [N·m] for ``duration_s`` [s]; returns the new state."""

    @property
    def state(self) -> RobotState:
        """The current state."""

    def set_external_force(self, frame: str, force_world: np.ndarray) -> None:
        """Applies a force [N] in world axes at the origin of ``frame`` (a frame or body name of the
        URDF, or a hand label), held over the following steps until set again (zero removes it)."""

    def close(self) -> None:
        """Frees resources."""
