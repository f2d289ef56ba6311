"""Makers' URDFs: large files load fast, repeated elements as urdfdom reads them (MuJoCo too),
warnings for placeholders, package:// meshes, and a body touching the floor ends a MuJoCo run."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pytest

from wipmpc.robot.description import DATA_DIR, load_robot
from wipmpc.robot.urdf_quirks import cleaned_urdf_text, resolve_mesh

URDF = (DATA_DIR / "alter_ego.urdf").read_text()
MAP = (DATA_DIR / "alter_ego.toml").read_text().replace('urdf = "alter_ego.urdf"', 'urdf = "robot.urdf"')


def _robot(tmp_path: Path, urdf: str, rmap: str = MAP) -> Path:
    (tmp_path / "robot.urdf").write_text(urdf)
    (tmp_path / "robot.toml").write_text(rmap)
    return tmp_path / "robot.toml"


def _chain(n: int) -> str:
    links = []
    for i in range(n):
        parent = "torso" if i == 0 else f"extra_{i - 1}"
        links.append(
            f'<link name="extra_{i}"><inertial><mass value="0.001"/>'
            f'<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial></link>'
            f'<joint name="extra_joint_{i}" type="revolute"><parent link="{parent}"/><child link="extra_{i}"/>'
            f'<origin xyz="0 0 0.001"/><axis xyz="0 0 1"/>'
            f'<limit lower="-1" upper="1" effort="10" velocity="10"/></joint>'
        )
    return URDF.replace("</robot>", "\n".join(links) + "\n</robot>")


def test_extra_links_are_locked_and_keep_the_dynamics(tmp_path: Path):
    """500 extra joints, all locked: same reduced model as the original (their mass added to the torso).

    Loading time is printed, not asserted (measured: 0.3 s, 120 MB; before the change 23 s, 8.4 GB).
    """
    base = load_robot("alter_ego")
    start = time.perf_counter()
    big = load_robot(_robot(tmp_path, _chain(500)))
    print(f"500 extra links: {time.perf_counter() - start:.2f} s")
    assert big.model.nq == base.model.nq and big.n_a == base.n_a
    assert big.total_mass == pytest.approx(base.total_mass + 0.5, rel=1e-9)
    assert len(big.locked) == len(base.locked) + 500


def test_repeated_origin_keeps_the_first_for_pinocchio_and_mujoco(tmp_path: Path):
    pytest.importorskip("mujoco")
    from wipmpc.plants.mujoco import MujocoPlant

    i = URDF.index('<joint name="right_elbow_joint"')
    k = URDF.index("/>", URDF.index("<origin", i)) + 2
    dup = URDF[:k] + '\n    <origin xyz="0.5 0.5 0.5" rpy="0 0 0"/>' + URDF[k:]
    robot, ref = load_robot(_robot(tmp_path, dup)), load_robot("alter_ego")
    assert "repeated" not in cleaned_urdf_text(tmp_path / "robot.urdf")
    a, b = MujocoPlant(robot), MujocoPlant(ref)
    np.testing.assert_allclose(a.model.body_pos, b.model.body_pos, atol=1e-12)
    for model in (robot.model, ref.model):
        assert model.njoints == ref.model.njoints
    np.testing.assert_allclose(
        robot.model.jointPlacements[robot.model.getJointId("right_elbow_joint")].translation,
        ref.model.jointPlacements[ref.model.getJointId("right_elbow_joint")].translation,
    )


def test_placeholder_limits_warn_once_and_overrides_silence_them(tmp_path: Path, caplog):
    urdf = URDF.replace('effort="1.1" velocity="8.0"', 'effort="1000" velocity="1e16"', 1)
    with caplog.at_level(logging.WARNING, logger="wipmpc.robot.urdf_quirks"):
        robot = load_robot(_robot(tmp_path, urdf))
    lines = [r.getMessage() for r in caplog.records]
    assert any("placeholder <limit effort>" in m and "[torque_limits]" in m for m in lines)
    assert any("placeholder <limit velocity>" in m and "[velocity_limits]" in m for m in lines)
    assert robot.tau_limit[3] == 1000.0
    caplog.clear()
    fixed = MAP + "\n[torque_limits]\nright_elbow_joint = 1.1\n\n[velocity_limits]\nright_elbow_joint = 8.0\n"
    (tmp_path / "b").mkdir()
    with caplog.at_level(logging.WARNING, logger="wipmpc.robot.urdf_quirks"):
        robot = load_robot(_robot(tmp_path / "b", urdf, fixed))
    assert not [r for r in caplog.records if "placeholder" in r.getMessage()]
    assert robot.tau_limit[3] == 1.1 and robot.v_a_limit[1] == 8.0


def test_package_meshes_resolve_through_the_search_path(tmp_path: Path, monkeypatch):
    mesh = tmp_path / "pkgs" / "my_robot" / "meshes" / "arm.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_bytes(b"solid x\nendsolid x\n")
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.setenv("WIPMPC_PACKAGE_PATH", str(tmp_path / "nowhere") + ":" + str(tmp_path / "pkgs"))
    assert resolve_mesh("package://my_robot/meshes/arm.stl", tmp_path) == mesh.resolve()
    assert resolve_mesh("package://my_robot/meshes/leg.stl", tmp_path) is None
    urdf = URDF.replace(
        '<link name="right_hand"/>',
        '<link name="right_hand"><visual><geometry><mesh filename="package://other/hand.dae"/></geometry>'
        "</visual></link>",
    )
    path = tmp_path / "r.urdf"
    path.write_text(urdf)
    text = cleaned_urdf_text(path)
    assert "package://other/hand.dae" not in text and 'name="right_hand"' in text  # skipped, link kept


@pytest.mark.parametrize("collision", [True, False])
def test_body_touching_the_floor_is_flagged_by_the_mujoco_plant(tmp_path: Path, collision: bool):
    """A torso with collision geometry, let fall from 1.2 rad: it touches the floor (not the wheels)."""
    pytest.importorskip("mujoco")
    from wipmpc.dynamics.reduced_model import RobotState
    from wipmpc.plants.mujoco import MujocoPlant

    box = '<collision><origin xyz="0 0 0.35"/><geometry><box size="0.20 0.34 0.60"/></geometry></collision>'
    urdf = URDF.replace("    </visual>\n  </link>", "    </visual>\n" + box + "\n  </link>", 1) if collision else URDF
    robot = load_robot(_robot(tmp_path, urdf))
    plant = MujocoPlant(robot)
    upright = np.zeros(robot.nq)
    plant.reset(RobotState(q=upright, nu=np.zeros(robot.nv)))
    for _ in range(10):
        plant.step(np.zeros(robot.n_u), 0.02)
    assert plant.touched_ground is None  # the wheels on the floor are no touch
    tilted = upright.copy()
    tilted[3] = 1.2
    plant.reset(RobotState(q=tilted, nu=np.zeros(robot.nv)))
    for _ in range(50):
        plant.step(np.zeros(robot.n_u), 0.02)
        if plant.touched_ground:
            break
    assert plant.touched_ground == ("torso" if collision else None)


def test_virtual_joint_and_massless_link_warn_and_are_locked(tmp_path: Path, caplog):
    """A massless world link above the body on a floating joint (as ROS URDFs have): locked, one warning each."""
    urdf = URDF.replace(
        '<robot name="alter_ego">',
        '<robot name="alter_ego"><link name="world"/><joint name="virtual_joint" type="floating">'
        '<parent link="world"/><child link="torso"/></joint><link name="odom"/><joint name="odom_joint" '
        'type="continuous"><parent link="torso"/><child link="odom"/><axis xyz="0 0 1"/></joint>',
        1,
    )
    with caplog.at_level(logging.WARNING, logger="wipmpc.robot.urdf_quirks"):
        robot = load_robot(_robot(tmp_path, urdf))
    lines = [r.getMessage() for r in caplog.records]
    assert len([m for m in lines if "virtual joint(s) virtual_joint" in m]) == 1
    assert len([m for m in lines if "massless link(s) on moving joints: odom" in m]) == 1
    base = load_robot("alter_ego")
    assert {"virtual_joint", "odom_joint"} <= set(robot.locked)
    assert robot.model.nv == base.model.nv and robot.total_mass == pytest.approx(base.total_mass)
