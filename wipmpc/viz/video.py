"""Real-time animation of a run (MP4 through imageio-ffmpeg, or GIF through Pillow).

Each frame shows the robot in a side view (x–z) and a top view (x–y), drawn as in
:mod:`wipmpc.viz.strobe`, the whole desired task trajectory r_d (green, dashed), the actual
trajectory r up to the frame's instant (red) and a time label. Axis limits are fixed over the
clip. One figure is reused: static content is rendered once and the moving artists are blitted
on top of it for every frame.

Timing: log rows are δ = (t[-1] − t[0])/(T − 1) apart, so the clip spans ``T·δ`` seconds (the
last row's state is held for δ). It has ``max(1, round(T·δ·fps))`` frames; frame i shows the
last row at or before ``t[0] + i/fps`` (rows are skipped or repeated to match ``fps``), see
:func:`frame_rows`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wipmpc.viz import strobe

if TYPE_CHECKING:
    from wipmpc.log import SimulationLog


def frame_rows(t: np.ndarray, fps: float) -> np.ndarray:
    """Log rows shown by each frame of a real-time clip.

    Args:
        t: Sample times t_k [s], shape (T,), uniformly spaced.
        fps: Frames per second.

    Returns:
        Row index of each frame, shape (max(1, round(T·δ·fps)),).
    """
    t = np.asarray(t, dtype=float)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if len(t) == 0:
        raise ValueError("the log has no rows")
    dt = float(t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 else 1.0 / fps
    n = max(1, round(len(t) * dt * fps))
    times = t[0] + np.arange(n) / fps
    rows = np.searchsorted(t, times + 1e-9 * dt, side="right") - 1
    return np.clip(rows, 0, len(t) - 1)


def _even(n: int) -> int:
    return int(n) + (int(n) % 2)


class _Animator:
    """Owns the reused figure and renders one RGB frame per log row."""

    def __init__(
        self,
        log: SimulationLog,
        title: str,
        size: tuple[int, int],
        dpi: float,
        layout: str,
    ) -> None:
        from matplotlib.lines import Line2D

        self.log = log
        w, h = _even(size[0]), _even(size[1])
        self.fig = strobe._new_figure((w / dpi, h / dpi), dpi)
        if layout == "row":
            ax_side, ax_top = self.fig.subplots(1, 2)
        elif layout == "column":
            ax_side, ax_top = self.fig.subplots(2, 1, sharex=True)
            ax_side.tick_params(labelbottom=True)
        else:
            raise ValueError(f"layout must be 'row' or 'column', got {layout!r}")
        self.axes = {"side": ax_side, "top": ax_top}
        bounds = strobe.scene_bounds(log)
        self.r = strobe.task_points_3d(log.r)
        self.rd = strobe.task_points_3d(log.r_d)
        self.robots: dict[str, strobe.RobotArtists] = {}
        self.actual: dict[str, Any] = {}
        self.markers: dict[str, tuple[Any, Any]] = {}
        for view, ax in self.axes.items():
            strobe.setup_view(ax, view, bounds)
            i, j = strobe.VIEW_AXES[view]
            ax.plot(
                self.rd[:, i],
                self.rd[:, j],
                "--",
                color=strobe.DESIRED_COLOR,
                lw=1.8,
                zorder=2,
                **strobe.point_marker(self.rd),
            )
            (self.actual[view],) = ax.plot([], [], "-", color=strobe.ACTUAL_COLOR, lw=1.5, zorder=3, animated=True)
            (m_act,) = ax.plot([], [], "o", color=strobe.ACTUAL_COLOR, ms=5, zorder=6, animated=True)
            (m_des,) = ax.plot(
                [], [], "o", color=strobe.DESIRED_COLOR, ms=5, zorder=6, mfc="none", mew=1.5, animated=True
            )
            self.markers[view] = (m_act, m_des)
            self.robots[view] = strobe.draw_robot(ax, view, strobe.robot_pose(log, 0), animated=True)
        self.time_text = ax_side.text(
            0.02,
            0.96,
            "",
            transform=ax_side.transAxes,
            ha="left",
            va="top",
            zorder=10,
            animated=True,
            fontfamily="monospace",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
        )
        handles = [
            Line2D([], [], ls="-", color=strobe.ACTUAL_COLOR, lw=1.5, label="actual $r$"),
            Line2D([], [], ls="--", color=strobe.DESIRED_COLOR, lw=1.8, label="desired $r_d$"),
        ]
        self.fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False)
        if title:
            self.fig.suptitle(title)
        strobe.fit_equal_views(self.fig, self.axes, bounds, shared_x=layout == "column")
        canvas: Any = self.fig.canvas  # an Agg canvas (blitting, RGBA buffer)
        canvas.draw()  # renders the static content once
        self.background = canvas.copy_from_bbox(self.fig.bbox)

    def _animated(self) -> list[Any]:
        out: list[Any] = []
        for view in self.axes:
            out += [self.actual[view], *self.markers[view], *self.robots[view].all()]
        out.append(self.time_text)
        return out

    def render(self, k: int) -> np.ndarray:
        """RGB image (H, W, 3), uint8, of the state at row ``k``."""
        log = self.log
        pose = strobe.robot_pose(log, k)
        for view in self.axes:
            i, j = strobe.VIEW_AXES[view]
            strobe.update_robot(self.robots[view], pose)
            self.actual[view].set_data(self.r[: k + 1, i], self.r[: k + 1, j])
            m_act, m_des = self.markers[view]
            m_act.set_data(self.r[k : k + 1, i], self.r[k : k + 1, j])
            m_des.set_data(self.rd[k : k + 1, i], self.rd[k : k + 1, j])
        self.time_text.set_text(f"t = {float(log.t[k]):6.2f} s")
        canvas: Any = self.fig.canvas
        canvas.restore_region(self.background)
        for a in self._animated():
            self.fig.draw_artist(a)
        img = np.asarray(canvas.buffer_rgba())[..., :3]
        h, w = img.shape[0] - img.shape[0] % 2, img.shape[1] - img.shape[1] % 2
        return np.ascontiguousarray(img[:h, :w])

    def close(self) -> None:
        self.fig.clear()


def write_animation(
    log: SimulationLog,
    path: Path,
    fps: int = 25,
    title: str = "",
    size: tuple[int, int] = (1280, 560),
    dpi: float = 100,
    layout: str = "row",
) -> Path:
    """Writes a real-time animation of a run.

    Args:
        log: The run.
        path: Output file; ``.mp4`` (H.264, yuv420p, via imageio-ffmpeg's bundled binary) or
            ``.gif`` (Pillow, loops forever). Parents are created.
        fps: Frames per second of the clip; log rows are subsampled (or repeated) to it.
        title: Figure title.
        size: Frame size (width, height) [pixel]; odd values are rounded up to even.
        dpi: Resolution used for fonts and line widths [pixel/inch].
        layout: "row" (side view left, top view right) or "column" (side view above top view).

    Returns:
        ``path``.

    Raises:
        ValueError: For an unsupported suffix or a non-positive fps.
    """
    import imageio.v2 as iio2
    import imageio.v3 as iio3

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"unsupported animation format {suffix!r}; use .mp4 or .gif")
    rows = frame_rows(log.t, fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim = _Animator(log, title, size, dpi, layout)
    try:
        if suffix == ".mp4":
            writer = iio2.get_writer(
                path,
                format="FFMPEG",
                mode="I",
                fps=fps,
                codec="libx264",
                quality=8,
                pixelformat="yuv420p",
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            with writer:
                for k in rows:
                    writer.append_data(anim.render(int(k)))
        else:
            f: Any
            with iio3.imopen(path, "w", plugin="pillow") as f:  # the pillow plugin takes duration and loop
                for k in rows:
                    f.write(anim.render(int(k)), duration=1000.0 / fps, loop=0)
    finally:
        anim.close()
    return path
