"""The horizon study's figure: time survived, tracking error and step time against N."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wipmpc.experiments.horizon import TASK_LOST_M, HorizonStudy


def plot_horizon_study(study: HorizonStudy, path: Path, dpi: float = 120) -> Path:
    """Saves time survived, tracking error and step time against N, with and without (13)."""
    from matplotlib.lines import Line2D

    from wipmpc.viz.plots import _legend_outside, _new_figure, _save

    fig = _new_figure((9.0, 7.5), dpi)
    ax_t, ax_e, ax_ms = fig.subplots(3, 1, sharex=True)
    styles = [(True, False, "C0", "o", "IS-MPC"), (False, False, "C3", "s", "no stability constraint")]
    if study.has_pitch_baseline:
        styles.append((False, True, "C2", "^", f"pitch regulation (W_pitch = {study.pitch_weight:g}), no (13)"))
    for stable, pitch, color, marker, label in styles:
        runs = [study.run(n, stable, pitch) for n in study.horizons]
        n = np.array(study.horizons, dtype=float)
        survived = np.array([r.time_survived_s for r in runs])
        ax_t.plot(n, survived, "-", color=color, marker=marker, label=label)
        fell = np.array([not r.balanced for r in runs])
        if fell.any():
            ax_t.plot(n[fell], survived[fell], "x", color="k", ms=9, mew=2, ls="none")
        rms = np.array([r.rms_error_m if r.balanced else np.nan for r in runs]) * 1e3
        ax_e.plot(n, rms, "-", color=color, marker=marker, label=label)
        med = np.array([r.step_ms_median for r in runs])
        p99 = np.array([r.step_ms_p99 for r in runs])
        ax_ms.plot(n, med, "-", color=color, marker=marker, label=f"{label}, median")
        ax_ms.plot(n, p99, ":", color=color, marker=marker, mfc="none", label=f"{label}, p99")
    ax_t.axhline(study.duration_s, color="0.5", ls="--", lw=1.0)
    ax_t.set_ylabel("time before falling\n(or run length) [s]")
    ax_t.set_ylim(0.0, study.duration_s * 1.08)
    handles, _ = ax_t.get_legend_handles_labels()
    handles.append(Line2D([], [], ls="none", marker="x", color="k", mew=2, label="fell"))
    _legend_outside(ax_t, handles=handles, fontsize="small")
    ax_e.set_ylabel(f"RMS tracking error\nafter {study.transient_s:g} s [mm]")
    ax_e.set_yscale("log")
    ax_e.axhline(1e3 * TASK_LOST_M, color="0.5", ls="--", lw=1.0)
    ax_e.text(
        study.horizons[-1],
        1e3 * TASK_LOST_M,
        "task lost above ",
        ha="right",
        va="bottom",
        fontsize="small",
        color="0.4",
    )
    _legend_outside(ax_e, fontsize="small")
    ax_ms.set_ylabel("controller step [ms]")
    ax_ms.axhline(1e3 * study.dt, color="0.5", ls="--", lw=1.0)
    ax_ms.text(study.horizons[0], 1e3 * study.dt, " δ (real time)", va="bottom", fontsize="small", color="0.4")
    ax_ms.set_yscale("log")
    ax_ms.set_xlabel("horizon N [samples]")
    _legend_outside(ax_ms, fontsize="small")
    for ax in (ax_t, ax_e, ax_ms):
        ax.grid(True, alpha=0.3)
    ax_ms.set_xticks(list(study.horizons))
    fig.suptitle(f"Horizon study: {study.scenario}")
    return _save(fig, path)
