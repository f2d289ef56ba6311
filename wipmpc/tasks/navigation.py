"""Navigation task: a ground point P displaced by d along the sagittal axis (Sect. II-C)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from wipmpc.tasks.task import (
    Task,
    register,
    world_point_heading_derivative,
    world_point_heading_position_derivative,
)

if TYPE_CHECKING:
    from wipmpc.robot.description import Robot
    from wipmpc.scenarios.schema import Table


@register("navigation")
class NavigationTask(Task):
    """h(q) = (x + d cos θ, y + d sin θ).

    Args:
        d: Displacement of P ahead of the axle centre [m]; nonzero so that J has full rank.
    """

    kind = "navigation"
    dim = 2

    def __init__(self, d: float) -> None:
        self.d = float(d)

    @classmethod
    def params_from_table(cls, table: Table) -> dict[str, Any]:
        """``d`` [m], default 0.2, nonzero."""
        from wipmpc.scenarios import checks as ck

        d = ck.bounded(table, "d", 0.2, -10.0, 10.0, "a point P 10 m off the axle is not on the robot")
        if abs(d) < 1e-3:
            raise table.error("d", "must be nonzero (J(q) loses rank at d = 0, footnote 1)")
        return {"d": d}

    @classmethod
    def from_params(cls, robot: Robot, params: dict[str, Any], where: str) -> NavigationTask:
        """P at ``params["d"]`` (default 0.2 m) ahead of the axle."""
        return cls(params.get("d", 0.2))

    def value(self, q: np.ndarray) -> np.ndarray:
        """(x_P, y_P) [m], eq. (7)."""
        return np.array([q[0] + self.d * np.cos(q[2]), q[1] + self.d * np.sin(q[2])])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) of Sect. II-C, shape (2, 3 + n_a)."""
        n_a = q.shape[0] - 4
        c, s = np.cos(q[2]), np.sin(q[2])
        J = np.zeros((2, 3 + n_a))
        J[0, 0], J[0, 1] = c, -self.d * s
        J[1, 0], J[1, 1] = s, self.d * c
        return J

    def values_and_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h and J at a stack of configurations, as array operations."""
        c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
        dc, ds = self.d * c, self.d * s
        h = np.empty((q.shape[0], 2))
        np.add(q[:, 0], dc, out=h[:, 0])
        np.add(q[:, 1], ds, out=h[:, 1])
        J = np.zeros((q.shape[0], 2, q.shape[1] - 1))
        J[:, 0, 0], J[:, 0, 1] = c, -ds  # −d sin θ
        J[:, 1, 0], J[:, 1, 1] = s, dc
        return h, J

    def heading_derivative(self, q: np.ndarray, nu: np.ndarray, J: np.ndarray) -> np.ndarray:
        """∂(J(q) ν)/∂θ in closed form: the task is the world position of a robot point."""
        return world_point_heading_derivative(J, nu)

    def heading_position_derivative(self, q: np.ndarray, h: np.ndarray) -> np.ndarray:
        """∂h/∂θ in closed form: the task is the world position of a robot point."""
        return world_point_heading_position_derivative(q, h)
