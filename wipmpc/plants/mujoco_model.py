"""The MuJoCo model of the robot, built from the same URDF the controller reads.

The wheels on a floor, locked joints frozen, the model mismatch applied; see
:mod:`wipmpc.plants.mujoco` for the physics and its choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.robot.description import Robot
from wipmpc.robot.perturbation import ModelPerturbation
from wipmpc.robot.urdf_quirks import cleaned_urdf_text

try:
    import mujoco
except ImportError as e:  # pragma: no cover - depends on the installation
    raise ImportError("the MuJoCo plant needs the 'mujoco' package: pip install 'wipmpc[mujoco]'") from e


@dataclass(frozen=True)
class MujocoSettings:
    """Physics settings of the MuJoCo plant (defaults as measured in docs/MUJOCO.md).

    Attributes:
        integrator: "RK4", "implicitfast", "implicit" or "Euler".
        contact_solref: (time constant [s], damping ratio) of the wheel-floor contact.
        contact_solimp: MuJoCo's constraint impedance (d0, d_width, width [m]).
        friction: Sliding friction coefficient of the wheel-floor contact.
        cone: "elliptic" or "pyramidal" friction cone.
        impratio: Ratio of frictional to normal constraint impedance (elliptic cones).
        noslip_iterations: Iterations of MuJoCo's post-hoc no-slip solver (0 = off).
        limit_solref: (time constant [s], damping ratio) of the arm joints' position limits, the
            mechanical stops. MuJoCo's default (0.02 s) is a soft range: an idle elbow holding 1.4 kg
            sank 0.016 rad past its stop; at 0.005 s (a stiff stop, ≥ 2 × the 1-ms step) it sinks 16
            times less.
    """

    integrator: str = "RK4"
    contact_solref: tuple[float, float] = (0.002, 1.0)
    contact_solimp: tuple[float, float, float] = (0.99, 0.999, 0.001)
    friction: float = 1.0
    cone: str = "elliptic"
    impratio: float = 1.0
    noslip_iterations: int = 0
    limit_solref: tuple[float, float] = (0.005, 1.0)


GROUND_TOUCH = 2  # contype bit of the collision geometry that must not touch the floor
_INTEGRATORS = {
    "RK4": "mjINT_RK4",
    "implicitfast": "mjINT_IMPLICITFAST",
    "implicit": "mjINT_IMPLICIT",
    "Euler": "mjINT_EULER",
}


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _quat_of_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=float), float(angle))
    return quat


def _rotate(quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(vec, dtype=float), np.asarray(quat, dtype=float))
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


class _FrameResolver:
    """Maps a hand label, URDF link name or Pinocchio frame name to (MuJoCo body, point in it)."""

    def __init__(self, robot: Robot, body_names: set[str]) -> None:
        self.robot = robot
        self.body_names = body_names

    def resolve(self, name: str, where: str = "") -> tuple[str, np.ndarray]:
        """The MuJoCo body that carries frame ``name`` and the frame origin in that body [m]."""
        import pinocchio as pin

        frame = self.robot.point_frame(name)
        if frame in self.body_names:
            return frame, np.zeros(3)
        model = self.robot.model
        if model.existFrame(frame):
            f = model.frames[model.getFrameId(frame)]
            for b in model.frames:
                if b.parentJoint == f.parentJoint and b.type == pin.FrameType.BODY and b.name in self.body_names:
                    return b.name, np.array((b.placement.inverse() * f.placement).translation)
        valid = sorted(self.robot.hands) + sorted(self.body_names - {"world"}) + [f.name for f in model.frames]
        raise UnknownNameError("frame", frame, list(dict.fromkeys(valid)), where)


def _joint_of(spec: mujoco.MjSpec, name: str) -> Any:
    for joint in spec.joints:
        if joint.name == name:
            return joint
    raise UnknownNameError("joint", name, [j.name for j in spec.joints], "MuJoCo model")


def _lock_joint(spec: mujoco.MjSpec, name: str, value: float) -> None:
    """Removes joint ``name`` and fixes its child body at the joint value (rigid, as Pinocchio)."""
    joint = _joint_of(spec, name)
    body = joint.parent
    axis = np.array(joint.axis, dtype=float)
    axis /= np.linalg.norm(axis)
    pos, quat = np.array(body.pos, dtype=float), np.array(body.quat, dtype=float)
    if joint.type == mujoco.mjtJoint.mjJNT_HINGE:
        anchor = np.array(joint.pos, dtype=float)
        turn = _quat_of_axis_angle(axis, value)
        body.pos = pos + _rotate(quat, anchor - _rotate(turn, anchor))
        body.quat = _quat_mul(quat, turn)
    elif joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        body.pos = pos + _rotate(quat, axis * value)
    elif value != 0.0:
        raise ConfigError("MuJoCo model", f"locked joint '{name}' is not 1-dof; only 1-dof joints take a value")
    spec.delete(joint)


def build_spec(
    robot: Robot,
    perturbation: ModelPerturbation | None = None,
    timestep_s: float = 0.001,
    settings: MujocoSettings | None = None,
) -> mujoco.MjSpec:
    """The MuJoCo model of ``robot``: its URDF plus free joint, floor, wheel spheres and motors.

    Args:
        robot: The controller's robot (its URDF, wheel radius, actuators, limits, locked joints).
        perturbation: How the plant differs from the model (applied before compiling).
        timestep_s: Integration step [s].
        settings: Physics settings.

    Returns:
        The edited spec; ``spec.compile()`` gives the model, ``spec.to_xml()`` an MJCF to inspect.

    Raises:
        ConfigError: The URDF cannot be imported or does not have the structure the robot needs.
    """
    settings = settings or MujocoSettings()
    pert = perturbation or ModelPerturbation()
    try:
        # as urdfdom reads it (first of repeated elements), meshes resolved through the package path
        spec = mujoco.MjSpec.from_string(cleaned_urdf_text(robot.urdf_path))
    except (ValueError, RuntimeError) as e:
        raise ConfigError(str(robot.urdf_path), f"MuJoCo cannot import the URDF ({e})") from e
    spec.compiler.fusestatic = False  # keep massless links (hands) as bodies
    spec.compiler.discardvisual = True
    spec.compiler.balanceinertia = False  # MuJoCo must see the inertias Pinocchio sees
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.modelname = robot.name

    opt = spec.option
    opt.timestep = float(timestep_s)
    opt.gravity = [0.0, 0.0, -9.81]
    if settings.integrator not in _INTEGRATORS:
        raise ConfigError("MujocoSettings", f"unknown integrator '{settings.integrator}'; valid: {list(_INTEGRATORS)}")
    opt.integrator = getattr(mujoco.mjtIntegrator, _INTEGRATORS[settings.integrator])
    cones = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
    if settings.cone not in cones:
        raise ConfigError("MujocoSettings", f"unknown cone '{settings.cone}'; valid: {list(cones)}")
    opt.cone = cones[settings.cone]
    opt.impratio = float(settings.impratio)
    opt.noslip_iterations = int(settings.noslip_iterations)

    roots: list[Any] = list(spec.worldbody.bodies)
    if len(roots) != 1:
        raise ConfigError(str(robot.urdf_path), f"expected one root link, MuJoCo found {[b.name for b in roots]}")
    root = roots[0]
    root.add_freejoint(name="wip_root")
    spec.worldbody.add_site(name="wip_world")  # reference frame of the external-force actuators

    for name, value in robot.locked.items():
        _lock_joint(spec, name, value)

    # Contacts: the wheel spheres against the floor; any other collision geometry touching the floor
    # (contype 2) ends the run as a fall (MujocoPlant.touched_ground); the wheels' own geometry none.
    wheel_bodies = {_joint_of(spec, name).parent.name for name in robot.actuator_names[:2]}
    for geom in spec.geoms:
        on_wheel = geom.parent.name in wheel_bodies
        geom.contype = 0 if on_wheel else GROUND_TOUCH
        geom.conaffinity = 0
        geom.group = 1
    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05])
    wheel_radius = robot.R * pert.wheel_radius_scale
    contact: dict[str, Any] = {
        "contype": 0,
        "conaffinity": 1 | GROUND_TOUCH,
        "condim": 3,
        "friction": [settings.friction, 0.0, 0.0],
        "solref": list(settings.contact_solref),
        "solimp": [*settings.contact_solimp, 0.5, 2.0],
    }
    for key, value in contact.items():
        setattr(floor, key, value)
    for side, joint_name in zip(("right", "left"), robot.actuator_names[:2]):
        joint = _joint_of(spec, joint_name)
        sphere = joint.parent.add_geom(
            name=f"wip_{side}_wheel_contact",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[wheel_radius, 0.0, 0.0],
            pos=list(joint.pos),
        )
        for key, value in {**contact, "contype": 1, "conaffinity": 0}.items():
            setattr(sphere, key, value)

    # Motors in τ order; the wheel gear carries the sign of the joint axis along body y (B_pin).
    for joint_name in robot.actuated_names:  # the arm joints' limits: stiff mechanical stops
        _joint_of(spec, joint_name).solref_limit = list(settings.limit_solref)
    for k, joint_name in enumerate(robot.actuator_names):
        iv = robot.model.joints[robot.model.getJointId(joint_name)].idx_v
        gear = float(robot.B_pin[iv, k])
        limit = float(robot.tau_limit[k])
        joint = _joint_of(spec, joint_name)
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-limit, limit]
        act = spec.add_actuator(name=f"motor_{joint_name}", target=joint_name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [gear, 0.0, 0.0, 0.0, 0.0, 0.0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-limit, limit]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]

    _apply_perturbation(spec, robot, root, pert)
    return spec


def _apply_perturbation(spec: mujoco.MjSpec, robot: Robot, root: Any, pert: ModelPerturbation) -> None:
    """Mass and inertia scales, body CoM offset, joint friction and hand payload (wheel radius: above).

    Joint friction: the URDF's (MuJoCo's importer reads ``<dynamics damping friction>`` as
    ``damping`` and ``frictionloss``) × ``friction_scale``, plus the extra wheel and arm values.
    """
    if pert.is_identity:
        return
    for body in spec.bodies:
        if body.name == "world":
            continue
        body.mass = body.mass * pert.mass_scale
        body.inertia = np.array(body.inertia) * pert.inertia_scale
        if not np.all(np.isnan(body.fullinertia)):
            body.fullinertia = np.array(body.fullinertia) * pert.inertia_scale
    root.ipos = np.array(root.ipos) + np.asarray(pert.com_offset, dtype=float)
    if pert.friction_scale != 1.0:  # the URDF's <dynamics damping friction>, read by MuJoCo's importer
        for joint in spec.joints:
            joint.damping = np.asarray(joint.damping) * pert.friction_scale
            joint.frictionloss = float(joint.frictionloss) * pert.friction_scale
    for name, (damping, friction) in pert.extra_joint_friction(robot.actuator_names).items():
        # the plant's extra friction, on top of the URDF's: the same joint velocity as the reduced plant's
        joint = _joint_of(spec, name)
        coefficients = np.array(joint.damping, dtype=float)  # MuJoCo ≥ 3.3: the polynomial b₁ q̇ + b₂ q̇² + b₃ q̇³
        coefficients[0] += damping  # viscous: the linear term only
        joint.damping = coefficients
        joint.frictionloss = float(joint.frictionloss) + friction
    if pert.payload_mass > 0.0:
        resolver = _FrameResolver(robot, {b.name for b in spec.bodies})
        body_name, point = resolver.resolve(pert.payload_frame, "ModelPerturbation.payload_frame")
        parent = next(b for b in spec.bodies if b.name == body_name)
        payload = parent.add_body(name="wip_payload", pos=list(point))
        payload.mass = float(pert.payload_mass)
        payload.inertia = [1e-9, 1e-9, 1e-9]  # a point mass, up to a negligible inertia
        payload.ipos = [0.0, 0.0, 0.0]
        payload.explicitinertial = True
