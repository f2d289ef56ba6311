"""Task functions r = h(q) with Jacobians J(q) = ∂h/∂q G(q), eq. (7), by type name as used in scenario files.

A new type registers itself with ``@wipmpc.tasks.register("name")`` (see :class:`Task` and
``examples/custom_task.py``).
"""

from wipmpc.tasks.hand_position import HandPositionTask
from wipmpc.tasks.navigation import NavigationTask
from wipmpc.tasks.task import TASKS, Task, register

__all__ = ["TASKS", "HandPositionTask", "NavigationTask", "Task", "register"]
