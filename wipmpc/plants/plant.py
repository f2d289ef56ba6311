"""The plant contract: reset / step / state, like upkie's simulation backends."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.registry import Registry

if TYPE_CHECKING:
    from wipmpc.problem import Problem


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
        """Applies a force [N] in world axes at the origin of ``frame``, held until set again.

        ``frame`` is a frame or body name of the URDF, or a hand label; the force acts over the
        following steps until set again (zero removes it).
        """

    def close(self) -> None:
        """Frees resources."""


PlantFactory = Callable[["Problem"], Plant]
"""Builds the plant of a problem: the robot (with the scenario's model mismatch and payload) in it."""

PLANTS: Registry[PlantFactory] = Registry("plant")
"""Plant factories by the name used in scenario files (``[simulation] plant``) and ``--plant``.

A new plant is one file with ``@wipmpc.plants.register("name")`` on its factory; a plant with an
optional dependency imports it inside the factory, so that the name is listed without it.
"""

register = PLANTS.register
