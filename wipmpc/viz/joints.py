"""Arm joint positions and speeds of a run, with the joint and velocity limits dashed.

The figure shows whether the soft state limits of :mod:`wipmpc.ismpc.state_limits` held in the
plant: each joint's trace and its limits share a colour, and the panel titles give the largest
excursion beyond the limits over the run.

Matplotlib is imported lazily (through :mod:`wipmpc.viz.plots`); figures are plain
:class:`matplotlib.figure.Figure` objects on an Agg canvas (no pyplot state).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wipmpc.viz.plots import LIMIT_STYLE, N_WHEELS, _legend_outside, _new_figure, _save

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wipmpc.log import SimulationLog

#: A velocity limit is drawn when the run comes within this share of it (otherwise it only
#: squashes the traces, and the legend says it is off the scale).
VELOCITY_LIMIT_SHOWN_ABOVE = 0.5


def excursion(values: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Largest distance beyond [lower, upper] per column (0 when always inside).

    Args:
        values: Samples, shape (T, n).
        lower: Lower bounds, shape (n,) (−inf for none).
        upper: Upper bounds, shape (n,) (+inf for none).

    Returns:
        Shape (n,), ≥ 0.
    """
    values = np.asarray(values, dtype=float).reshape(len(values), -1)
    if values.shape[0] == 0:
        return np.zeros(values.shape[1])
    below = np.nanmax(np.asarray(lower, dtype=float)[None, :] - values, axis=0)
    above = np.nanmax(values - np.asarray(upper, dtype=float)[None, :], axis=0)
    return np.maximum(np.maximum(below, above), 0.0)


def _dashed_bounds(
    ax: Axes,
    bounds: list[tuple[float, float]],
    colors: list[str],
    names: list[str],
) -> None:
    """Dashed lines at each joint's (lower, upper); joints sharing a value alternate dash colours."""
    groups: dict[float, list[int]] = {}
    for j, (lo, hi) in enumerate(bounds):
        for value in (lo, hi):
            if np.isfinite(value):
                groups.setdefault(round(float(value), 9), []).append(j)
    dash = 5.0
    for value, members in groups.items():
        g = len(members)
        for n, j in enumerate(members):
            ls = (n * dash, (dash, (g - 1) * dash + 1e-9)) if g > 1 else "--"
            line = ax.axhline(value, color=colors[j], ls=ls, lw=LIMIT_STYLE["lw"], alpha=LIMIT_STYLE["alpha"])
            line.set_gid(f"limit:{names[j]}")


def build_joints_figure(
    log: SimulationLog,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_max: np.ndarray,
    title: str = "",
    figsize: tuple[float, float] = (9.0, 6.0),
    dpi: float = 120,
) -> Figure:
    """Builds the two-panel joint figure without saving it.

    Panels, sharing the time axis: arm joint positions q_a with their limits (top), arm joint
    speeds v_a with ±their limits (bottom). Position limits are always drawn; a speed limit only
    when the run reaches half of it.

    Args:
        log: The run.
        q_lower: Lower joint limits [rad], shape (n_a,) (−inf for none).
        q_upper: Upper joint limits [rad], shape (n_a,) (+inf for none).
        v_max: Joint speed limits [rad/s], shape (n_a,) (inf for none).
        title: Figure title.
        figsize: Figure size [inch].
        dpi: Resolution [pixel/inch].

    Returns:
        The figure; ``fig.axes`` are [positions, speeds].

    Raises:
        ValueError: If a limit array does not have one entry per arm joint.
    """
    from matplotlib.lines import Line2D

    t = np.asarray(log.t, dtype=float)
    q_a = np.asarray(log.q, dtype=float)[:, 4:]
    v_a = np.asarray(log.nu, dtype=float)[:, 3:]
    n_a = q_a.shape[1]
    names = list(log.actuator_names[N_WHEELS:]) or [f"q_a{i}" for i in range(n_a)]
    for key, arr in (("q_lower", q_lower), ("q_upper", q_upper), ("v_max", v_max)):
        if np.size(arr) not in (1, n_a):
            raise ValueError(f"{key} needs {n_a} entries (one per arm joint), got {np.size(arr)}")
    lower, upper, vmax = (np.broadcast_to(np.asarray(a, dtype=float), (n_a,)) for a in (q_lower, q_upper, v_max))
    colors = [f"C{j % 10}" for j in range(n_a)]

    fig = _new_figure(figsize, dpi)
    ax_q, ax_v = fig.subplots(2, 1, sharex=True)
    for j in range(n_a):
        ax_q.plot(t, q_a[:, j], color=colors[j], lw=1.4, label=names[j])
        ax_v.plot(t, v_a[:, j], color=colors[j], lw=1.4, label=names[j])
    _dashed_bounds(ax_q, list(zip(lower, upper)), colors, names)
    peak = np.nanmax(np.abs(v_a), axis=0) if len(t) else np.zeros(n_a)
    shown = [bool(np.isfinite(vmax[j]) and peak[j] >= VELOCITY_LIMIT_SHOWN_ABOVE * vmax[j]) for j in range(n_a)]
    _dashed_bounds(ax_v, [(-vmax[j], vmax[j]) if shown[j] else (np.nan, np.nan) for j in range(n_a)], colors, names)

    q_exc = excursion(q_a, lower, upper) if n_a else np.zeros(0)
    v_exc = excursion(np.abs(v_a), np.full(n_a, -np.inf), vmax) if n_a else np.zeros(0)
    ax_q.set_title(
        f"joint positions: largest excursion beyond the limits {np.max(q_exc, initial=0.0):.4f} rad", fontsize="medium"
    )
    ax_v.set_title(
        f"joint speeds: largest excursion beyond the limits {np.max(v_exc, initial=0.0):.4f} rad/s", fontsize="medium"
    )
    ax_q.set_ylabel("arm joint position\n$q_a$ [rad]")
    ax_v.set_ylabel("arm joint speed\n$v_a$ [rad/s]")
    ax_v.set_xlabel("time t [s]")
    for ax in (ax_q, ax_v):
        ax.grid(True, alpha=0.3)
    handles, _ = ax_q.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.3", label="joint limits", **LIMIT_STYLE))
    _legend_outside(ax_q, handles=handles, fontsize="small")
    handles, _ = ax_v.get_legend_handles_labels()
    if any(shown):
        handles.append(Line2D([], [], color="0.3", label="±speed limits", **LIMIT_STYLE))
    off = sorted({f"±{vmax[j]:g}" for j in range(n_a) if np.isfinite(vmax[j]) and not shown[j]})
    if off:
        handles.append(Line2D([], [], ls="none", label=f"speed limits {', '.join(off)} rad/s\n(off the scale)"))
    _legend_outside(ax_v, handles=handles, fontsize="small")
    if len(t) > 1:
        ax_v.set_xlim(t[0], t[-1])
    if n_a == 0:
        for ax in (ax_q, ax_v):
            ax.text(0.5, 0.5, "no arm joints ($n_a$ = 0)", transform=ax.transAxes, ha="center", va="center")
    if title:
        fig.suptitle(title)
    return fig


def plot_joints(
    log: SimulationLog,
    path: Path,
    title: str,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_max: np.ndarray,
    figsize: tuple[float, float] = (9.0, 6.0),
    dpi: float = 120,
) -> Path:
    """Saves arm joint positions and speeds with their limits dashed.

    Args:
        log: The run.
        path: Output image file (format from its suffix); parents are created.
        title: Figure title.
        q_lower: Lower joint limits [rad], shape (n_a,).
        q_upper: Upper joint limits [rad], shape (n_a,).
        v_max: Joint speed limits [rad/s], shape (n_a,).
        figsize: Figure size [inch]; a PNG is ``figsize * dpi`` pixels.
        dpi: Resolution [pixel/inch].

    Returns:
        ``path``.
    """
    return _save(build_joints_figure(log, q_lower, q_upper, v_max, title, figsize, dpi), path)
