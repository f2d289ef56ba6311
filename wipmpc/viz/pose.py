"""The robot's 3-D pose at a logged instant, for drawing (no matplotlib).

From ``log.skeleton``: the named points, the wheel circles of radius ``log.wheel_radius`` in the
plane perpendicular to the axle, the task path as 3-D points, frame choice and scene bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wipmpc.log import SimulationLog

WHEEL_SAMPLES = 49


def task_points_3d(r: np.ndarray) -> np.ndarray:
    """Lifts task values to world points for drawing.

    Args:
        r: Task values, shape (T, m). For m = 2 (navigation) the values are ground points and are
            drawn at z = 0; for m ≥ 3 the first three components are taken as (x, y, z); m = 1 is
            drawn on the x axis.

    Returns:
        World points, shape (T, 3).
    """
    r = np.asarray(r, dtype=float)
    if r.ndim == 1:
        r = r[:, None]
    out = np.zeros((r.shape[0], 3))
    k = min(3, r.shape[1])
    out[:, :k] = r[:, :k]
    return out


def point_index(names: list[str], name: str) -> int | None:
    """Index of a skeleton point by name, or None when absent."""
    try:
        return list(names).index(name)
    except ValueError:
        return None


def wheel_circle(center: np.ndarray, axle: np.ndarray, radius: float, n: int = WHEEL_SAMPLES) -> np.ndarray:
    """Samples the rim of a wheel in 3-D.

    Args:
        center: Wheel centre, shape (3,).
        axle: Axle direction (any nonzero length), shape (3,).
        radius: Wheel radius R [m].
        n: Number of samples (the first and last coincide, closing the curve).

    Returns:
        Rim points, shape (n, 3), in the plane through ``center`` perpendicular to ``axle``.
    """
    a = np.asarray(axle, dtype=float)
    norm = np.linalg.norm(a)
    a = np.array([0.0, 1.0, 0.0]) if not np.isfinite(norm) or norm < 1e-12 else a / norm
    # u: horizontal, perpendicular to the axle (the heading direction); w completes the frame.
    u = np.cross(a, [0.0, 0.0, 1.0])
    if np.linalg.norm(u) < 1e-9:  # axle vertical: any perpendicular will do
        u = np.cross(a, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(u, a)
    s = np.linspace(0.0, 2.0 * np.pi, n)
    return center + radius * (np.cos(s)[:, None] * u + np.sin(s)[:, None] * w)


@dataclass
class RobotPose3D:
    """World geometry of the robot at one log row.

    Attributes:
        points: All skeleton points, shape (P, 3).
        edges: Link segments, shape (E, 2, 3).
        body: The axle → body_top segment, shape (2, 3), or None.
        wheels: Rims of the wheels, each shape (n, 3).
    """

    points: np.ndarray
    edges: np.ndarray
    body: np.ndarray | None
    wheels: list[np.ndarray] = field(default_factory=list)


def robot_pose(log: SimulationLog, k: int) -> RobotPose3D:
    """Builds the drawable 3-D geometry of the robot at row ``k`` of ``log``."""
    pts = np.asarray(log.skeleton[k], dtype=float).reshape(-1, 3)
    edges = np.asarray(log.skeleton_edges, dtype=int).reshape(-1, 2)
    segs = pts[edges] if edges.size else np.zeros((0, 2, 3))
    i_axle = point_index(log.skeleton_names, "axle")
    i_top = point_index(log.skeleton_names, "body_top")
    body = pts[[i_axle, i_top]] if i_axle is not None and i_top is not None else None
    wheels: list[np.ndarray] = []
    idx = tuple(int(i) for i in log.wheel_point_indices)
    if len(idx) == 2 and log.wheel_radius > 0 and all(0 <= i < len(pts) for i in idx):
        right, left = pts[idx[0]], pts[idx[1]]
        axle = left - right
        wheels = [wheel_circle(c, axle, float(log.wheel_radius)) for c in (right, left)]
    return RobotPose3D(points=pts, edges=segs, body=body, wheels=wheels)


def frame_indices(n_rows: int, n_frames: int) -> np.ndarray:
    """Regularly spaced row indices, first and last row included.

    Args:
        n_rows: Number T of log rows.
        n_frames: Number of instants wanted (≥ 1).

    Returns:
        Increasing row indices, shape (min(n_frames, T),) — distinct rows only.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if n_rows < 1:
        raise ValueError("the log has no rows")
    if n_frames == 1:
        return np.array([n_rows - 1])
    idx = np.unique(np.round(np.linspace(0, n_rows - 1, n_frames)).astype(int))
    return idx


def scene_bounds(log: SimulationLog, margin: float = 0.05) -> np.ndarray:
    """Axis-aligned world box containing the robot at every row and both trajectories.

    Args:
        log: The run.
        margin: Relative padding added on each side (plus the wheel radius).

    Returns:
        Array ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``; NaNs are ignored.
    """
    parts = [
        np.asarray(log.skeleton, dtype=float).reshape(-1, 3),
        task_points_3d(log.r),
        task_points_3d(log.r_d),
        np.zeros((1, 3)),  # keep the ground (z = 0) in view
    ]
    allp = np.concatenate(parts, axis=0)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = margin * np.maximum(hi - lo, 1e-3).max() + max(float(log.wheel_radius), 0.0)
    return np.stack([lo - pad, hi + pad])
