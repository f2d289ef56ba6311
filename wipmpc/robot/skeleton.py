"""Named points of the robot for drawing it as a stick figure."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wipmpc.robot.description import Robot


class Skeleton:
    """Computes world positions of the axle, wheels, body, arm joints and hands.

    Attributes:
        names: Point names.
        edges: Pairs of point indices drawn as links.
        wheel_indices: Indices of the right and left wheel centres.
    """

    def __init__(self, robot: Robot) -> None:
        model = robot.model
        self.robot = robot
        self.data = model.createData()
        pitch_joint = 2
        self._joint_ids = [int(model.getJointId(n)) for n in robot.actuated_names]
        hand_frames = [(label, int(model.getFrameId(f))) for label, f in robot.hands.items()]
        # body height: highest point attached to the body (joint origins and frames)
        heights = [
            model.jointPlacements[j].translation[2] for j in range(3, model.njoints) if model.parents[j] == pitch_joint
        ]
        heights += [f.placement.translation[2] for f in model.frames if f.parentJoint == pitch_joint]
        top = max(heights + [2.0 * robot.R]) + 0.1
        chest_h = [model.jointPlacements[j].translation[2] for j in self._joint_ids if model.parents[j] == pitch_joint]
        chest = float(np.mean(chest_h)) if chest_h else 0.6 * top
        self._body_points = {"body_top": np.array([0.0, 0.0, top]), "chest": np.array([0.0, 0.0, chest])}
        self.names = ["axle", "wheel_right", "wheel_left", "body_top", "chest"]
        self.names += list(robot.actuated_names) + [f"hand_{label}" for label, _ in hand_frames]
        self._hand_frames = hand_frames
        idx = {n: i for i, n in enumerate(self.names)}
        edges = [(0, 1), (0, 2), (0, 4), (4, 3)]
        joint_point = {j: idx[n] for j, n in zip(self._joint_ids, robot.actuated_names)}
        for j in self._joint_ids:
            parent = model.parents[j]
            while parent not in joint_point and parent != pitch_joint and parent > 0:
                parent = model.parents[parent]
            edges.append((joint_point.get(parent, idx["chest"]), joint_point[j]))
        for label, fid in hand_frames:
            parent = model.frames[fid].parentJoint
            edges.append((joint_point.get(parent, idx["chest"]), idx[f"hand_{label}"]))
        self.edges = edges
        self.wheel_indices = (1, 2)

    def points(self, q: np.ndarray) -> np.ndarray:
        """World positions, shape (P, 3), at configuration q."""
        robot, model, data = self.robot, self.robot.model, self.data
        pin.forwardKinematics(model, data, robot.pin_configuration(q))
        pin.updateFramePlacements(model, data)
        body = data.oMi[2]
        pts = [
            body.translation,
            data.oMi[robot.wheel_joint_ids[0]].translation,
            data.oMi[robot.wheel_joint_ids[1]].translation,
        ]
        pts += [body.act(self._body_points["body_top"]), body.act(self._body_points["chest"])]
        pts += [data.oMi[j].translation for j in self._joint_ids]
        pts += [data.oMf[fid].translation for _, fid in self._hand_frames]
        return np.array(pts)
