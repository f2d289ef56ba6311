"""The files of a run: summary.json, the time series (npz, CSV) and the figures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wipmpc.log import SimulationLog

if TYPE_CHECKING:
    from wipmpc.run import RunResult


def write_outputs(run: RunResult, out: Path, plots: bool = True, video: bool = False) -> list[Path]:
    """Writes summary.json, timeseries.npz, timeseries.csv and (``plots``) the figures into ``out``.

    The data files come first, so a failure while plotting keeps them. joints.png shows the arm
    joints with the limits the run was measured against.
    """
    from wipmpc.problem import measured_limits

    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(run.summary.to_json())
    log = run.log
    log.save_npz(out / "timeseries.npz")
    write_csv(log, out / "timeseries.csv")
    written = [out / "summary.json", out / "timeseries.npz", out / "timeseries.csv"]
    if not plots or log.t.size < 2:
        return written
    from wipmpc.viz import joints, strobe
    from wipmpc.viz import plots as figures

    scenario = run.scenario
    title = f"{scenario.name} ({'IS-MPC' if scenario.mpc.stability_constraint else 'no stability constraint'})"
    written.append(figures.plot_tracking_and_torques(log, out / "tracking_torques.png", title))
    written.append(figures.plot_pitch(log, out / "pitch.png", title))
    written.append(strobe.plot_stroboscopic(log, out / "strobe.png", title))
    if "disturbance" in log.extra:
        from wipmpc.viz.estimate import plot_estimate

        written.append(plot_estimate(log, out / "estimate.png", f"{title}: disturbance estimate"))
    if "friction" in log.extra:
        from wipmpc.viz.estimate import plot_friction_estimate

        plant = run.simulation.disturbances.get("model", {}).get("plant_joint_friction")
        written.append(plot_friction_estimate(log, out / "friction.png", f"{title}: friction estimate", plant))
    limits = measured_limits(run.problem.robot, run.problem.scenario)
    written.append(
        joints.plot_joints(log, out / "joints.png", title, limits.q_a_lower, limits.q_a_upper, limits.v_a_max)
    )
    if video:
        from wipmpc.viz import video as animation

        written.append(animation.write_animation(log, out / "animation.mp4", title=title))
    return written


def write_csv(log: SimulationLog, path: Path) -> None:
    """One row per control step: t, q, ν, τ, r, r_d."""
    nq, nv = log.q.shape[1], log.nu.shape[1]
    n_a = nq - 4
    arm = list(log.actuator_names[2:]) if len(log.actuator_names) == 2 + n_a else [f"a{i}" for i in range(n_a)]
    q_names = ["x", "y", "theta", "phi"] + [f"q_{name}" for name in arm]  # by joint, as the torques
    nu_names = ["v", "omega", "v_phi"] + [f"v_{name}" for name in arm]
    tau_names = [f"tau_{n}" for n in log.actuator_names]
    m = log.r.shape[1]
    header = ["t", *q_names, *nu_names[:nv], *tau_names, *[f"r{i}" for i in range(m)], *[f"r_d{i}" for i in range(m)]]
    table = (
        np.column_stack([log.t, log.q, log.nu, log.tau, log.r, log.r_d]) if log.t.size else np.zeros((0, len(header)))
    )
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt="%.9g")
