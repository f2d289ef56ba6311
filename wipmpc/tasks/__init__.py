"""Task functions r = h(q) with Jacobians J(q) = ∂h/∂q G(q), eq. (7)."""

from wipmpc.tasks.hand_position import HandPositionTask
from wipmpc.tasks.navigation import NavigationTask
from wipmpc.tasks.task import Task

__all__ = ["HandPositionTask", "NavigationTask", "Task"]
