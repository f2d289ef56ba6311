"""Drive the IS-MPC controller from your own loop, with no simulator: ``controller.step(t, state)``.

Here the "robot" is the reduced-model plant; on hardware, replace ``plant.step`` by sending the
torques to the motors and reading back the state estimate. ``controller.prepare()`` between two
steps is optional: the same torques (to rounding), and the next ``step`` returns sooner. The loop
runs with the linear-algebra library on one thread (its small matrices make OpenBLAS's workers spin:
under load a step's median went from 1.2 ms to 10 ms with the default threads).

The controller of a scenario file, as ``wipmpc run`` simulates it:
``problem = build_problem(load_scenario("navigation-sine"))`` and
``ISMPC(problem.robot, problem.task, problem.reference, problem.config)``.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.ismpc.config import ISMPCConfig
from wipmpc.ismpc.controller import ISMPC
from wipmpc.plants.reduced import ReducedModelPlant
from wipmpc.references import Sine
from wipmpc.robot.description import load_robot
from wipmpc.tasks import NavigationTask


def main() -> None:
    robot = load_robot("alter_ego")  # or load_robot("path/to/your_robot_map.toml")
    task = NavigationTask(d=0.2)
    reference = Sine(speed=0.3, amplitude=0.2, wavelength=1.0, start=(0.1, 0.0))
    config = ISMPCConfig.make(
        task_dim=task.dim, n_a=robot.n_a, horizon=25, dt=0.02, W_r=50.0, W_u=[0.05, 0.05, 1, 1, 1, 1]
    )
    controller = ISMPC(robot, task, reference, config)  # estimates model errors (config.estimator=None: off)

    plant = ReducedModelPlant(robot)
    q0 = np.zeros(robot.nq)
    q0[3] = controller.pitch.equilibrium_pitch(q0)  # start balanced at φ*
    plant.reset(RobotState(q=q0, nu=np.zeros(robot.nv)))
    state = plant.state
    with threadpool_limits(limits=1):  # one BLAS thread for the loop
        for k in range(250):  # 5 s at 50 Hz
            t = k * config.dt
            tau = controller.step(t, state)  # [N·m]: right wheel, left wheel, then q_a
            state = plant.step(tau, config.dt)  # on hardware: send tau, then wait for the next state ...
            controller.prepare(t + config.dt)  # ... and meanwhile do the next step's measurement-free part
    error = np.linalg.norm(task.value(state.q) - reference.evaluate(np.array([5.0]))[0][0])
    print(f"after 5 s: pitch {state.q[3]:+.3f} rad, tracking error {1e3 * error:.1f} mm")


if __name__ == "__main__":
    main()
