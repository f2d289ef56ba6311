"""Stroboscopic views of a run (paper Fig. 4/6): the robot at a few instants, and the task path.

The robot is drawn generically from ``log.skeleton``: every edge of ``log.skeleton_edges`` as a
thin line, the body as a thicker line from the point named ``"axle"`` to ``"body_top"`` (when both
exist), each wheel as the circle of radius ``log.wheel_radius`` centred on its wheel point in the
plane perpendicular to the axle (axle direction = left wheel − right wheel). Views are orthographic
projections of the 3-D geometry, so in the top view (x–y) a wheel is a segment of length 2R along
the heading, and in the side view (x–z) a circle when the heading is along x (an ellipse otherwise).

Matplotlib is imported lazily, inside the functions; the figures are plain
:class:`matplotlib.figure.Figure` objects on an Agg canvas (no pyplot state).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wipmpc.log import SimulationLog

from wipmpc.viz.pose import (  # noqa: F401  (the geometry of the views; re-exported for video.py)
    WHEEL_SAMPLES,
    RobotPose3D,
    frame_indices,
    point_index,
    robot_pose,
    scene_bounds,
    task_points_3d,
    wheel_circle,
)

#: Projections of world coordinates onto the drawing plane of each view: (horizontal, vertical).
VIEW_AXES: dict[str, tuple[int, int]] = {"top": (0, 1), "side": (0, 2)}
VIEW_LABELS: dict[str, tuple[str, str]] = {
    "top": ("x [m]", "y [m]"),
    "side": ("x [m]", "z [m]"),
}
VIEW_TITLES: dict[str, str] = {"top": "top view (x–y)", "side": "side view (x–z)"}

ACTUAL_COLOR = "tab:red"
DESIRED_COLOR = "tab:green"
ROBOT_COLOR = "0.15"
ROBOT_GID_PREFIX = "robot-frame-"


# --------------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------------


@dataclass
class RobotArtists:
    """The matplotlib artists of one drawn robot instance in one view.

    Attributes:
        view: "top" or "side".
        edges: LineCollection of the skeleton links.
        body: Line2D of the body, or None when the skeleton has no axle/body_top.
        wheels: One Line2D per wheel rim.
        joints: Line2D of markers at the skeleton points.
    """

    view: str
    edges: Any
    body: Any
    wheels: list[Any]
    joints: Any

    def all(self) -> list[Any]:
        """Every artist of this instance."""
        out = [self.edges, self.joints, *self.wheels]
        if self.body is not None:
            out.append(self.body)
        return out


def draw_robot(
    ax: Axes,
    view: str,
    pose: RobotPose3D | None,
    alpha: float = 1.0,
    color: str = ROBOT_COLOR,
    gid: str | None = None,
    animated: bool = False,
) -> RobotArtists:
    """Draws one robot instance in a 2-D view.

    Args:
        ax: Target axes.
        view: "top" or "side".
        pose: Geometry from :func:`robot_pose`, or None for empty artists (to fill later with
            :func:`update_robot`).
        alpha: Opacity of every artist.
        color: Colour of the stick figure.
        gid: Group id set on every artist (used to count drawn instances).
        animated: Mark the artists as animated (excluded from ordinary draws, for blitting).

    Returns:
        The created artists.
    """
    from matplotlib.collections import LineCollection

    n_wheels = len(pose.wheels) if pose is not None else 2
    edges = LineCollection([], colors=color, linewidths=1.5, alpha=alpha, zorder=4)
    ax.add_collection(edges, autolim=False)
    (joints,) = ax.plot([], [], "o", color=color, ms=3.0, alpha=alpha, zorder=5)
    wheels = [ax.plot([], [], "-", color=color, lw=1.5, alpha=alpha, zorder=4)[0] for _ in range(n_wheels)]
    body = None
    if pose is None or pose.body is not None:
        (body,) = ax.plot([], [], "-", color=color, lw=4.0, alpha=alpha, solid_capstyle="round", zorder=4)
    arts = RobotArtists(view=view, edges=edges, body=body, wheels=wheels, joints=joints)
    for a in arts.all():
        if gid is not None:
            a.set_gid(gid)
        a.set_animated(animated)
    if pose is not None:
        update_robot(arts, pose)
    return arts


def update_robot(arts: RobotArtists, pose: RobotPose3D) -> None:
    """Moves the artists of :func:`draw_robot` to a new pose."""
    i, j = VIEW_AXES[arts.view]
    arts.edges.set_segments([s[:, [i, j]] for s in pose.edges])
    arts.joints.set_data(pose.points[:, i], pose.points[:, j])
    for line, rim in zip(arts.wheels, pose.wheels, strict=False):
        line.set_data(rim[:, i], rim[:, j])
    if arts.body is not None and pose.body is not None:
        arts.body.set_data(pose.body[:, i], pose.body[:, j])


def setup_view(ax: Axes, view: str, bounds: np.ndarray) -> None:
    """Labels, grid and provisional limits of a view (see :func:`fit_equal_views`)."""
    i, j = VIEW_AXES[view]
    ax.set_xlim(bounds[0, i], bounds[1, i])
    ax.set_ylim(bounds[0, j], bounds[1, j])
    ax.set_xlabel(VIEW_LABELS[view][0])
    ax.set_ylabel(VIEW_LABELS[view][1])
    ax.set_title(VIEW_TITLES[view], fontsize="medium")
    ax.grid(True, alpha=0.3)
    if view == "side":
        ax.axhline(0.0, color="0.4", lw=1.0, zorder=1)


def fit_equal_views(fig: Figure, axes: dict[str, Axes], bounds: np.ndarray, shared_x: bool = False) -> None:
    """Sets limits giving every view an equal aspect while filling its axes, then freezes layout.

    The axes keep the size the layout gave them; the data range that is too short for the box
    is extended: upwards from the floor in the side view (the ground stays at the bottom),
    symmetrically otherwise. With ``shared_x`` all views get the same x range.

    Tick labels depend on the limits and the axes boxes on the tick labels, so layout and
    limits are iterated a few times; the boxes are then frozen at the intersection of the last
    two layouts (which may alternate between two states) and the limits refitted to them, so
    later draws keep the aspect and every label configuration seen fits.

    Args:
        fig: Figure holding the axes (with a layout engine, e.g. constrained).
        axes: Axes by view name.
        bounds: World box from :func:`scene_bounds`.
        shared_x: Whether the views must show the same x range.
    """
    w_in, h_in = fig.get_size_inches()

    def apply_limits(boxes: dict[str, np.ndarray]) -> None:
        spans: dict[str, float] = {}
        ratios: dict[str, float] = {}
        for view in axes:
            i, j = VIEW_AXES[view]
            _, _, bw, bh = boxes[view]
            ratios[view] = (bh * h_in) / max(bw * w_in, 1e-9)
            dx = bounds[1, i] - bounds[0, i]
            dy = bounds[1, j] - bounds[0, j]
            spans[view] = max(dx, dy / ratios[view])
        if shared_x:
            spans = dict.fromkeys(spans, max(spans.values()))
        for view, ax in axes.items():
            i, j = VIEW_AXES[view]
            xc = 0.5 * (bounds[0, i] + bounds[1, i])
            ax.set_xlim(xc - 0.5 * spans[view], xc + 0.5 * spans[view])
            vspan = spans[view] * ratios[view]
            if view == "side":
                ax.set_ylim(bounds[0, j], bounds[0, j] + vspan)
            else:
                yc = 0.5 * (bounds[0, j] + bounds[1, j])
                ax.set_ylim(yc - 0.5 * vspan, yc + 0.5 * vspan)

    history: list[dict[str, np.ndarray]] = []
    for _ in range(4):
        fig.canvas.draw()
        boxes = {view: np.array(ax.get_position().bounds) for view, ax in axes.items()}
        history.append(boxes)
        apply_limits(boxes)
        if len(history) > 1 and all(np.allclose(boxes[v], history[-2][v], atol=1e-6) for v in axes):
            break
    last = history[-2:]
    final: dict[str, np.ndarray] = {}
    for view in axes:
        x0 = max(b[view][0] for b in last)
        y0 = max(b[view][1] for b in last)
        x1 = min(b[view][0] + b[view][2] for b in last)
        y1 = min(b[view][1] + b[view][3] for b in last)
        final[view] = np.array([x0, y0, x1 - x0, y1 - y0])
    fig.set_layout_engine("none")
    for view, ax in axes.items():
        ax.set_position(tuple(final[view]))
    apply_limits(final)


def point_marker(points: np.ndarray) -> dict[str, Any]:
    """Line style extras that make a constant trajectory (a set-point) visible: a star at its point."""
    pts = np.asarray(points, dtype=float)
    finite = pts[np.all(np.isfinite(pts), axis=1)]
    if len(finite) and float(np.ptp(finite, axis=0).max()) < 1e-9:
        return {"marker": "*", "ms": 14, "markevery": [0], "mec": "k", "mew": 0.6}
    return {}


def draw_trajectories(ax: Axes, view: str, log: SimulationLog) -> tuple[Any, Any]:
    """Draws the desired (green, dashed) and actual (red) task trajectories in a view.

    Returns:
        The (actual, desired) Line2D.
    """
    i, j = VIEW_AXES[view]
    rd = task_points_3d(log.r_d)
    r = task_points_3d(log.r)
    (des,) = ax.plot(
        rd[:, i], rd[:, j], "--", color=DESIRED_COLOR, lw=1.8, label="desired $r_d$", zorder=2, **point_marker(rd)
    )
    (act,) = ax.plot(r[:, i], r[:, j], "-", color=ACTUAL_COLOR, lw=1.5, label="actual $r$", zorder=3)
    des.set_gid("desired")
    act.set_gid("actual")
    return act, des


def _new_figure(figsize: tuple[float, float], dpi: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


@dataclass
class StrobeFigure:
    """A built stroboscopic figure, before saving.

    Attributes:
        fig: The figure.
        axes: Axes by view name ("top", "side").
        rows: The log rows drawn, oldest first.
        robots: For each drawn row, its artists in each view (keys "top", "side").
        alphas: Opacity of each drawn instance (increasing).
    """

    fig: Figure
    axes: dict[str, Axes]
    rows: np.ndarray
    robots: list[dict[str, RobotArtists]]
    alphas: np.ndarray


def build_stroboscopic_figure(
    log: SimulationLog,
    title: str = "",
    n_frames: int = 8,
    figsize: tuple[float, float] = (12.0, 5.0),
    dpi: float = 120,
    layout: str = "row",
    min_alpha: float = 0.2,
) -> StrobeFigure:
    """Builds the top/side stroboscopic figure without saving it.

    Args:
        log: The run.
        title: Figure title.
        n_frames: Number of robot instances (regularly spaced rows, first and last included;
            fewer if the log has fewer rows).
        figsize: Figure size [inch].
        dpi: Resolution [pixel/inch].
        layout: "row" (top and side views side by side) or "column" (stacked, shared x axis —
            better for long straight runs).
        min_alpha: Opacity of the oldest instance; the newest is opaque.

    Returns:
        The figure and handles on what was drawn.
    """
    from matplotlib.lines import Line2D

    if layout not in ("row", "column"):
        raise ValueError(f"layout must be 'row' or 'column', got {layout!r}")
    fig = _new_figure(figsize, dpi)
    if layout == "row":
        ax_top, ax_side = fig.subplots(1, 2)
    else:
        ax_top, ax_side = fig.subplots(2, 1, sharex=True)
        ax_top.tick_params(labelbottom=True)
    axes = {"top": ax_top, "side": ax_side}
    bounds = scene_bounds(log)
    rows = frame_indices(len(log.t), n_frames)
    alphas = np.linspace(min_alpha, 1.0, len(rows)) if len(rows) > 1 else np.ones(1)
    for view, ax in axes.items():
        setup_view(ax, view, bounds)
        draw_trajectories(ax, view, log)
    robots: list[dict[str, RobotArtists]] = []
    for n, (k, alpha) in enumerate(zip(rows, alphas, strict=True)):
        pose = robot_pose(log, int(k))
        robots.append(
            {
                view: draw_robot(ax, view, pose, alpha=float(alpha), gid=f"{ROBOT_GID_PREFIX}{n}")
                for view, ax in axes.items()
            }
        )
    t0, t1 = float(log.t[rows[0]]), float(log.t[rows[-1]])
    handles = [
        Line2D([], [], ls="-", color=ACTUAL_COLOR, lw=1.5, label="actual $r$"),
        Line2D([], [], ls="--", color=DESIRED_COLOR, lw=1.8, label="desired $r_d$"),
        Line2D(
            [],
            [],
            ls="-",
            color=ROBOT_COLOR,
            lw=3,
            label=f"robot, {len(rows)} instants t = {t0:.2f}…{t1:.2f} s (fainter = earlier)",
        ),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False)
    if title:
        fig.suptitle(title)
    fit_equal_views(fig, axes, bounds, shared_x=layout == "column")
    return StrobeFigure(fig=fig, axes=axes, rows=rows, robots=robots, alphas=alphas)


def plot_stroboscopic(
    log: SimulationLog,
    path: Path,
    title: str,
    n_frames: int = 8,
    figsize: tuple[float, float] = (12.0, 5.0),
    dpi: float = 120,
    layout: str = "row",
) -> Path:
    """Saves the stroboscopic top (x–y) and side (x–z) views of a run.

    The actual task trajectory r is red, the desired r_d green (dashed); navigation tasks
    (m = 2) are drawn at z = 0. The robot is drawn at ``n_frames`` regularly spaced instants,
    older ones fainter.

    Args:
        log: The run.
        path: Output image file (format from its suffix, e.g. .png, .pdf); parents are created.
        title: Figure title.
        n_frames: Number of robot instances.
        figsize: Figure size [inch]; a PNG is ``figsize * dpi`` pixels.
        dpi: Resolution [pixel/inch].
        layout: "row" (side by side) or "column" (stacked).

    Returns:
        ``path``.
    """
    sf = build_stroboscopic_figure(log, title, n_frames, figsize=figsize, dpi=dpi, layout=layout)
    return _save(sf.fig, path)


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi)
    fig.clear()
    return path


def plot_stroboscopic_3d(
    log: SimulationLog,
    path: Path,
    title: str,
    n_frames: int = 8,
    figsize: tuple[float, float] = (8.0, 7.0),
    dpi: float = 120,
    elev: float = 25.0,
    azim: float = -60.0,
    min_alpha: float = 0.2,
) -> Path:
    """Saves a 3-D perspective stroboscopic view (same content as :func:`plot_stroboscopic`).

    Args:
        log: The run.
        path: Output image file; parents are created.
        title: Figure title.
        n_frames: Number of robot instances.
        figsize: Figure size [inch].
        dpi: Resolution [pixel/inch].
        elev: Camera elevation [deg].
        azim: Camera azimuth [deg].
        min_alpha: Opacity of the oldest instance.

    Returns:
        ``path``.
    """
    fig = _new_figure(figsize, dpi)
    ax = fig.add_subplot(projection="3d")
    bounds = scene_bounds(log)
    rd, r = task_points_3d(log.r_d), task_points_3d(log.r)
    ax.plot(rd[:, 0], rd[:, 1], rd[:, 2], "--", color=DESIRED_COLOR, lw=1.8, label="desired $r_d$")
    ax.plot(r[:, 0], r[:, 1], r[:, 2], "-", color=ACTUAL_COLOR, lw=1.5, label="actual $r$")
    rows = frame_indices(len(log.t), n_frames)
    alphas = np.linspace(min_alpha, 1.0, len(rows)) if len(rows) > 1 else np.ones(1)
    for k, alpha in zip(rows, alphas, strict=True):
        pose = robot_pose(log, int(k))
        for s in pose.edges:
            ax.plot(s[:, 0], s[:, 1], s[:, 2], color=ROBOT_COLOR, lw=1.5, alpha=alpha)
        for rim in pose.wheels:
            ax.plot(rim[:, 0], rim[:, 1], rim[:, 2], color=ROBOT_COLOR, lw=1.5, alpha=alpha)
        if pose.body is not None:
            b = pose.body
            ax.plot(b[:, 0], b[:, 1], b[:, 2], color=ROBOT_COLOR, lw=4.0, alpha=alpha)
    ax.set_xlim(bounds[0, 0], bounds[1, 0])
    ax.set_ylim(bounds[0, 1], bounds[1, 1])
    ax.set_zlim(bounds[0, 2], bounds[1, 2])
    ax.set_box_aspect(tuple(np.maximum(bounds[1] - bounds[0], 1e-3)))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    if title:
        fig.suptitle(title)
    return _save(fig, path)
