"""A MuJoCo plant: the robot's URDF compiled by MuJoCo, the wheels rolling on a floor by contact.

The controller's model assumes rolling without slipping and a rigid ground; here both come from
physics instead. The robot is built from the *same* URDF the controller reads
(``robot.urdf_path``), through MuJoCo's URDF import and a few :class:`mujoco.MjSpec` edits, so there
is no second hand-written robot model:

* the URDF's root link (the body that pitches) gets a free joint, and a floor plane is added;
* every link keeps its own MuJoCo body (``fusestatic`` off), so massless frames such as the hands
  stay addressable; inertias come only from the URDF's ``<inertial>`` elements
  (``inertiafromgeom`` false, no ``balanceinertia``: MuJoCo must not change what Pinocchio reads);
* each wheel gets a contact *sphere* of radius R centred on its axle point: a cylinder lying on the
  floor touches it along its two rims and resists turning; ``condim`` 3 gives a point contact with
  sliding friction only, no torsional or rolling friction. The wheels' own URDF collision geometry
  has no contacts, and the two spheres collide with the floor only; every other collision geometry
  of the URDF may touch the floor only to end the run: the first such contact sets
  ``touched_ground`` and the simulation ends as ``fell`` ("body touched the ground"). No
  self-collision;
* the URDF is read as urdfdom reads it (:func:`~wipmpc.robot.urdf_quirks.cleaned_urdf_text`: the
  first of repeated elements, ``package://`` meshes through ``WIPMPC_PACKAGE_PATH``);
* motors on the wheel joints and on q_a, with ``ctrlrange`` and ``forcerange`` at ±τ_M in τ order;
  the wheel gear is the sign of the joint axis along the body's y, so positive τ rolls forward as
  in eq. (3);
* joints the controller locks (``robot.locked``) are removed and their child body turned to the
  locked value: rigid, as in Pinocchio's reduced model.

Settings (docs/MUJOCO.md has the measurements behind them, against the reduced plant):

* integrator RK4 with a 1 ms step. MuJoCo's default (semi-implicit Euler, 2 ms, default contact)
  is off by 3e-3 rad in pitch after a 0.5 s free fall and 5e-3 rad after 1 s; implicitfast at 1 ms
  by 2e-3 rad; RK4 at 1 ms with the contact below by 2e-6 rad (4e-6 rad over 1 s);
* contact ``solref`` (0.002, 1): stiff and critically damped, the time constant twice the step
  (MuJoCo's stability rule). MuJoCo's default contact (0.02 s, solimp 0.9) lets the wheels sink
  0.5 mm and is off by 8e-4 rad after the 0.5 s fall even with RK4 at 1 ms; here they sink ~1e-6 m;
* ``solimp`` (0.99, 0.999, 0.001): a nearly hard constraint; against MuJoCo's (0.9, 0.95) it cuts
  the steady creep of the soft friction tenfold (3e-6 instead of 3e-5 m/s at 0.3 N·m per wheel);
* elliptic cone, friction 1 (full wheel torque needs ~0.75: 77 N against ~105 N of load per wheel);
  cone type, impratio and the no-slip solver change nothing measurable here.

What remains is physics the reduced model does not have: contact compliance (~1e-6 m at rest, 5e-6 m driving), creep, a
sideways creep in fast turns (~1e-3 m/s at ω = 2.5 rad/s; it scales with the contact time constant,
not with friction), the URDF joint limits (enforced here, not by eq. (2)), and a free roll.

Reduced coordinates from MuJoCo's state: (x, y) is the axle centre (midpoint of the two wheel joint
anchors), θ and φ the yaw and pitch of the root body (ZYX angles; the roll, ~0 on flat ground, is
not part of the state), q_a the arm joints; v is the axle-centre velocity along the heading, ω = θ̇,
v_φ = φ̇, v_a the arm joint rates. Slip and contact compliance are real effects here, so ν is what a
perfect state estimator would measure, not a rolling-constraint projection.
"""

from __future__ import annotations

import math

import numpy as np

from wipmpc.dynamics.reduced_model import RobotState
from wipmpc.errors import ConfigError
from wipmpc.robot.description import Robot
from wipmpc.robot.perturbation import ModelPerturbation

try:
    import mujoco
except ImportError as e:  # pragma: no cover - depends on the installation
    raise ImportError("the MuJoCo plant needs the 'mujoco' package: pip install 'wipmpc[mujoco]'") from e

from wipmpc.plants.mujoco_model import (
    GROUND_TOUCH,
    MujocoSettings,
    _FrameResolver,
    _rot_y,
    _rot_z,
    _wrap,
    build_spec,
)


class MujocoPlant:
    """The robot simulated by MuJoCo, read and driven in the controller's reduced coordinates.

    Args:
        robot: The controller's robot; the plant compiles the same URDF (``robot.urdf_path``).
        scenario: The scenario (accepted for :func:`wipmpc.simulation.make_plant`; unused so far).
        perturbation: How the simulated robot differs from the model (mass, inertia, CoM, wheel
            radius, payload), or None for the model itself.
        timestep_s: MuJoCo's integration step [s]; each ``step`` is split into equal substeps no
            longer than this.
        settings: Physics settings (integrator, contact); the defaults are the measured ones.

    Attributes:
        model: The compiled ``mujoco.MjModel``.
        data: The ``mujoco.MjData``.
        wheel_radius: The plant's wheel radius [m] (the controller's R times the perturbation).
        half_track: Half the distance between the wheel joint anchors [m].
        axle_in_body: The axle centre in the root body frame [m].
    """

    name = "mujoco"
    joint_stops = True  # the URDF's joint limits are MuJoCo limit constraints: they carry a load pressing into them

    def __init__(
        self,
        robot: Robot,
        scenario: object | None = None,
        perturbation: ModelPerturbation | None = None,
        timestep_s: float = 0.001,
        *,
        settings: MujocoSettings | None = None,
    ) -> None:
        if not timestep_s > 0:
            raise ConfigError("MujocoPlant", f"timestep_s must be positive, got {timestep_s}")
        self.robot = robot
        self.scenario = scenario
        self.perturbation = perturbation or ModelPerturbation()
        self.settings = settings or MujocoSettings()
        self.timestep_s = float(timestep_s)
        self.spec = build_spec(robot, self.perturbation, self.timestep_s, self.settings)
        try:
            self.model = self.spec.compile()
        except ValueError as e:
            raise ConfigError(str(robot.urdf_path), f"MuJoCo cannot compile the robot ({e})") from e
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._touch_geoms = {i for i in range(m.ngeom) if m.geom_contype[i] == GROUND_TOUCH}
        #: Name of a body (not a wheel) that touched the floor in the last step, else None.
        self.touched_ground: str | None = None
        self.wheel_radius = robot.R * self.perturbation.wheel_radius_scale

        def jid(name: str) -> int:
            return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name))

        wheel_ids = [jid(n) for n in robot.actuator_names[:2]]
        self._wheel_qvel = np.array([m.jnt_dofadr[j] for j in wheel_ids])
        self._wheel_gear = np.array([m.actuator_gear[k, 0] for k in range(2)])
        arm_ids = [jid(n) for n in robot.actuated_names]
        self._arm_qpos = np.array([m.jnt_qposadr[j] for j in arm_ids], dtype=int)
        self._arm_qvel = np.array([m.jnt_dofadr[j] for j in arm_ids], dtype=int)

        # Wheel anchors in the root body frame (at qpos0; they do not depend on any joint but the root).
        d = self.data
        mujoco.mj_kinematics(m, d)
        root = int(m.jnt_bodyid[jid("wip_root")])
        R_root = d.xmat[root].reshape(3, 3)
        anchors = np.array([R_root.T @ (d.xanchor[j] - d.xpos[root]) for j in wheel_ids])
        self.axle_in_body = 0.5 * (anchors[0] + anchors[1])
        self.half_track = float(0.5 * np.linalg.norm(anchors[1] - anchors[0]))

        self._resolver = _FrameResolver(robot, {m.body(i).name for i in range(m.nbody)})
        self._force_actuators: dict[str, int] = {}  # frame name -> actuator id
        self._theta_ref = 0.0
        mujoco.mj_resetData(m, d)

    # -- coordinates -------------------------------------------------------------------------

    def reset(self, state: RobotState) -> None:
        """Places the robot in ``state``, wheels on the floor and rolling without slipping."""
        m, d = self.model, self.data
        q = np.asarray(state.q, dtype=float)
        nu = np.asarray(state.nu, dtype=float)
        x, y, theta, phi = q[:4]
        v, omega, v_phi = nu[:3]
        mujoco.mj_resetData(m, d)
        self.touched_ground = None
        R_wb = _rot_z(theta) @ _rot_y(phi)
        lever = R_wb @ self.axle_in_body
        axle = np.array([x, y, self.wheel_radius])
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R_wb.ravel())
        omega_world = np.array([0.0, 0.0, omega]) + v_phi * np.array([-math.sin(theta), math.cos(theta), 0.0])
        v_axle = v * np.array([math.cos(theta), math.sin(theta), 0.0])
        d.qpos[0:3] = axle - lever
        d.qpos[3:7] = quat
        d.qvel[0:3] = v_axle - np.cross(omega_world, lever)  # free joint: world-frame linear velocity
        d.qvel[3:6] = R_wb.T @ omega_world  # and body-frame angular velocity
        d.qpos[self._arm_qpos] = q[4:]
        d.qvel[self._arm_qvel] = nu[3:]
        # Rolling without slipping: spin relative to the body (v ± a ω)/R − v_φ (right wheel at −a).
        for k, side in enumerate((+1.0, -1.0)):
            spin = (v + side * self.half_track * omega) / self.wheel_radius - v_phi
            d.qvel[self._wheel_qvel[k]] = self._wheel_gear[k] * spin
        self._theta_ref = float(theta)
        mujoco.mj_forward(m, d)

    def _euler(self) -> tuple[np.ndarray, float, float, float, np.ndarray]:
        quat = self.data.qpos[3:7]
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat)
        R_wb = mat.reshape(3, 3)
        yaw = math.atan2(R_wb[1, 0], R_wb[0, 0])
        pitch = math.atan2(-R_wb[2, 0], math.hypot(R_wb[2, 1], R_wb[2, 2]))
        roll = math.atan2(R_wb[2, 1], R_wb[2, 2])
        return R_wb, yaw, pitch, roll, self.data.qvel[3:6].copy()

    @property
    def roll(self) -> float:
        """Roll of the root body [rad] (not part of the reduced state; ~0 on flat ground)."""
        return self._euler()[3]

    @property
    def state(self) -> RobotState:
        """The current state in reduced coordinates (θ unwrapped continuously)."""
        d = self.data
        R_wb, yaw, pitch, roll, w_b = self._euler()
        theta = self._theta_ref + _wrap(yaw - self._theta_ref)
        lever = R_wb @ self.axle_in_body
        axle = d.qpos[0:3] + lever
        v_axle = d.qvel[0:3] + np.cross(R_wb @ w_b, lever)
        v = v_axle[0] * math.cos(theta) + v_axle[1] * math.sin(theta)
        sr, cr = math.sin(roll), math.cos(roll)
        cp = math.cos(pitch)
        cp = cp if abs(cp) > 1e-12 else math.copysign(1e-12, cp)  # lying flat: yaw rate undefined
        omega = (sr * w_b[1] + cr * w_b[2]) / cp  # ZYX Euler rates
        v_phi = cr * w_b[1] - sr * w_b[2]
        q = np.r_[axle[0], axle[1], theta, pitch, d.qpos[self._arm_qpos]]
        nu = np.r_[v, omega, v_phi, d.qvel[self._arm_qvel]]
        return RobotState(q=q, nu=nu)

    # -- driving ------------------------------------------------------------------------------

    def set_external_force(self, frame: str, force_world: np.ndarray) -> None:
        """Applies a world-frame force [N] at the origin of ``frame`` (held until set again).

        The force acts through a site actuator whose reference site is the world frame: MuJoCo
        recomputes its moment arm Jᵀ at every RK4 stage, as the reduced plant does. (A wrench held
        in ``xfrc_applied`` over a step is only first-order accurate when the body turns fast, e.g.
        a pushed, free-swinging forearm.) The first force on a frame adds the site and the actuator
        and recompiles the model, keeping the state.

        Args:
            frame: A hand label of ``robot.hands``, a URDF link name or a Pinocchio frame name.
            force_world: The force in world axes; zero removes it.

        Raises:
            UnknownNameError: ``frame`` is none of those.
        """
        body_name, point = self._resolver.resolve(frame, "MujocoPlant.set_external_force")
        force = np.asarray(force_world, dtype=float).reshape(3)
        key = self.robot.point_frame(frame)
        if key not in self._force_actuators:
            if not np.any(force):
                return
            body = next(b for b in self.spec.bodies if b.name == body_name)
            site = body.add_site(name=f"wip_force_{key}", pos=list(point))
            act = self.spec.add_actuator(name=f"wip_force_{key}", target=site.name, refsite="wip_world")
            act.trntype = mujoco.mjtTrn.mjTRN_SITE
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
            act.gear = [0.0] * 6
            gears = self.model.actuator_gear.copy()
            self.model, self.data = self.spec.recompile(self.model, self.data)
            self.model.actuator_gear[: gears.shape[0]] = gears  # recompiling resets them to the spec's
            aid = int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, act.name))
            self._force_actuators[key] = aid
            self.data.ctrl[aid] = 1.0
        aid = self._force_actuators[key]
        self.model.actuator_gear[aid, :3] = force  # actuator force = ctrl (1) x gear, in world axes
        self.model.actuator_gear[aid, 3:] = 0.0

    @property
    def external_forces(self) -> dict[str, np.ndarray]:
        """The forces [N] held on frames, by frame name (world axes)."""
        return {
            key: self.model.actuator_gear[aid, :3].copy()
            for key, aid in self._force_actuators.items()
            if np.any(self.model.actuator_gear[aid, :3])
        }

    def step(self, tau: np.ndarray, duration_s: float) -> RobotState:
        """Holds τ (saturated at ±τ_M) for ``duration_s`` [s] of MuJoCo steps; returns the state."""
        tau = np.clip(np.asarray(tau, dtype=float), -self.robot.tau_limit, self.robot.tau_limit)
        if not duration_s > 0:
            return self.state
        m, d = self.model, self.data
        n = max(1, math.ceil(duration_s / self.timestep_s - 1e-9))
        m.opt.timestep = duration_s / n
        d.ctrl[: tau.size] = tau
        d.ctrl[tau.size :] = 1.0  # the external-force actuators (their gear is the force)
        for _ in range(n):
            mujoco.mj_step(m, d)
            if self._touch_geoms:
                self._check_ground_touch()
        self._theta_ref = float(self.state.q[2])
        return self.state

    def _check_ground_touch(self) -> None:
        d = self.data
        for i in range(d.ncon):
            for g in (int(d.contact[i].geom1), int(d.contact[i].geom2)):
                if g in self._touch_geoms:
                    self.touched_ground = self.model.body(int(self.model.geom_bodyid[g])).name
                    return

    def close(self) -> None:
        """Drops the MuJoCo model and data."""
        self._force_actuators.clear()
        self.model = None
        self.data = None
