"""Loading time and peak memory of a URDF with many extra links (all locked by the joint map).

Writes ALTER-EGO's URDF with a chain of N extra revolute links on the torso (default 500) and its
joint map to a temporary folder, then loads it in a fresh process and prints the wall time and the
peak resident memory of that process. Before the joints were locked ahead of any data of the full
model, 500 extra links took 23.5 s and 8.4 GB; the target is < 2 s and < 500 MB.

Usage: ``python benchmarks/urdf_load.py [N]``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

from wipmpc.robot.description import DATA_DIR

CHILD = """
import resource, sys, time
start = time.perf_counter()
from wipmpc.robot.description import load_robot
imported = time.perf_counter()
robot = load_robot(sys.argv[1])
done = time.perf_counter()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"load {done - imported:.3f} s (import {imported - start:.2f} s), peak RSS {peak:.0f} MB, "
      f"{len(robot.locked)} locked joints, {robot.model.nframes} frames")
"""


def write_robot(folder: Path, n: int) -> Path:
    """ALTER-EGO with ``n`` extra links; returns the joint map."""
    links = []
    for i in range(n):
        parent = "torso" if i == 0 else f"extra_{i - 1}"
        links.append(
            f'<link name="extra_{i}"><inertial><mass value="0.001"/>'
            '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial></link>'
            f'<joint name="extra_joint_{i}" type="revolute"><parent link="{parent}"/><child link="extra_{i}"/>'
            '<origin xyz="0 0 0.001"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="10"/>'
            "</joint>"
        )
    urdf = (DATA_DIR / "alter_ego.urdf").read_text().replace("</robot>", "\n".join(links) + "\n</robot>")
    (folder / "robot.urdf").write_text(urdf)
    rmap = (DATA_DIR / "alter_ego.toml").read_text().replace('urdf = "alter_ego.urdf"', 'urdf = "robot.urdf"')
    (folder / "robot.toml").write_text(rmap)
    return folder / "robot.toml"


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    with tempfile.TemporaryDirectory() as tmp:
        path = write_robot(Path(tmp), n)
        print(f"{n} extra links:", end=" ", flush=True)
        subprocess.run([sys.executable, "-c", CHILD, str(path)], check=True)


if __name__ == "__main__":
    main()
