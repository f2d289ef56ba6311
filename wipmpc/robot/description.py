"""Robot description: a standard URDF plus a small joint map, loaded into a Pinocchio model.

The URDF's root link is the body (the part that pitches). The planar base motion (x, y, θ) and the
pitch φ are not in such a file: the loader adds them as two root joints, a planar joint and a
revolute joint about the wheel axis placed on the axle, R above the ground.
Every joint the map does not name is locked (Pinocchio's reduced model).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.robot.joint_dynamics import JointFriction, joint_friction
from wipmpc.robot.joint_map import (  # noqa: F401  (re-exported: the loader's API)
    DATA_DIR,
    JointMap,
    builtin_robots,
    load_joint_map,
    resolve_robot_file,
)
from wipmpc.robot.urdf_quirks import (
    UrdfInfo,
    check_finite_model,
    check_urdf_inertias,
    child_link_of,
    parse_quietly,
    warn_quirks,
    wheel_radius_from_urdf,
)

BODY_LABEL = "body"  # names the URDF's root link wherever a frame is asked for (a push's point)


@dataclass(frozen=True)
class Robot:
    """A WIP robot as the controller sees it: a Pinocchio model and the reduced coordinates.

    Reduced coordinates (the paper's notation): q = (x, y, θ, φ, q_a), ν = (v, ω, v_φ, v_a),
    τ = (τ_right wheel, τ_left wheel, τ_a).

    Attributes:
        model: Pinocchio model with the root joints (planar, pitch) and locked joints removed.
        name: Robot name from the URDF.
        R: Wheel radius [m].
        a: Half distance between the wheels [m].
        n_a: Number of actuated body joints.
        actuated_names: Names of q_a in order.
        actuator_names: Names of the 2 + n_a actuators in τ order.
        tau_limit: Symmetric torque limits τ_M [N·m], shape (2 + n_a,).
        q_a_lower, q_a_upper: Position limits of q_a from the URDF [rad].
        v_a_limit: Velocity limits of q_a from the URDF [rad/s].
        wheel_velocity_limit: Velocity limit of the wheel joints [rad/s].
        G_pin: Constant map from ν to Pinocchio's velocity (rolling without slipping built in).
        B_pin: Selection of the actuated Pinocchio velocity coordinates, shape (nv_pin, 2 + n_a).
        hands: Hand frame names by label.
        idx_q_a, idx_v_a: Pinocchio configuration and velocity indices of q_a.
        wheel_joint_ids: Pinocchio joint ids of the right and left wheels.
        pitch_v_index: Pinocchio velocity index of the pitch joint.
        q_pin_reference: Pinocchio configuration with the wheels and locked joints at their values.
        source: The joint-map file.
        urdf_path: The URDF file the model was built from.
        locked: Every locked joint of the URDF with its value [rad or m].
        body_link: The URDF's root link (the body that pitches): what the label ``"body"`` names
            (:meth:`point_frame`), e.g. a push's default point.
        friction: Damping and Coulomb friction of the wheels and q_a from the URDF
            (:mod:`wipmpc.robot.joint_dynamics`), or None for none.
    """

    model: Any  # pinocchio.Model (pinocchio has no type information)
    name: str
    R: float
    a: float
    n_a: int
    actuated_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    tau_limit: np.ndarray
    q_a_lower: np.ndarray
    q_a_upper: np.ndarray
    v_a_limit: np.ndarray
    wheel_velocity_limit: float
    G_pin: np.ndarray
    B_pin: np.ndarray
    hands: dict[str, str]
    idx_q_a: np.ndarray
    idx_v_a: np.ndarray
    wheel_joint_ids: tuple[int, int]
    pitch_v_index: int
    q_pin_reference: np.ndarray
    source: str
    urdf_path: Path
    locked: dict[str, float]
    friction: JointFriction | None = None
    body_link: str = ""

    @property
    def nq(self) -> int:
        """Size of q = (x, y, θ, φ, q_a)."""
        return 4 + self.n_a

    @property
    def nv(self) -> int:
        """Size of ν = (v, ω, v_φ, v_a)."""
        return 3 + self.n_a

    @property
    def n_u(self) -> int:
        """Size of the transformed input u = (v̇, ω̇, v̇_a) and of τ."""
        return 2 + self.n_a

    @property
    def idx_v_actuators(self) -> np.ndarray:
        """The Pinocchio velocity index of each actuated joint, in τ order (the wheels, then q_a)."""
        return np.array([int(np.flatnonzero(self.B_pin[:, k])[0]) for k in range(self.n_u)])

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def pin_configuration(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio configuration of reduced coordinates q (wheel angles are irrelevant: axisymmetric).

        ``out``: a buffer made from :attr:`q_pin_reference` to write into (its other entries are
        kept), instead of a new copy of it.
        """
        q_pin = self.q_pin_reference.copy() if out is None else out
        q_pin[0] = q[0]
        q_pin[1] = q[1]
        q_pin[2] = np.cos(q[2])
        q_pin[3] = np.sin(q[2])
        q_pin[4] = q[3]
        q_pin[self.idx_q_a] = q[4:]
        return q_pin

    def pin_velocity(self, nu: np.ndarray) -> np.ndarray:
        """Pinocchio velocity of reduced velocities ν."""
        return self.G_pin @ nu

    def frame_id(self, name: str, where: str = "") -> int:
        """Pinocchio frame id of a frame name, with the valid names listed when absent."""
        if not self.model.existFrame(name):
            raise UnknownNameError("frame", name, [f.name for f in self.model.frames], where)
        fid = int(self.model.getFrameId(name))
        if self.model.frames[fid].parentJoint == 0:  # the world's, not the robot's: nothing moves it
            raise ConfigError(where, f"frame '{name}' is fixed to the world, not to the robot; name one of its links")
        return fid

    def point_frame(self, name: str) -> str:
        """A frame name for ``name``: a hand label's frame, the root link for ``"body"``, else ``name`` itself."""
        if name == BODY_LABEL and self.body_link and not self.model.existFrame(BODY_LABEL):
            return self.body_link
        return self.hands.get(name, name)

    def hand_frame(self, label_or_frame: str, where: str = "") -> str:
        """A hand label of the map ("right") or a frame name, resolved to a frame name."""
        frame = self.hands.get(label_or_frame, label_or_frame)
        if not self.model.existFrame(frame):  # the map's hand labels first, then the URDF's frames
            raise UnknownNameError("frame", frame, [*self.hands, *(f.name for f in self.model.frames)], where)
        self.frame_id(frame, where)
        return frame


def load_robot(map_file: str | Path, relative_to: Path | None = None, where: str = "") -> Robot:
    """Loads a robot from a built-in name or a joint-map file (``where``: who named it, for messages).

    Raises:
        ConfigError: The map or the URDF is malformed, or names a joint/frame that is absent.
        UnknownNameError: The robot name is not built in and no such file exists.
    """
    path = resolve_robot_file(str(map_file), relative_to, where)
    return build_robot(load_joint_map(path))


def build_robot(jm: JointMap) -> Robot:
    """Builds the reduced WIP model of a URDF and its joint map."""
    import pinocchio as pin

    where = jm.source
    if not jm.urdf_path.is_file():
        raise ConfigError(where, f"URDF file not found: {jm.urdf_path}")
    check_urdf_inertias(jm.urdf_path)
    info = UrdfInfo(jm.urdf_path)
    fixed = parse_quietly(jm.urdf_path)
    joint_names = list(fixed.names)[1:]

    def joint_id(name: str, section: str) -> int:
        if name not in joint_names:
            raise info.unknown_joint(name, joint_names, f"{where}: {section}")
        return int(fixed.getJointId(name))

    for section, names in (
        ("[locked]", jm.locked),
        ("actuated", jm.actuated),
        ("[wheels]", (jm.wheel_right, jm.wheel_left)),
    ):
        for name in names:
            joint_id(name, section)
    if jm.wheel_right in jm.actuated or jm.wheel_left in jm.actuated or jm.wheel_right == jm.wheel_left:
        raise ConfigError(where, "the two wheels must be distinct joints, not listed in 'actuated'")
    for name in jm.locked:
        if name in jm.actuated or name in (jm.wheel_right, jm.wheel_left):
            kind = "actuated" if name in jm.actuated else "a wheel"
            raise ConfigError(f"{where}: [locked] {name}", f"is {kind} too; a joint is either locked or moves")
        info.check_locked_value(name, jm.locked[name], f"{where}: [locked] {name}")
    for name in (jm.wheel_right, jm.wheel_left):
        info.check_wheel(name, where)
    info.check_limits(jm.actuated)

    # Lock every joint the map does not keep *before* any data is made: the data of a model with
    # hundreds of joints takes gigabytes (500 extra links: 8.4 GB, 23 s); the reduced one is small.
    keep = {jm.wheel_right, jm.wheel_left, *jm.actuated}
    q_ref = pin.neutral(fixed)
    lock_ids = []
    locked_values: dict[str, float] = {}
    for jid in range(1, fixed.njoints):
        name = fixed.names[jid]
        if name in keep:
            continue
        lock_ids.append(jid)
        value = jm.locked.get(name, 0.0)
        locked_values[name] = float(value)
        j = fixed.joints[jid]
        if j.nq == 1:
            q_ref[j.idx_q] = value
        elif j.nq == 2:  # continuous joint: (cos, sin)
            q_ref[j.idx_q : j.idx_q + 2] = (np.cos(value), np.sin(value))
        elif value != 0.0:
            raise ConfigError(where, f"locked joint '{name}' has {j.nq} coordinates; only 1-dof joints take a value")
    if lock_ids:
        fixed = pin.buildReducedModel(fixed, lock_ids, q_ref)
    check_finite_model(fixed, jm.urdf_path)

    # Wheel geometry in the root-link (body) frame with the locked joints at their values.
    data = fixed.createData()
    pin.forwardKinematics(fixed, data, pin.neutral(fixed))
    centres, axes = [], []
    for name in (jm.wheel_right, jm.wheel_left):
        jid = int(fixed.getJointId(name))
        if fixed.joints[jid].nv != 1:
            raise ConfigError(where, f"wheel joint '{name}' must be revolute or continuous")
        if fixed.parents[jid] != 0:
            raise ConfigError(
                where,
                f"wheel joint '{name}' hangs off the moving joint '{fixed.names[fixed.parents[jid]]}'; "
                "a wheel must be attached to the root link through fixed or locked joints",
            )
        oMi = data.oMi[jid]
        J = pin.computeJointJacobian(fixed, data, pin.neutral(fixed), jid)  # LOCAL
        axis_local = J[3:, fixed.joints[jid].idx_v]
        centres.append(np.array(oMi.translation))
        axes.append(oMi.rotation @ axis_local)
    signs = []
    for name, axis in zip((jm.wheel_right, jm.wheel_left), axes):
        if abs(abs(axis[1]) - 1.0) > 1e-6:
            raise ConfigError(
                where, f"wheel joint '{name}' axis {np.round(axis, 4).tolist()} is not the body's ±y axis"
            )
        signs.append(float(np.sign(axis[1])))
    c_r, c_l = centres
    if abs(c_r[0] - c_l[0]) > 1e-9 or abs(c_r[2] - c_l[2]) > 1e-9:
        raise ConfigError(
            where, "the wheel joint origins are not on a common axle (different x or z in the body frame)"
        )
    if not c_r[1] < c_l[1]:
        raise ConfigError(where, f"wheels.right ('{jm.wheel_right}') must be the wheel at negative body y")
    p_axle = 0.5 * (c_r + c_l)
    a = jm.half_track if jm.half_track is not None else float(0.5 * (c_l[1] - c_r[1]))
    if jm.wheel_radius is not None:
        R = jm.wheel_radius
    else:
        link = child_link_of(jm.urdf_path, jm.wheel_right)
        R = wheel_radius_from_urdf(jm.urdf_path, link, where)
        R_left = wheel_radius_from_urdf(jm.urdf_path, child_link_of(jm.urdf_path, jm.wheel_left), where)
        if abs(R_left - R) > 1e-6 * R:  # the model (1)-(2) rolls both wheels at one R
            raise ConfigError(
                where,
                f"the wheels' radii differ ({R:g} m right, {R_left:g} m left); the model rolls both at one R: "
                "set 'wheel_radius' to the one to use",
            )
    for name, value in (("wheel radius R", R), ("half track a", a)):
        if not (np.isfinite(value) and 1e-3 <= value <= 10.0):
            raise ConfigError(where, f"{name} = {value:g} m is not in [1 mm, 10 m] (from the URDF unless set here)")

    # Root joints: planar (x, y, θ; velocity in the local frame, so G_pin is constant), then the
    # pitch about the axle, R above the ground; the URDF's root link is appended at -p_axle.
    # Two joints rather than a composite: Pinocchio's RNEA derivatives are wrong through a
    # composite joint (checked against finite differences, pinocchio 4.1).
    base = pin.Model()
    base.name = fixed.name
    j_planar = base.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "base_planar")
    base.appendBodyToJoint(j_planar, pin.Inertia.Zero(), pin.SE3.Identity())
    j_pitch = base.addJoint(j_planar, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, R])), "base_pitch")
    base.appendBodyToJoint(j_pitch, pin.Inertia.Zero(), pin.SE3.Identity())
    body = base.addFrame(pin.Frame("wip_axle", j_pitch, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    full = pin.appendModel(base, fixed, body, pin.SE3(np.eye(3), -p_axle))
    full.name = fixed.name
    model = full
    q_pin_reference = pin.neutral(model)

    for name in jm.actuated:
        j = model.joints[model.getJointId(name)]
        if j.nq != 1 or j.nv != 1:
            kind = info.joints[name].type if name in info.joints else "a multi-coordinate joint"
            hint = (
                ": a continuous joint has 2 coordinates (cos, sin) in Pinocchio; give it type revolute with "
                'limits, e.g. <limit lower="-3.1416" upper="3.1416" .../>'
                if kind == "continuous"
                else ""
            )
            raise ConfigError(where, f"actuated joint '{name}' is {kind}; it must be revolute or prismatic{hint}")
    idx_q_a = np.array([model.joints[model.getJointId(n)].idx_q for n in jm.actuated], dtype=int)
    idx_v_a = np.array([model.joints[model.getJointId(n)].idx_v for n in jm.actuated], dtype=int)
    wheel_ids = (int(model.getJointId(jm.wheel_right)), int(model.getJointId(jm.wheel_left)))
    n_a = len(jm.actuated)
    nv_red = 3 + n_a

    # ν -> Pinocchio velocity. Rolling without slipping: wheel spin relative to the body
    # (v ± a ω)/R − v_φ (right wheel at y = −a), signed by the joint axis direction.
    G_pin = np.zeros((model.nv, nv_red))
    G_pin[0, 0] = 1.0  # planar vx (local) = v
    G_pin[2, 1] = 1.0  # planar ωz = ω
    G_pin[3, 2] = 1.0  # pitch rate v_φ
    for jid, side, sign in zip(wheel_ids, (+1.0, -1.0), signs):
        iv = model.joints[jid].idx_v
        G_pin[iv, :3] = sign * np.array([1.0 / R, side * a / R, -1.0])
    for k, iv in enumerate(idx_v_a):
        G_pin[iv, 3 + k] = 1.0
    B_pin = np.zeros((model.nv, 2 + n_a))
    for k, jid in enumerate(wheel_ids):
        B_pin[model.joints[jid].idx_v, k] = signs[k]  # positive τ spins the wheel forward
    for k, iv in enumerate(idx_v_a):
        B_pin[iv, 2 + k] = 1.0

    actuator_joints = (jm.wheel_right, jm.wheel_left, *jm.actuated)
    tau_limit = np.empty(2 + n_a)
    overrides = jm.torque_limits or {}
    for k, name in enumerate(actuator_joints):
        unknown = [n for n in overrides if n not in actuator_joints]
        if unknown:
            raise UnknownNameError("actuated joint in [torque_limits]", unknown[0], list(actuator_joints), where)
        iv = model.joints[model.getJointId(name)].idx_v
        value = overrides.get(name, float(model.effortLimit[iv]))
        if not np.isfinite(value) or value <= 0:
            raise ConfigError(
                where, f"torque limit of '{name}' is {value}; set a positive <limit effort> or [torque_limits]"
            )
        tau_limit[k] = value
    speeds = jm.velocity_limits or {}
    unknown = [n for n in speeds if n not in actuator_joints]
    if unknown:
        raise UnknownNameError("actuated joint in [velocity_limits]", unknown[0], list(actuator_joints), where)
    velocity_limit = model.velocityLimit.copy()
    for name, value in speeds.items():
        velocity_limit[model.joints[model.getJointId(name)].idx_v] = value
    model.velocityLimit = velocity_limit
    warn_quirks(info, actuator_joints, set(overrides), set(speeds))
    for label, frame in jm.hands.items():
        if not model.existFrame(frame):
            raise UnknownNameError("frame", frame, [f.name for f in model.frames], f"{where} [hands] {label}")

    iv_wheel = model.joints[wheel_ids[0]].idx_v
    wheel_vlim = float(model.velocityLimit[iv_wheel])
    return Robot(
        model=model,
        name=model.name,
        R=float(R),
        a=float(a),
        n_a=n_a,
        actuated_names=tuple(jm.actuated),
        actuator_names=tuple(actuator_joints),
        tau_limit=tau_limit,
        q_a_lower=np.array([model.lowerPositionLimit[i] for i in idx_q_a]),
        q_a_upper=np.array([model.upperPositionLimit[i] for i in idx_q_a]),
        v_a_limit=np.array([model.velocityLimit[i] for i in idx_v_a]),
        wheel_velocity_limit=wheel_vlim if np.isfinite(wheel_vlim) and wheel_vlim > 0 else np.inf,
        G_pin=G_pin,
        B_pin=B_pin,
        hands=dict(jm.hands),
        idx_q_a=idx_q_a,
        idx_v_a=idx_v_a,
        wheel_joint_ids=wheel_ids,
        pitch_v_index=3,
        q_pin_reference=q_pin_reference,
        source=where,
        urdf_path=jm.urdf_path,
        locked=locked_values,
        body_link=info.root_link,
        friction=joint_friction(model, jm.urdf_path, list(actuator_joints), jm.model_joint_friction),
    )
