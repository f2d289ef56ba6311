"""Time-series plots of a run: tracking error and torques (paper Fig. 5/7), pitch and η_u.

Matplotlib is imported lazily, inside the functions; figures are plain
:class:`matplotlib.figure.Figure` objects on an Agg canvas (no pyplot state). Each ``plot_*``
function has a ``build_*`` twin that returns the figure unsaved (for tests or further editing).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wipmpc.log import SimulationLog

N_WHEELS = 2
LIMIT_STYLE: dict[str, Any] = {"ls": "--", "lw": 1.0, "alpha": 0.8}


def _new_figure(figsize: tuple[float, float], dpi: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=fig.dpi)
    fig.clear()
    return path


def _legend_outside(ax: Axes, **kwargs: object) -> None:
    """Legend to the right of the axes, so it never hides data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def _torque_panel(
    ax: Axes,
    t: np.ndarray,
    tau: np.ndarray,
    limits: np.ndarray,
    names: list[str],
    ylabel: str,
) -> None:
    """One line per actuator, with its ±limit dashed in the same colour."""
    from matplotlib.lines import Line2D

    for j, name in enumerate(names):
        ax.plot(t, tau[:, j], color=f"C{j % 10}", lw=1.4, label=name)
    # Actuators sharing a limit value share its line, dashed in alternating colours.
    groups: dict[float, list[int]] = {}
    for j in range(len(names)):
        lim = float(limits[j])
        if np.isfinite(lim) and lim > 0:
            groups.setdefault(round(lim, 9), []).append(j)
    any_limit = bool(groups)
    dash = 5.0
    for lim, members in groups.items():
        g = len(members)
        for n, j in enumerate(members):
            style: dict[str, Any] = {
                "ls": (n * dash, (dash, (g - 1) * dash + 1e-9)) if g > 1 else "--",
                "lw": LIMIT_STYLE["lw"],
                "alpha": LIMIT_STYLE["alpha"],
            }
            for sign in (1.0, -1.0):
                line = ax.axhline(sign * lim, color=f"C{j % 10}", **style)
                line.set_gid(f"limit:{names[j]}")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    if any_limit:
        handles.append(Line2D([], [], color="0.3", label="±limit $\\tau_M$", **LIMIT_STYLE))
    if handles:
        _legend_outside(ax, handles=handles, fontsize="small")


def build_tracking_and_torques_figure(
    log: SimulationLog,
    title: str = "",
    figsize: tuple[float, float] = (9.0, 7.5),
    dpi: float = 120,
) -> Figure:
    """Builds the three-panel tracking/torque figure without saving it.

    Panels, sharing the time axis: ‖r_d − r‖ (top), arm torques (centre), wheel torques
    (bottom). With no arm actuators the centre panel only carries a note.

    Args:
        log: The run.
        title: Figure title.
        figsize: Figure size [inch].
        dpi: Resolution [pixel/inch].

    Returns:
        The figure; ``fig.axes`` are [error, arms, wheels].
    """
    fig = _new_figure(figsize, dpi)
    ax_err, ax_arm, ax_wheel = fig.subplots(3, 1, sharex=True)
    t = np.asarray(log.t, dtype=float)
    tau = np.asarray(log.tau, dtype=float).reshape(len(t), -1)
    limits = np.broadcast_to(np.asarray(log.tau_limit, dtype=float), (tau.shape[1],))
    names = list(log.actuator_names)
    if len(names) != tau.shape[1]:
        raise ValueError(f"{len(names)} actuator names for {tau.shape[1]} torque columns")

    err = np.linalg.norm(np.asarray(log.r_d, float) - np.asarray(log.r, float), axis=1)
    ax_err.plot(t, err, color="C0", lw=1.4, label="$\\|r_d - r\\|$")
    ax_err.set_ylabel("tracking error\n$\\|r_d - r\\|$ [m]")
    ax_err.set_ylim(bottom=0.0)
    ax_err.grid(True, alpha=0.3)
    failed = ~np.asarray(log.qp_ok, dtype=bool)
    if failed.any():
        ax_err.plot(t[failed], np.zeros(failed.sum()), "x", color="tab:red", ms=4, clip_on=False, label="QP failed")
        _legend_outside(ax_err, fontsize="small")

    n_a = tau.shape[1] - N_WHEELS
    if n_a > 0:
        _torque_panel(ax_arm, t, tau[:, N_WHEELS:], limits[N_WHEELS:], names[N_WHEELS:], "arm torque [N·m]")
    else:
        ax_arm.set_ylabel("arm torque [N·m]")
        ax_arm.grid(True, alpha=0.3)
        ax_arm.text(
            0.5, 0.5, "no arm actuators ($n_a$ = 0)", transform=ax_arm.transAxes, ha="center", va="center", color="0.4"
        )
    _torque_panel(ax_wheel, t, tau[:, :N_WHEELS], limits[:N_WHEELS], names[:N_WHEELS], "wheel torque [N·m]")
    ax_wheel.set_xlabel("time t [s]")
    if len(t) > 1:
        ax_wheel.set_xlim(t[0], t[-1])
    if title:
        fig.suptitle(title)
    return fig


def plot_tracking_and_torques(
    log: SimulationLog,
    path: Path,
    title: str,
    figsize: tuple[float, float] = (9.0, 7.5),
    dpi: float = 120,
) -> Path:
    """Saves the paper's Fig. 5/7 layout: tracking error, arm torques, wheel torques.

    Args:
        log: The run.
        path: Output image file (format from its suffix); parents are created.
        title: Figure title.
        figsize: Figure size [inch]; a PNG is ``figsize * dpi`` pixels.
        dpi: Resolution [pixel/inch].

    Returns:
        ``path``.
    """
    return _save(build_tracking_and_torques_figure(log, title, figsize, dpi), path)


def build_pitch_figure(
    log: SimulationLog,
    title: str = "",
    figsize: tuple[float, float] = (9.0, 5.5),
    dpi: float = 120,
) -> Figure:
    """Builds the two-panel pitch figure without saving it.

    Args:
        log: The run.
        title: Figure title.
        figsize: Figure size [inch].
        dpi: Resolution [pixel/inch].

    Returns:
        The figure; ``fig.axes`` are [pitch, η_u].
    """
    fig = _new_figure(figsize, dpi)
    ax_phi, ax_eta = fig.subplots(2, 1, sharex=True)
    t = np.asarray(log.t, dtype=float)
    q = np.asarray(log.q, dtype=float)
    ax_phi.plot(t, q[:, 3], color="C0", lw=1.4, label="pitch $\\varphi$")
    ax_phi.plot(t, log.phi_star, color="k", ls="--", lw=1.2, label="equilibrium $\\varphi^*$")
    ax_phi.set_ylabel("pitch [rad]")
    ax_phi.grid(True, alpha=0.3)
    _legend_outside(ax_phi, fontsize="small")

    ax_eta.plot(t, log.eta_u, color="C1", lw=1.4, label="$\\eta_u$")
    ax_eta.plot(t, log.eta_u_target, color="k", ls="--", lw=1.2, label="target of (13)\n$-f_u^*/\\lambda_u^*$")
    ax_eta.set_ylabel("unstable component\n$\\eta_u$ [rad/s]")
    ax_eta.set_xlabel("time t [s]")
    ax_eta.grid(True, alpha=0.3)
    _legend_outside(ax_eta, fontsize="small")
    if len(t) > 1:
        ax_eta.set_xlim(t[0], t[-1])
    if title:
        fig.suptitle(title)
    return fig


def plot_pitch(
    log: SimulationLog,
    path: Path,
    title: str,
    figsize: tuple[float, float] = (9.0, 5.5),
    dpi: float = 120,
) -> Path:
    """Saves pitch φ with φ* (dashed), and η_u with its terminal target (dashed).

    Args:
        log: The run.
        path: Output image file (format from its suffix); parents are created.
        title: Figure title.
        figsize: Figure size [inch]; a PNG is ``figsize * dpi`` pixels.
        dpi: Resolution [pixel/inch].

    Returns:
        ``path``.
    """
    return _save(build_pitch_figure(log, title, figsize, dpi), path)
