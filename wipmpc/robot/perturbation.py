"""How a plant's robot differs from the controller's model: mismatch and payload (data only).

Both plants read the same description: the reduced-model plant applies it to a copy of the
Pinocchio model, the MuJoCo plant to its MjSpec.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The joint-friction fields of :class:`ModelPerturbation`, in the order of --joint-friction and --urdf-friction.
JOINT_FRICTION_KEYS = ("wheel_damping", "wheel_friction", "arm_damping", "arm_friction")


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
        wheel_damping: Viscous damping b the plant adds on each wheel joint, on top of the URDF's
            (unknown to the controller) [N·m·s/rad].
        wheel_friction: Coulomb friction τ_c the plant adds on each wheel joint [N·m].
        arm_damping: Viscous damping the plant adds on each joint of q_a [N·m·s/rad].
        arm_friction: Coulomb friction the plant adds on each joint of q_a [N·m].
    """

    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wheel_radius_scale: float = 1.0
    payload_mass: float = 0.0
    payload_frame: str = "right"
    friction_scale: float = 1.0
    wheel_damping: float = 0.0
    wheel_friction: float = 0.0
    arm_damping: float = 0.0
    arm_friction: float = 0.0

    @property
    def is_identity(self) -> bool:
        """True when the plant is exactly the model."""
        return self == ModelPerturbation()

    def extra_joint_friction(self, actuator_joints: tuple[str, ...]) -> dict[str, tuple[float, float]]:
        """{joint: (damping, friction)} the plant adds to the URDF's (wheels first, then q_a).

        Args:
            actuator_joints: The robot's actuated joints in τ order: the right and left wheels,
                then the joints of q_a (``Robot.actuator_names``).

        Returns:
            Only the joints that get something (empty without extra friction).
        """
        wheel = (self.wheel_damping, self.wheel_friction)
        arm = (self.arm_damping, self.arm_friction)
        out = {name: wheel if k < 2 else arm for k, name in enumerate(actuator_joints)}
        return {name: value for name, value in out.items() if any(value)}
