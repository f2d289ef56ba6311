"""Joint friction and damping from the URDF's ``<dynamics damping="…" friction="…"/>``.

Each joint of the wheels and of q_a may carry a viscous damping b [N·m·s/rad] and a Coulomb
friction τ_c [N·m] in its URDF ``<dynamics>`` tag. They act on the joint's own velocity q̇_j (the
wheel spin relative to the body, the arm joint rate): the joint receives the torque

    τ_f,j(q̇_j) = −b_j q̇_j − τ_c,j tanh(q̇_j / ε),   ε = FRICTION_SMOOTHING_RAD_S = 0.05 rad/s,

a smooth Coulomb model (76 % of τ_c at |q̇_j| = ε, 96 % at 2ε) that an ODE integrator and the
linearization (9) can differentiate. In the reduced coordinates of eq. (2) this adds
G_pinᵀ (b ∘ v_pin + τ_c ∘ tanh(v_pin / ε)) to c(q, ν), with v_pin = G_pin ν (the friction term is
part of α in eq. (4) when the controller models it). MuJoCo applies ``damping`` and
``frictionloss`` (read from the same tag) with its own, constraint-based, Coulomb model.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError

#: ε of the smooth Coulomb model tanh(q̇/ε) [rad/s].
FRICTION_SMOOTHING_RAD_S = 0.05


@dataclass(frozen=True)
class JointFriction:
    """Damping and Coulomb friction on Pinocchio velocity coordinates (zero where there is none).

    Attributes:
        damping: b per Pinocchio velocity coordinate [N·m·s/rad], shape (nv_pin,).
        coulomb: τ_c per Pinocchio velocity coordinate [N·m], shape (nv_pin,).
        by_joint: {joint name: (damping, friction)} of the wheels and q_a, as the URDF says.
        modeled: Whether the controller's model includes it (the joint map's ``model_joint_friction``).
        smoothing_rad_s: ε of tanh(q̇/ε) [rad/s].
    """

    damping: np.ndarray
    coulomb: np.ndarray
    by_joint: dict[str, tuple[float, float]]
    modeled: bool = True
    smoothing_rad_s: float = FRICTION_SMOOTHING_RAD_S

    @property
    def is_zero(self) -> bool:
        """True when no joint has damping or friction."""
        return not (np.any(self.damping) or np.any(self.coulomb))

    def scaled(self, factor: float) -> JointFriction:
        """Damping and friction multiplied by ``factor`` (a plant that differs from its URDF)."""
        return JointFriction(
            damping=self.damping * factor,
            coulomb=self.coulomb * factor,
            by_joint={k: (d * factor, f * factor) for k, (d, f) in self.by_joint.items()},
            modeled=self.modeled,
            smoothing_rad_s=self.smoothing_rad_s,
        )

    def plus(self, extra: dict[str, tuple[float, float]], velocity_index: dict[str, int]) -> JointFriction:
        """This friction with (damping, friction) added on the named joints (a plant that has more).

        Args:
            extra: {joint name: (damping [N·m·s/rad], friction [N·m])} to add.
            velocity_index: {joint name: Pinocchio velocity index} of every joint in ``extra``.
        """
        damping, coulomb, by_joint = self.damping.copy(), self.coulomb.copy(), dict(self.by_joint)
        for name, (d, f) in extra.items():
            iv = velocity_index[name]
            damping[iv] += d
            coulomb[iv] += f
            d0, f0 = by_joint.get(name, (0.0, 0.0))
            by_joint[name] = (d0 + d, f0 + f)
        return JointFriction(damping, coulomb, by_joint, modeled=self.modeled, smoothing_rad_s=self.smoothing_rad_s)

    def torque_pin(self, v_pin: np.ndarray) -> np.ndarray:
        """b ∘ v + τ_c ∘ tanh(v/ε): the friction force that enters c (opposes motion), any leading axes."""
        return self.damping * v_pin + self.coulomb * np.tanh(v_pin / self.smoothing_rad_s)

    def torque_pin_derivative(self, v_pin: np.ndarray) -> np.ndarray:
        """∂(torque_pin)/∂v, elementwise (the diagonal of the Jacobian)."""
        th = np.tanh(v_pin / self.smoothing_rad_s)
        return self.damping + self.coulomb * (1.0 - th * th) / self.smoothing_rad_s

    def summary(self) -> dict[str, object]:
        """What the joints carry, for summary.json."""
        return {
            "joints": {k: {"damping": d, "friction": f} for k, (d, f) in self.by_joint.items() if d or f},
            "smoothing_rad_s": self.smoothing_rad_s,
            "modeled_by_controller": self.modeled,
        }


def model_friction_flag(raw: dict, where: str) -> bool:
    """The joint map's ``model_joint_friction`` (default true).

    Raises:
        ConfigError: It is not true or false.
    """
    value = raw.get("model_joint_friction", True)
    if not isinstance(value, bool):
        raise ConfigError(where, f"'model_joint_friction' must be true or false, got {value!r}")
    return value


def read_urdf_dynamics(urdf: Path, joints: list[str]) -> dict[str, tuple[float, float]]:
    """(damping, friction) of each named joint's ``<dynamics>`` tag (0 when absent).

    Raises:
        ConfigError: The URDF is unreadable or a value is not a finite number ≥ 0.
    """
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
    out = {name: (0.0, 0.0) for name in joints}
    for joint in root.iter("joint"):
        name = joint.get("name")
        dyn = joint.find("dynamics")
        if name not in out or dyn is None:
            continue
        values = []
        for key in ("damping", "friction"):
            text = dyn.get(key, "0")
            try:
                value = float(text)
            except ValueError as e:
                raise ConfigError(str(urdf), f"joint '{name}' <dynamics {key}=\"{text}\">: not a number") from e
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(str(urdf), f"joint '{name}' <dynamics {key}=\"{text}\">: must be ≥ 0")
            values.append(value)
        out[name] = (values[0], values[1])
    return out


def joint_friction(model: Any, urdf: Path, joints: list[str], modeled: bool = True) -> JointFriction:
    """The :class:`JointFriction` of ``joints`` (wheels and q_a) of a Pinocchio model built from ``urdf``."""
    by_joint = read_urdf_dynamics(urdf, joints)
    damping = np.zeros(model.nv)
    coulomb = np.zeros(model.nv)
    for name, (d, f) in by_joint.items():
        iv = model.joints[model.getJointId(name)].idx_v
        damping[iv], coulomb[iv] = d, f
    return JointFriction(damping=damping, coulomb=coulomb, by_joint=by_joint, modeled=bool(modeled))


def friction_in_reduced(friction: JointFriction | None, G_pin: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """G_pinᵀ τ_f(G_pin ν): the friction term added to c(q, ν) of eq. (2) (zeros without friction)."""
    if friction is None or friction.is_zero:
        return np.zeros(G_pin.shape[1])
    return G_pin.T @ friction.torque_pin(G_pin @ nu)


def held_torque_friction(
    friction: JointFriction, G_pin: np.ndarray, joints: np.ndarray, nu0: np.ndarray, nu_bar: np.ndarray
) -> np.ndarray:
    """What eq. (17)'s torque needs on top for the friction over the control interval it is held: τ_f(ν̄) − τ_f(ν₀).

    Eq. (17) gives τ = Ψ⁻¹(u − α) with the friction in α at the state x^k that starts the interval.
    The torque is then held for δ while the joints accelerate, and the friction follows their
    velocity: with damping b the interval's mean joint torque falls short by b Δq̇/2, and the
    interval's mean acceleration is not u. Friction acts on the same joints as the motors (in the
    range of E, so it has no moment in the pitch row nᵀ), so adding each actuated joint's friction
    at the interval's mean velocity ν̄ minus the one at ν₀ makes the mean net torque the one eq.
    (17) asked for (exactly for viscous damping and a constant acceleration; to first order for the
    smooth Coulomb term). The controller keeps the sum within ±τ_M (or no further out than eq. (17)
    itself): the QP's torque rows (15) bound eq. (17)'s torque, not this correction, and near a
    limit the motor cannot give it anyway. Measured on the reduced plant with the friction in the URDF (RMS after
    5 s): hand-circle with wheel damping 1.68 N·m·s/rad 15.6 → 8.4 mm (8.4 without friction),
    navigation-sine with 1.6 / 0.88 on the wheels and a tenth on the arms 6.4 → 1.7 (1.5).

    Args:
        friction: The model's joint friction.
        G_pin: ν → Pinocchio velocity.
        joints: The Pinocchio velocity index of each actuator (τ order).
        nu0: ν at the start of the interval.
        nu_bar: ν at its middle (the plan's prediction).

    Returns:
        The correction per actuator [N·m].
    """
    return (friction.torque_pin(G_pin @ nu_bar) - friction.torque_pin(G_pin @ nu0))[joints]


def write_with_joint_dynamics(
    map_file: Path, out_dir: Path, values: dict[str, tuple[float, float]], model_joint_friction: bool = True
) -> Path:
    """A copy of a robot description whose URDF carries ``<dynamics damping friction>`` on the named joints.

    For studies and tests of friction (the built-in URDF has none) and for ``wipmpc run
    --urdf-friction``. ``values`` maps joint names to (damping [N·m·s/rad], friction [N·m]);
    existing ``<dynamics>`` tags of those joints are replaced. Relative mesh file names of the copy
    point at the original's meshes; the joint map's ``model_joint_friction`` is set to the argument.

    Returns:
        The new joint-map file in ``out_dir`` (its URDF next to it).
    """
    import tomllib

    map_file = Path(map_file)
    raw = tomllib.loads(map_file.read_text())
    urdf = (map_file.parent / raw["urdf"]).resolve()
    try:
        tree = ET.parse(urdf)
    except (ET.ParseError, OSError) as e:
        raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
    for joint in tree.getroot().iter("joint"):
        name = joint.get("name")
        if name not in values:
            continue
        for old in joint.findall("dynamics"):
            joint.remove(old)
        d, f = values[name]
        ET.SubElement(joint, "dynamics", {"damping": repr(float(d)), "friction": repr(float(f))})
    for mesh in tree.getroot().iter("mesh"):  # the copy lives elsewhere: its meshes stay the original's
        filename = mesh.get("filename", "")
        if filename and "://" not in filename and not Path(filename).is_absolute():
            mesh.set("filename", str((urdf.parent / filename).resolve()))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tree.write(out_dir / urdf.name)
    text = map_file.read_text()
    lines = [
        f'urdf = "{urdf.name}"' if line.startswith("urdf") else line
        for line in text.splitlines()
        if not line.replace(" ", "").startswith("model_joint_friction=")
    ]
    lines.insert(1, f"model_joint_friction = {'true' if model_joint_friction else 'false'}")
    out = out_dir / map_file.name
    out.write_text("\n".join(lines) + "\n")
    return out
