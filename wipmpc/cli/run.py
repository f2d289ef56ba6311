"""``wipmpc run`` and ``wipmpc list``."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import click

from wipmpc.errors import ConfigError


def write_outputs(
    result, summary: dict, out: Path, title: str, video: bool = False, limits=None, plots: bool = True
) -> list[Path]:
    """Writes summary.json, the time series (npz and CSV) and the figures of a run into ``out``.

    ``limits`` (a :class:`~wipmpc.ismpc.state_limits.StateLimits`) adds joints.png: the arm joint
    positions and speeds with these limits dashed. ``plots`` False writes the data only.
    """
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    log = result.log
    log.save_npz(out / "timeseries.npz")
    write_csv(log, out / "timeseries.csv")
    written = [out / "summary.json", out / "timeseries.npz", out / "timeseries.csv"]
    if plots and log.t.size >= 2:
        from wipmpc.viz import plots, strobe

        written.append(plots.plot_tracking_and_torques(log, out / "tracking_torques.png", title))
        written.append(plots.plot_pitch(log, out / "pitch.png", title))
        written.append(strobe.plot_stroboscopic(log, out / "strobe.png", title))
        if "disturbance" in log.extra:
            from wipmpc.viz.estimate import plot_estimate

            written.append(plot_estimate(log, out / "estimate.png", f"{title}: disturbance estimate"))
        if limits is not None:
            from wipmpc.viz import joints

            written.append(
                joints.plot_joints(log, out / "joints.png", title, limits.q_a_lower, limits.q_a_upper, limits.v_a_max)
            )
        if video:
            from wipmpc.viz import video as vid

            written.append(vid.write_animation(log, out / "animation.mp4", title=title))
    return written


def write_csv(log, path: Path) -> None:
    """One row per control step: t, q, ν, τ, r, r_d."""
    import numpy as np

    nq, nv = log.q.shape[1], log.nu.shape[1]
    n_a = nq - 4
    q_names = ["x", "y", "theta", "phi"] + [f"q_a{i}" for i in range(n_a)]
    nu_names = ["v", "omega", "v_phi"] + [f"v_a{i}" for i in range(n_a)]
    tau_names = [f"tau_{n}" for n in log.actuator_names]
    m = log.r.shape[1]
    header = ["t", *q_names, *nu_names[:nv], *tau_names, *[f"r{i}" for i in range(m)], *[f"r_d{i}" for i in range(m)]]
    table = (
        np.column_stack([log.t, log.q, log.nu, log.tau, log.r, log.r_d]) if log.t.size else np.zeros((0, len(header)))
    )
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt="%.9g")


def run_scenario(
    scenario_name: str,
    out: Path | None,
    stability_constraint: bool | None = None,
    solver: str | None = None,
    duration: float | None = None,
    horizon: int | None = None,
    plant: str | None = None,
    video: bool = False,
    quiet: bool = False,
    formulation: str | None = None,
    plots: bool = True,
    disturbances: dict | None = None,
    estimator: bool | None = None,
) -> dict:
    """Loads, simulates, summarizes and writes one scenario; returns the summary.

    ``disturbances`` are keyword arguments of :func:`wipmpc.disturbances.with_overrides` applied
    to the scenario's ``[disturbances]``.
    """
    from wipmpc.metrics import joint_limit_summary, summarize
    from wipmpc.problem import build_problem
    from wipmpc.scenarios.schema import load_scenario
    from wipmpc.simulation import make_plant, simulate

    scenario = load_scenario(scenario_name)
    mpc = {}
    if stability_constraint is not None:
        mpc["stability_constraint"] = stability_constraint
    if solver is not None:
        mpc["solver"] = solver
    if horizon is not None:
        mpc["horizon"] = horizon
    if formulation is not None:
        mpc["formulation"] = formulation
        if formulation == "sparse" and solver is None:
            from wipmpc.solvers import sparse_solvers

            if scenario.mpc.solver not in sparse_solvers():
                mpc["solver"] = "piqp"  # the scenario's solver takes dense matrices only
    sim = {}
    if duration is not None:
        sim["duration"] = duration
    if plant is not None:
        sim["plant"] = plant
    scenario = scenario.with_overrides(mpc=mpc, simulation=sim)
    if disturbances:
        import dataclasses

        from wipmpc.disturbances import with_overrides

        scenario = dataclasses.replace(scenario, disturbances=with_overrides(scenario.disturbances, **disturbances))
    if estimator is not None:
        import dataclasses

        scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(scenario.estimator, enabled=estimator))
    problem = build_problem(scenario)
    out = out or Path("out") / (scenario.name + ("" if scenario.mpc.stability_constraint else "-no-stability"))
    steps = int(round(scenario.simulation.duration / scenario.mpc.dt))
    start = time.perf_counter()
    with _Progress(steps + 1, f"{scenario.name}", quiet) as bar:
        result = simulate(problem, plant=make_plant(problem), progress=lambda k, n: bar.update(1))
    wall = time.perf_counter() - start
    summary = summarize(result, scenario.name, scenario.simulation.transient, scenario.mpc.stability_constraint)
    summary["solver"] = scenario.mpc.solver
    summary["horizon"] = scenario.mpc.horizon
    summary["formulation"] = scenario.mpc.formulation
    summary["simulation_wall_s"] = wall
    limits = reported_limits(problem)
    summary["joint_limits"] = joint_limit_summary(
        result.log,
        list(problem.robot.actuated_names),
        limits.q_a_lower,
        limits.q_a_upper,
        limits.v_a_max,
        enforced=problem.config.state_limits is not None,
    )
    title = f"{scenario.name} ({'IS-MPC' if scenario.mpc.stability_constraint else 'no stability constraint'})"
    write_outputs(result, summary, out, title, video=video, limits=limits, plots=plots)
    summary["out"] = str(out)
    if not quiet:
        click.echo(format_summary(summary))
    return summary


def reported_limits(problem):
    """The joint and speed limits a run is measured against: the scenario's [state_limits] values
    (URDF limits unless overridden), also when the controller runs without them (``enabled = false``).
    """
    import dataclasses

    from wipmpc.problem import state_limits

    scenario = problem.scenario
    on = dataclasses.replace(scenario, state_limits=dataclasses.replace(scenario.state_limits, enabled=True))
    return state_limits(problem.robot, on)


class _Progress:
    """A tqdm bar (or nothing when quiet)."""

    def __init__(self, total: int, desc: str, quiet: bool) -> None:
        self.total, self.desc, self.quiet = total, desc, quiet

    def __enter__(self):
        if self.quiet:
            self.bar = None
            return self
        from tqdm import tqdm

        # disable=None: no bar when stderr is not a terminal (CI logs, pipes)
        self.bar = tqdm(total=self.total, desc=self.desc, unit="step", leave=False, dynamic_ncols=True, disable=None)
        return self

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def format_summary(s: dict) -> str:
    """A few lines for the terminal."""
    e = s["tracking_error_m"]

    def mm(x: float) -> str:
        return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{1e3 * x:.1f} mm"

    tq = s["torque_nm"]
    worst = max(range(len(tq["limit"])), key=lambda i: tq["max_abs"][i] / tq["limit"][i]) if tq["max_abs"] else None
    lines = [
        f"{s['scenario']}: {s['status'].upper()}" + (f" ({s['message']})" if s.get("message") else ""),
        f"  simulated {s['sim_time_s']:.2f} s on the {s['plant']} plant, stability constraint "
        f"{'on' if s['stability_constraint'] else 'off'}, solver {s.get('solver', '?')}, N = {s.get('horizon', '?')}"
        + (f", {s['formulation']} QP" if "formulation" in s else "")
        + (f", {s['simulation_wall_s']:.2f} s wall" if "simulation_wall_s" in s else ""),
        f"  tracking error after {s['transient_s']:.1f} s: RMS {mm(e['rms_after_transient'])}, "
        f"max {mm(e['max_after_transient'])}, final {mm(e['final'])}",
    ]
    if worst is not None:
        lines.append(
            f"  torques: highest share of limit {tq['max_abs'][worst]:.2f}/{tq['limit'][worst]:.1f} N·m "
            f"({tq['actuators'][worst]}), limit violations {s['torque_limit_violations']}"
        )
    jl = s.get("joint_limits")
    if jl and jl["joints"]:
        worst_j = max(range(len(jl["joints"])), key=lambda j: jl["max_excursion_rad"][j])
        lines.append(
            f"  joint limits ({'enforced' if jl['enforced'] else 'not enforced'}): largest excursion "
            f"{jl['max_excursion_rad'][worst_j]:.4f} rad ({jl['joints'][worst_j]}), "
            f"violations: {', '.join(jl['violations']) or 'none'}"
        )
    m = s["mpc_ms"]
    lines.append(
        f"  controller step: median {m['median']:.2f} ms, p99 {m['p99']:.2f} ms, max {m['max']:.2f} ms; "
        f"QP failures {s['qp_failures']}"
    )
    d = s.get("disturbances") or {}
    if d.get("pushes"):
        lines.append(
            "  pushes: "
            + ", ".join(
                f"{p['force_n']:.1f} N {p['direction']} on {p['body']} at {p['time_s']:.2f} s "
                f"for {p['duration_s']:.3f} s ({p['impulse_ns']:.2f} N·s)"
                for p in d["pushes"]
            )
        )
    if "out" in s:
        lines.append(f"  results in {s['out']}/")
    return "\n".join(lines)


@click.command()
@click.argument("scenario")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Output folder [default: out/SCENARIO].")
@click.option("--no-stability-constraint", is_flag=True, help="Drop the stability constraint (13): the ablation.")
@click.option("--solver", help="QP backend (see `wipmpc list`).")
@click.option("--duration", type=float, help="Simulated time [s].")
@click.option("--horizon", type=int, help="MPC horizon N.")
@click.option("--plant", type=click.Choice(["reduced", "mujoco"]), help="Physics behind the simulation.")
@click.option(
    "--formulation",
    type=click.Choice(["condensed", "sparse"]),
    help="QP formulation [default: the scenario's]; sparse uses piqp unless --solver (or the scenario) names another.",
)
@click.option("--video", is_flag=True, help="Also write animation.mp4.")
@click.option(
    "--estimator/--no-estimator", default=None, help="Disturbance estimation (offset-free) [default: the scenario's]."
)
@click.option("--no-plots", is_flag=True, help="Write the data only (summary, time series).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or summary.")
@click.option(
    "--push",
    "pushes",
    multiple=True,
    metavar="TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]",
    help="A push (repeatable): FORCE_N signed (+ forward, - backward of the initial heading) or FX,FY "
    "in world; BODY a frame/body or hand label [torso]; DIRECTION forward/backward/left/right.",
)
@click.option("--payload", metavar="KG[:FRAME]", help="Mass in a hand [right] that the controller does not know.")
@click.option("--mass-scale", type=float, help="Plant link masses = this x the controller's.")
@click.option("--inertia-scale", type=float, help="Plant link inertias = this x the controller's.")
@click.option("--com-offset", metavar="X,Y,Z", help="Shift of the plant's body centre of mass [m], body frame.")
@click.option("--wheel-radius-scale", type=float, help="Plant wheel radius = this x the controller's.")
@click.option("--friction-scale", type=float, help="Plant joint damping and friction = this x the URDF's.")
@click.option(
    "--noise",
    metavar="SCALE|Q,../NU,..",
    help="Sensor noise: a scale of the default standard deviations, "
    "or per-component standard deviations of q and ν separated by '/'.",
)
@click.option("--delay", type=int, metavar="STEPS", help="Measurement delay in control steps.")
@click.option("--seed", type=int, help="Seed of the sensor-noise generator.")
def run(
    scenario: str,
    out: Path | None,
    no_stability_constraint: bool,
    solver: str | None,
    duration: float | None,
    horizon: int | None,
    plant: str | None,
    formulation: str | None,
    video: bool,
    estimator: bool | None,
    no_plots: bool,
    quiet: bool,
    **disturbance_options: object,
) -> None:
    """Simulate SCENARIO (a built-in name or a .toml file) and write results and plots."""
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    if horizon is not None and horizon < 1:
        raise ConfigError("--horizon", f"must be ≥ 1, got {horizon}")
    from wipmpc.disturbances import cli_overrides

    summary = run_scenario(
        scenario,
        out,
        False if no_stability_constraint else None,
        solver,
        duration,
        horizon,
        plant,
        video,
        quiet,
        formulation=formulation,
        plots=not no_plots,
        disturbances=cli_overrides(**disturbance_options),
        estimator=estimator,
    )
    if summary["status"] == "failed":
        raise SystemExit(1)


@click.command("list")
def list_scenarios() -> None:
    """List the built-in scenarios, robots and the installed QP solvers."""
    from wipmpc.robot.description import builtin_robots
    from wipmpc.scenarios.schema import builtin_scenarios, load_scenario
    from wipmpc.solvers.registry import available_solvers

    click.echo("Scenarios:")
    for name in builtin_scenarios():
        click.echo(f"  {name:22s} {load_scenario(name).description}")
    click.echo("Robots:  " + ", ".join(builtin_robots()))
    click.echo("Solvers: " + ", ".join(available_solvers()))
