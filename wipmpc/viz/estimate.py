"""The disturbance estimate ŵ over a run (:mod:`wipmpc.ismpc.estimator`), against the true mismatch.

Two panels: the pitch moment about the axle nᵀw (what tilts φ*; no torque can cancel it) and the
actuated entries (v [N], ω and v_a [N·m]). The true generalized force the model missed, when
known (the reduced plant on a perturbed robot: :func:`wipmpc.robustness.true_disturbance`),
is drawn dashed in the same colour. With the friction estimate (``[estimator] friction``) a second
figure draws each actuated joint's estimated damping and Coulomb friction against what the plant
applies (:func:`plot_friction_estimate`).

Matplotlib is imported lazily (through :mod:`wipmpc.viz.plots`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wipmpc.viz.plots import _legend_outside, _new_figure, _save

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wipmpc.log import SimulationLog


def _finish_panel(ax: Axes, label: str) -> None:
    """The y label, a light grid and the legend outside, as every panel of this module has them."""
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    _legend_outside(ax, fontsize="small")


def build_estimate_figure(
    log: SimulationLog,
    title: str,
    true: np.ndarray | None = None,
    names: list[str] | None = None,
    dpi: float = 110,
) -> Figure:
    """The figure of :func:`plot_estimate`.

    Args:
        log: A run whose ``extra["disturbance"]`` holds ŵ per step, shape (T, nv).
        title: Figure title.
        true: The true w per step, same shape, or None.
        names: Labels of the ν entries (default v, ω, v_φ, v_a0, ...).
        dpi: Resolution.
    """
    w = np.asarray(log.extra["disturbance"], dtype=float)
    t = np.asarray(log.t, dtype=float)[: w.shape[0]]
    nv = w.shape[1]
    names = names or ["v", "ω", "v_φ"] + [f"v_a{k}" for k in range(nv - 3)]
    fig = _new_figure((9.0, 6.0), dpi)
    axes = fig.subplots(2, 1, sharex=True)
    fig.suptitle(title)
    panels = ((axes[0], [2], "pitch entry ŵ_φ [N·m]"), (axes[1], [0, 1, *range(3, nv)], "actuated entries [N, N·m]"))
    for ax, idx, label in panels:
        for j in idx:
            (line,) = ax.plot(t, w[:, j], lw=1.2, label=f"ŵ {names[j]}")
            if true is not None:
                ax.plot(
                    t[: len(true)],
                    np.asarray(true)[: len(t), j],
                    ls="--",
                    lw=1.0,
                    color=line.get_color(),
                    label=f"true {names[j]}",
                )
        _finish_panel(ax, label)
    axes[1].set_xlabel("t [s]")
    return fig


def plot_estimate(
    log: SimulationLog, path: Path, title: str, true: np.ndarray | None = None, names: list[str] | None = None
) -> Path:
    """Writes the estimate-over-time figure (PNG) to ``path`` and returns it."""
    return _save(build_estimate_figure(log, title, true, names), path)


def build_friction_figure(
    log: SimulationLog, title: str, plant: dict[str, dict[str, float]] | None = None, dpi: float = 110
) -> Figure:
    """The figure of :func:`plot_friction_estimate`.

    Args:
        log: A run whose ``extra["friction"]`` holds the estimated (damping, Coulomb) per actuated
            joint per step, shape (T, 2, n_u), and ``extra["friction_joints"]`` their names.
        title: Figure title.
        plant: {joint: {"damping": b, "friction": τ_c}} of the plant (summary.json's
            ``disturbances.model.plant_joint_friction``), drawn dashed; None or a joint missing: not drawn.
        dpi: Resolution.
    """
    f = np.asarray(log.extra["friction"], dtype=float)
    names = [str(n) for n in log.extra["friction_joints"]]
    t = np.asarray(log.t, dtype=float)[: f.shape[0]]
    fig = _new_figure((9.0, 6.0), dpi)
    axes = fig.subplots(2, 1, sharex=True)
    fig.suptitle(title)
    panels = ((axes[0], 0, "damping", "damping b [N·m·s/rad]"), (axes[1], 1, "friction", "Coulomb τ_c [N·m]"))
    for ax, row, key, label in panels:
        for j, name in enumerate(names):
            (line,) = ax.plot(t, f[:, row, j], lw=1.2, label=f"estimate {name}")
            true = (plant or {}).get(name)
            if true is not None:
                ax.axhline(true[key], ls="--", lw=1.0, color=line.get_color(), label=f"plant {name}")
        _finish_panel(ax, label)
    axes[1].set_xlabel("t [s]")
    return fig


def plot_friction_estimate(
    log: SimulationLog, path: Path, title: str, plant: dict[str, dict[str, float]] | None = None
) -> Path:
    """Writes the friction-estimate figure (PNG) to ``path`` and returns it."""
    return _save(build_friction_figure(log, title, plant), path)
