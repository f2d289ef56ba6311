"""Hand-position task: the world position of any named frame (loco-manipulation, Sect. II-C)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from wipmpc.dynamics.feedback_linearization import pin_configurations
from wipmpc.robot.description import Robot
from wipmpc.tasks.task import (
    Task,
    register,
    world_point_heading_derivative,
    world_point_heading_position_derivative,
)

if TYPE_CHECKING:
    from wipmpc.scenarios.schema import Table


@register("hand_position")
class HandPositionTask(Task):
    """h(q) = world position of a frame; J(q) = J_frame(q_pin) G_pin.

    Args:
        robot: The robot model.
        frame: A hand label of the joint map ("right") or any frame name of the URDF.
        where: Context for the error message if the frame does not exist.
    """

    kind = "hand_position"
    dim = 3

    def __init__(self, robot: Robot, frame: str, where: str = "") -> None:
        self.robot = robot
        self.frame = robot.hand_frame(frame, where)
        self.frame_id = robot.frame_id(self.frame)
        self.data = robot.model.createData()

    @classmethod
    def params_from_table(cls, table: Table) -> dict[str, Any]:
        """``frame``: a hand label or URDF frame, default "right" (checked against the robot later)."""
        return {"frame": table.string("frame", "right")}

    @classmethod
    def from_params(cls, robot: Robot, params: dict[str, Any], where: str) -> HandPositionTask:
        """The task on ``params["frame"]`` (default "right"); an unknown frame is a ConfigError at ``where``."""
        return cls(robot, params.get("frame", "right"), f"{where} frame")

    def value(self, q: np.ndarray) -> np.ndarray:
        """Frame position in the world [m]."""
        q_pin = self.robot.pin_configuration(q)
        pin.forwardKinematics(self.robot.model, self.data, q_pin)
        return pin.updateFramePlacement(self.robot.model, self.data, self.frame_id).translation.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂h/∂q G(q) as the frame's linear Jacobian (world-aligned) times G_pin, shape (3, 3 + n_a)."""
        return self.value_and_jacobian(q)[1]

    def value_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h(q), J(q)) from one kinematics pass."""
        model, data = self.robot.model, self.data
        q_pin = self.robot.pin_configuration(q)
        J6 = pin.computeFrameJacobian(model, data, q_pin, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        position = data.oMf[self.frame_id].translation.copy()
        return position, J6[:3] @ self.robot.G_pin

    def values_and_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h and J at a stack of configurations: one kinematics pass each, the products batched."""
        model, data, fid = self.robot.model, self.data, self.frame_id
        q_pin = pin_configurations(self.robot, q)
        K = q.shape[0]
        h = np.empty((K, 3))
        J6 = np.empty((K, 6, model.nv))
        jacobian, placement, world = pin.computeFrameJacobian, pin.updateFramePlacement, pin.LOCAL_WORLD_ALIGNED
        for k, q_k in enumerate(q_pin):
            J6[k] = jacobian(model, data, q_k, fid, world)
            h[k] = placement(model, data, fid).translation  # oMf again: the same numbers, faster than data.oMf[fid]
        return h, J6[:, :3] @ self.robot.G_pin

    def values(self, q: np.ndarray) -> np.ndarray:
        """h at a stack of configurations: the frame placements only (the same numbers as with J)."""
        model, data, fid = self.robot.model, self.data, self.frame_id
        h = np.empty((q.shape[0], 3))
        kinematics, placement = pin.forwardKinematics, pin.updateFramePlacement
        for k, q_k in enumerate(pin_configurations(self.robot, q)):
            kinematics(model, data, q_k)
            h[k] = placement(model, data, fid).translation
        return h

    def heading_derivative(self, q: np.ndarray, nu: np.ndarray, J: np.ndarray) -> np.ndarray:
        """∂(J(q) ν)/∂θ in closed form: the task is the world position of a robot point."""
        return world_point_heading_derivative(J, nu)

    def heading_position_derivative(self, q: np.ndarray, h: np.ndarray) -> np.ndarray:
        """∂h/∂θ in closed form: the task is the world position of a robot point."""
        return world_point_heading_position_derivative(q, h)
