"""How a plant's robot differs from the controller's model: mismatch and payload (data only).

Both plants read the same description: the reduced-model plant applies it to a copy of the
Pinocchio model, the MuJoCo plant to its MjSpec.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModelPerturbation:
    """Differences between the real robot (plant) and the controller's model.

    Attributes:
        mass_scale: Factor on every link mass (1 = as modelled).
        inertia_scale: Factor on every link rotational inertia.
        com_offset: Shift of the body (root link) centre of mass, body frame (x, y, z) [m].
        wheel_radius_scale: Factor on the wheel radius of the plant.
        payload_mass: Extra point mass held in a hand, unknown to the controller [kg].
        payload_frame: Frame (hand label or frame name) where the payload sits.
        friction_scale: Factor on the URDF's joint damping and friction that the plant applies.
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wheel_radius_scale: float = 1.0
    payload_mass: float = 0.0
    payload_frame: str = "right"
    friction_scale: float = 1.0

    @property
    def is_identity(self) -> bool:
        """True when the plant is exactly the model."""
        return self == ModelPerturbation()
