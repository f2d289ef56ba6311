"""Plants: what the controller's torques act on (the robot's own model, later MuJoCo)."""

from wipmpc.plants.plant import Plant
from wipmpc.plants.reduced import ReducedModelPlant

__all__ = ["Plant", "ReducedModelPlant"]
