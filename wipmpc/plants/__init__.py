"""Plants: what the controller's torques act on (the robot's own model, MuJoCo), by registered name."""

from __future__ import annotations

from typing import TYPE_CHECKING

from wipmpc.plants.plant import PLANTS, Plant, PlantFactory, register
from wipmpc.plants.reduced import ReducedModelPlant

if TYPE_CHECKING:
    from wipmpc.problem import Problem


@register("mujoco")
def mujoco_plant(problem: Problem) -> Plant:
    """The MuJoCo plant of a problem (needs the optional ``mujoco`` package, imported here).

    MuJoCo applies the scenario's model mismatch and payload itself.
    """
    from wipmpc.plants.mujoco import MujocoPlant

    perturbation = problem.scenario.disturbances.perturbation
    if perturbation.is_identity:
        return MujocoPlant(problem.robot, problem.scenario)
    from wipmpc.robot.perturb import check_perturbation

    check_perturbation(perturbation, f"{problem.scenario.source}: [disturbances]")
    return MujocoPlant(problem.robot, problem.scenario, perturbation=perturbation)


__all__ = ["PLANTS", "Plant", "PlantFactory", "ReducedModelPlant", "register"]
