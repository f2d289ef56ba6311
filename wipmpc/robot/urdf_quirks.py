r"""Makers' URDFs as published: quiet parsing, clear messages, warnings for placeholders, a cleaned copy.

* :func:`parse_quietly` runs Pinocchio's URDF parser with file descriptor 2 redirected, so that
  urdfdom's own C++ console lines are folded into our one-line error instead of printed before it.
* :class:`UrdfInfo` reads the XML once (joint types, limits, links) for messages Pinocchio cannot
  give: a joint named in the map that is ``fixed`` in the URDF (Pinocchio drops those), a prismatic
  wheel, inverted ``<limit>``\\ s.
* :func:`warn_quirks` logs one warning line per kind (never an error) for placeholder limits
  (effort ≥ :data:`PLACEHOLDER_EFFORT` N·m, velocity ≥ :data:`PLACEHOLDER_VELOCITY` rad/s),
  virtual joints (floating, planar) and massless links on moving joints. The fix for a placeholder
  is an override in the joint map: ``[torque_limits]`` and ``[velocity_limits]`` (by joint name).
* :func:`cleaned_urdf_text` gives the URDF as urdfdom reads it, for MuJoCo's importer: a repeated
  element (two ``<origin>`` in a joint) keeps its first, as urdfdom does; ``package://NAME/...`` mesh
  files are resolved through the folders of ``WIPMPC_PACKAGE_PATH`` then ``ROS_PACKAGE_PATH``
  (``os.pathsep``-separated, each holding package folders ``NAME/``) and relative ones against the
  URDF's folder; a mesh that is not found is dropped with a warning (collision and visual).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wipmpc.errors import ConfigError, UnknownNameError

log = logging.getLogger(__name__)

PLACEHOLDER_EFFORT = 1000.0  # [N·m] no motor of a robot of this size gives this; makers' "unlimited"
PLACEHOLDER_VELOCITY = 1e4  # [rad/s] ~100 000 rpm
#: Elements urdfdom reads once per parent (it keeps the first).
SINGLE = {
    "joint": ("origin", "axis", "parent", "child", "limit", "dynamics", "calibration", "mimic", "safety_controller"),
    "link": ("inertial",),
    "inertial": ("origin", "mass", "inertia"),
    "visual": ("origin", "geometry", "material"),
    "collision": ("origin", "geometry"),
}
_warned: set[tuple[str, str]] = set()  # (file, kind): each warning once per process


@contextlib.contextmanager
def captured_fd2() -> Iterator[list[str]]:
    """Collects what native code writes on file descriptor 2 while the block runs (lines, after it)."""
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real fd 2 (embedded): nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(line.strip() for line in tmp.read().decode(errors="replace").splitlines() if line.strip())


def parse_quietly(urdf: Path):
    """Pinocchio's model of ``urdf``; urdfdom's console output becomes part of the one-line error."""
    import pinocchio as pin

    with captured_fd2() as lines:
        try:
            model = pin.buildModelFromUrdf(str(urdf))
            error = None
        except (ValueError, RuntimeError) as e:
            model, error = None, e
    if error is not None:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        said = "; ".join(lines[:3])
        raise ConfigError(str(urdf), f"unreadable URDF ({first}{'; urdfdom: ' + said if said else ''})") from error
    for line in lines:
        log.debug("urdfdom: %s", line)
    return model


@dataclass(frozen=True)
class JointInfo:
    """A URDF joint as written: type, links and the first <limit>'s attributes (None if absent)."""

    name: str
    type: str
    parent: str
    child: str
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None


class UrdfInfo:
    """What the URDF's XML says about joints and links (read once)."""

    def __init__(self, urdf: Path) -> None:
        self.path = Path(urdf)
        try:
            self.root = ET.parse(urdf).getroot()
        except (ET.ParseError, OSError) as e:
            raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
        self.joints: dict[str, JointInfo] = {}
        for j in self.root.findall("joint"):
            name = j.get("name", "")
            lim = j.find("limit")
            parent, child = j.find("parent"), j.find("child")
            self.joints.setdefault(
                name,
                JointInfo(
                    name=name,
                    type=j.get("type", ""),
                    parent="" if parent is None else parent.get("link", ""),
                    child="" if child is None else child.get("link", ""),
                    lower=self._attr(lim, "lower", name),
                    upper=self._attr(lim, "upper", name),
                    effort=self._attr(lim, "effort", name),
                    velocity=self._attr(lim, "velocity", name),
                ),
            )
        self.links = {link.get("name", ""): link for link in self.root.findall("link")}

    def _attr(self, elem: ET.Element | None, key: str, joint: str) -> float | None:
        if elem is None or elem.get(key) is None:
            return None
        try:
            return float(elem.get(key, ""))
        except ValueError as e:
            raise ConfigError(
                f"{self.path}: joint '{joint}'", f'<limit {key}="{elem.get(key)}"> is not a number'
            ) from e

    @property
    def root_link(self) -> str:
        """The link that is no joint's child (the first such, in file order)."""
        children = {j.child for j in self.joints.values()}
        links = [link.get("name", "") for link in self.root.findall("link")]
        return next((name for name in links if name not in children), links[0] if links else "")

    def unknown_joint(self, name: str, joint_names: list[str], where: str) -> Exception:
        """The error for a map's joint Pinocchio does not have: fixed in the URDF, or not there at all."""
        info = self.joints.get(name)
        if info is not None and info.type == "fixed":
            return ConfigError(
                where,
                f"joint '{name}' is fixed in {self.path.name}; only moving joints can be wheels, actuated or "
                "locked (remove it from the map; a fixed joint needs nothing)",
            )
        return UnknownNameError("joint", name, joint_names, f"{where} ({self.path.name})")

    def check_wheel(self, name: str, where: str) -> None:
        """A wheel must turn: revolute or continuous."""
        kind = self.joints[name].type if name in self.joints else ""
        if kind and kind not in ("revolute", "continuous"):
            raise ConfigError(
                where, f"wheel joint '{name}' is {kind} in {self.path.name}; a wheel must be revolute or continuous"
            )

    def check_limits(self, names: tuple[str, ...]) -> None:
        """The <limit>s of these joints are not inverted."""
        for name in names:
            info = self.joints.get(name)
            if info is None or info.type not in ("revolute", "prismatic"):
                continue
            if info.lower is not None and info.upper is not None and info.lower > info.upper:
                raise ConfigError(
                    f"{self.path}: joint '{name}'",
                    f'<limit lower="{info.lower:g}" upper="{info.upper:g}"> is inverted (lower > upper); fix the URDF',
                )

    def check_locked_value(self, name: str, value: float, where: str) -> None:
        """A locked joint's value lies within its URDF <limit> (revolute and prismatic joints that have one)."""
        info = self.joints.get(name)
        if info is None or info.type not in ("revolute", "prismatic") or info.lower is None or info.upper is None:
            return
        if not info.lower - 1e-9 <= value <= info.upper + 1e-9:
            raise ConfigError(
                where, f"{value:g} is outside the joint's limits [{info.lower:g}, {info.upper:g}] in {self.path.name}"
            )

    def mass(self, link: str) -> float:
        """The link's <inertial><mass> (0 when absent)."""
        elem = self.links.get(link)
        mass = None if elem is None else elem.find("inertial/mass")
        try:
            return float(mass.get("value", 0.0)) if mass is not None else 0.0
        except ValueError:
            return math.nan


def _once(path: Path, kind: str, message: str) -> None:
    key = (str(path), kind)
    if key not in _warned:
        _warned.add(key)
        log.warning("%s: %s", path.name, message)


def _names(names: list[str]) -> str:
    return ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")


def warn_quirks(info: UrdfInfo, used: tuple[str, ...], torque_set: set[str], velocity_set: set[str]) -> None:
    """One warning line per kind: placeholder limits of the joints used, virtual joints, massless links."""
    effort = [n for n in used if n not in torque_set and (info.joints[n].effort or 0.0) >= PLACEHOLDER_EFFORT]
    if effort:
        _once(
            info.path,
            "effort",
            f"placeholder <limit effort> ≥ {PLACEHOLDER_EFFORT:g} N·m on {_names(effort)}; "
            "set the real ones in the joint map's [torque_limits]",
        )
    speed = [n for n in used if n not in velocity_set and (info.joints[n].velocity or 0.0) >= PLACEHOLDER_VELOCITY]
    if speed:
        _once(
            info.path,
            "velocity",
            f"placeholder <limit velocity> ≥ {PLACEHOLDER_VELOCITY:g} rad/s on {_names(speed)}; "
            "set the real ones in the joint map's [velocity_limits]",
        )
    virtual = [j.name for j in info.joints.values() if j.type in ("floating", "planar")]
    if virtual:
        _once(
            info.path,
            "virtual",
            f"virtual joint(s) {_names(virtual)} (floating/planar) are locked; wipmpc adds its own base joints",
        )
    massless = [j.child for j in info.joints.values() if j.type != "fixed" and not info.mass(j.child) > 0.0]
    if massless:
        _once(info.path, "massless", f"massless link(s) on moving joints: {_names(massless)}")


def _package_roots() -> list[Path]:
    roots = []
    for var in ("WIPMPC_PACKAGE_PATH", "ROS_PACKAGE_PATH"):
        roots += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    return roots


def resolve_mesh(filename: str, urdf_dir: Path) -> Path | None:
    """The file of a mesh's ``filename`` (``package://``, ``file://`` or a path), or None if not found."""
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        for root in _package_roots():
            if (root / rest).is_file():
                return (root / rest).resolve()
        return None
    path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    path = path if path.is_absolute() else urdf_dir / path
    return path.resolve() if path.is_file() else None


def cleaned_urdf_text(urdf: Path) -> str:
    """The URDF as urdfdom reads it (first of repeated elements), meshes resolved or dropped (see module)."""
    info = UrdfInfo(urdf)
    root = info.root
    for parent_tag, singles in SINGLE.items():
        for parent in root.iter(parent_tag):
            for tag in singles:
                for extra in parent.findall(tag)[1:]:
                    parent.remove(extra)
    missing = []
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for elem in link.findall(tag):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                found = resolve_mesh(mesh.get("filename", ""), info.path.parent)
                if found is None:
                    missing.append(mesh.get("filename", ""))
                    link.remove(elem)
                else:
                    mesh.set("filename", str(found))
    if missing:
        _once(
            info.path,
            "mesh",
            f"{len(missing)} mesh file(s) not found, skipped ({_names(missing)}); "
            "set WIPMPC_PACKAGE_PATH to the folder holding the package folders",
        )
    return ET.tostring(root, encoding="unicode")


def check_urdf_inertias(urdf: Path) -> None:
    """Every link's mass is finite and ≥ 0 and its inertia is symmetric positive semidefinite.

    Pinocchio accepts a negative mass silently; the dynamics would then be meaningless.
    """
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
    for link in root.iter("link"):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        try:
            mass_elem = inertial.find("mass")
            mass = float(mass_elem.get("value")) if mass_elem is not None else 0.0
            ie = inertial.find("inertia")
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            ixx, ixy, ixz, iyy, iyz, izz = (float(ie.get(k, 0.0)) for k in keys) if ie is not None else (0.0,) * 6
        except (TypeError, ValueError) as e:
            raise ConfigError(str(urdf), f"link '{name}': unreadable mass or inertia ({e})") from e
        if not np.isfinite(mass) or mass < 0:
            raise ConfigError(str(urdf), f"link '{name}': mass must be a number ≥ 0, got {mass}")
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if not np.all(np.isfinite(inertia)) or np.linalg.eigvalsh(inertia).min() < -1e-12:
            raise ConfigError(
                str(urdf), f"link '{name}': inertia must be positive semidefinite, got {inertia.tolist()}"
            )


def child_link_of(urdf: Path, joint_name: str) -> str:
    """The child link of a joint of the URDF ("" when the file or the joint cannot be read)."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
    for joint in root.iter("joint"):
        if joint.get("name") == joint_name:
            child = joint.find("child")
            if child is not None and child.get("link"):
                return str(child.get("link"))
    raise ConfigError(str(urdf), f"joint '{joint_name}' has no child link")


def wheel_radius_from_urdf(urdf: Path, child_link: str, where: str) -> float:
    """The radius of the wheel link's collision cylinder or sphere."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise ConfigError(str(urdf), f"unreadable URDF ({e})") from e
    for link in root.iter("link"):
        if link.get("name") != child_link:
            continue
        for tag in ("collision", "visual"):
            for elem in link.iter(tag):
                for shape in ("cylinder", "sphere"):
                    geom = elem.find(f"geometry/{shape}")
                    if geom is not None and geom.get("radius") is not None:
                        try:
                            return float(geom.get("radius"))
                        except ValueError as e:
                            raise ConfigError(
                                f"{urdf}: link '{child_link}'", f"{shape} radius '{geom.get('radius')}' is not a number"
                            ) from e
    raise ConfigError(
        where, f"no cylinder or sphere geometry on wheel link '{child_link}' in {urdf.name}: set 'wheel_radius'"
    )


def check_finite_model(model, urdf: Path) -> None:
    """Every joint placement and inertia of a Pinocchio model is finite (urdfdom reads "nan" and "1e400")."""
    for jid in range(1, model.njoints):
        placement = model.jointPlacements[jid]
        if not (np.all(np.isfinite(placement.translation)) and np.all(np.isfinite(placement.rotation))):
            raise ConfigError(f"{urdf}: joint '{model.names[jid]}'", "<origin> is not finite (nan or inf)")
        inertia = model.inertias[jid]
        if not (
            np.isfinite(inertia.mass) and np.all(np.isfinite(inertia.lever)) and np.all(np.isfinite(inertia.inertia))
        ):
            raise ConfigError(
                f"{urdf}: joint '{model.names[jid]}'", "the inertia of its links is not finite (nan or inf)"
            )
