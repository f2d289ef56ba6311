"""A new task type in one file: the midpoint between the two hands (carrying a box), registered, then run.

The class registers itself with ``@wipmpc.tasks.register("hands_midpoint")``; from then on a
scenario file may say ``[task] type = "hands_midpoint"``, its own keys (here ``frames``) are read and
checked by :meth:`HandsMidpointTask.params_from_table`, and ``wipmpc list`` shows it.

The task of eq. (7) is h(q) = ½ (p_right(q) + p_left(q)), the world position of the point between
the hands, with J(q) = ½ (J_right(q) + J_left(q)) G_pin. The scenario carries the "box" forward at
0.2 m/s from where it is held at the start, bobbing it up and down by ±4 cm.

Run: ``python examples/custom_task.py [--duration S]`` (or set WIPMPC_EXAMPLE_DURATION).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

import wipmpc
import wipmpc.tasks
from wipmpc.problem import build_problem
from wipmpc.robot.description import Robot
from wipmpc.scenarios.schema import ReferenceSpec, Table, scenario_from_dict
from wipmpc.tasks import Task


@wipmpc.tasks.register("hands_midpoint")
class HandsMidpointTask(Task):
    """h(q) = midpoint of two frames in the world [m]; J(q) = mean of their linear Jacobians times G_pin.

    Args:
        robot: The robot model.
        frames: Two hand labels of the joint map or frame names of the URDF.
        where: Context for the error message if a frame does not exist.
    """

    dim = 3

    def __init__(self, robot: Robot, frames: tuple[str, str] = ("right", "left"), where: str = "") -> None:
        self.robot = robot
        self.frame_ids = [robot.frame_id(robot.hand_frame(f, where)) for f in frames]
        self.data = robot.model.createData()

    @classmethod
    def params_from_table(cls, table: Table) -> dict[str, Any]:
        """``frames``: two distinct hand labels or URDF frames, default ["right", "left"]."""
        frames = table.get("frames", ["right", "left"])
        if not (isinstance(frames, list) and len(frames) == 2 and all(isinstance(f, str) for f in frames)):
            raise table.error("frames", f"needs 2 frame names, got {frames!r}")
        if frames[0] == frames[1]:
            raise table.error("frames", f"needs 2 different frames, got {frames!r}")
        return {"frames": tuple(frames)}

    @classmethod
    def from_params(cls, robot: Robot, params: dict[str, Any], where: str) -> HandsMidpointTask:
        """The task on ``params["frames"]``; an unknown frame is a ConfigError located at ``where``."""
        return cls(robot, params.get("frames", ("right", "left")), f"{where} frames")

    def value(self, q: np.ndarray) -> np.ndarray:
        """The midpoint [m], shape (3,)."""
        return self.value_and_jacobian(q)[0]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q), shape (3, 3 + n_a)."""
        return self.value_and_jacobian(q)[1]

    def value_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h(q), J(q)) from one kinematics pass."""
        model, data = self.robot.model, self.data
        q_pin = self.robot.pin_configuration(q)
        pin.computeJointJacobians(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        h = np.zeros(3)
        J6 = np.zeros((6, model.nv))
        for fid in self.frame_ids:
            h += 0.5 * data.oMf[fid].translation
            J6 += 0.5 * pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        return h, J6[:3] @ self.robot.G_pin


SCENARIO = """
name = "carry-box"
description = "The point between the hands moves forward at 0.2 m/s from where it starts, bobbing by ±4 cm"

[robot]
description = "alter_ego"

[task]
type = "hands_midpoint"
frames = ["right", "left"]

[reference]              # start: replaced by the midpoint at the initial state (see main)
type = "line"
start = [0.0, 0.0, 0.0]
velocity = [0.2, 0.0, 0.0]
amplitude = [0.0, 0.0, 0.04]
period = 3.0

[mpc]
horizon = 25
dt = 0.02

[weights]
W_r = 50.0
W_u = [0.1, 0.025, 0.05, 0.01, 0.05, 0.01]
W_p = 0.01                              # a weak pull towards the holding posture ...
q_a_preferred = [0.5, 0.8, 0.5, 0.8]    # ... the initial one (the default 0 would let the box down)

[simulation]
duration = 10.0
transient = 3.0      # [s] the line starts at 0.2 m/s with the robot at rest: the base catches up first

[initial_state]
q_a = [0.5, 0.8, 0.5, 0.8]   # arms bent forward, holding the box at about 0.6 m
"""


def main(duration_s: float | None = None) -> dict[str, Any]:
    """Runs the carry-box scenario (for ``duration_s`` if given) and returns its summary."""
    scenario = scenario_from_dict(tomllib.loads(SCENARIO), Path(__file__).with_name("carry-box.toml"))
    if duration_s is not None:
        transient = min(scenario.simulation.transient, 0.5 * duration_s)
        scenario = scenario.with_overrides(simulation={"duration": duration_s, "transient": transient})
    # the line starts at the midpoint of the initial state
    problem = build_problem(scenario)
    start = tuple(float(v) for v in problem.task.value(problem.initial_state.q))
    params = {**scenario.reference.params, "start": start}
    scenario = dataclasses.replace(scenario, reference=ReferenceSpec(type="line", params=params))
    summary = wipmpc.run_scenario(scenario).summary.to_dict()
    rms = summary["tracking_error_m"]["rms_after_transient"]
    print(
        f"{scenario.name}: {summary['status']} after {summary['sim_time_s']:.1f} s, "
        f"RMS tracking error {1e3 * rms:.1f} mm (after {scenario.simulation.transient:.1f} s)"
    )
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=os.environ.get("WIPMPC_EXAMPLE_DURATION"))
    args = parser.parse_args()
    main(None if args.duration is None else float(args.duration))
