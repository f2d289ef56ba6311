"""``wipmpc run`` and ``wipmpc list``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from wipmpc.cli.choices import RegistryChoice, plant_choice
from wipmpc.errors import ConfigError
from wipmpc.scenarios.checks import MAX_STEPS

if TYPE_CHECKING:
    from wipmpc.summary import Summary


class _Progress:
    """Progress of a run: a tqdm bar on a terminal; off a terminal a line every ``every_s`` of wall time.

    Call :meth:`update` with (step, steps) after each control step; nothing when quiet.
    """

    def __init__(self, desc: str, quiet: bool, every_s: float = 10.0) -> None:
        self.desc, self.quiet, self.every_s = desc, quiet, every_s
        self.bar: Any = None
        self.next_line = 0.0

    def __enter__(self) -> _Progress:
        import sys
        import time

        self.next_line = time.monotonic() + self.every_s
        if not self.quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(desc=self.desc, unit="step", leave=False, dynamic_ncols=True)
        return self

    def update(self, k: int, steps: int) -> None:
        if self.quiet:
            return
        if self.bar is not None:
            if self.bar.total is None:
                self.bar.total = steps + 1
            self.bar.update(1)
            return
        import time

        now = time.monotonic()
        if now >= self.next_line:
            self.next_line = now + self.every_s
            click.echo(f"{self.desc}: step {k}/{steps} ({100 * k / max(steps, 1):.0f} %)", err=True)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def format_summary(summary: Summary, out: Path | None = None) -> str:
    """A few lines for the terminal (``n/a`` for what the run did not measure)."""
    from wipmpc.criterion import Criterion

    s, e, tq, v = summary, summary.tracking_error_m, summary.torque_nm, summary.criterion

    def mm(x: float) -> str:
        return "n/a" if x is None or not math.isfinite(x) else f"{1e3 * x:.1f} mm"

    def ms(x: float) -> str:
        return "n/a" if not math.isfinite(x) else f"{x:.2f} ms"

    lines = [
        f"{s.scenario}: {s.status.upper()}" + (f" ({s.message})" if s.message else ""),
        f"  criterion {Criterion(v.kind, v.bound).describe()}: {'met' if v.met else 'NOT met'}; "
        f"wheel torques alternate on {100 * tq.alternating_share:.1f} % of the steps",
        f"  simulated {s.sim_time_s:.2f} s on the {s.plant} plant, stability constraint "
        f"{'on' if s.stability_constraint else 'off'}, solver {s.solver}, "
        f"N = {s.horizon} stages of {1e3 * s.stage_dt_s:.0f} ms "
        f"(preview {s.horizon * s.stage_dt_s:.2f} s), {s.formulation} QP, "
        f"{s.simulation_wall_s:.2f} s wall"
        + (f", known latency {s.latency_steps} steps compensated" if s.latency_steps else "")
        + _identified_latency(s)
        + (", controller on the plant's own model (an oracle)" if _oracle(s) else ""),
        f"  tracking error after {s.transient_s:.1f} s: RMS {mm(e.rms_after_transient)}, "
        f"max {mm(e.max_after_transient)}, final {mm(e.final)}",
    ]
    if s.static_load is not None:
        lines.append(
            f"  least static load of the path ℓ = {s.static_load:.2f}: "
            + (
                "no posture holds its worst point within the torque limits"
                if s.static_load >= 1.0
                else f"postures exist that hold each point at rest with {100 * (1 - s.static_load):.0f} % of a limit"
                " to spare"
            )
        )
    held = (s.joint_stops or {}).get("held_s") or {}
    if held:
        lines.append(
            "  arm joints held on their stops (the stop carrying their load): "
            + ", ".join(f"{name} {seconds:.1f} s" for name, seconds in held.items())
        )
    if s.out_of_reach is not None:
        r = s.out_of_reach
        lines.append(
            f"  the path leaves the arm's reach at t = {r['t_s']:.2f} s: no posture puts the task's point at "
            f"({', '.join(f'{x:.3f}' for x in r['target_m'])}) m (the closest found stays "
            f"{1e3 * r['reach_error_m']:.0f} mm off)"
        )
    if s.way_load is not None:
        lines.append(
            f"  least load of a way onto the path ℓ_way = {s.way_load:.2f}: "
            + (
                "no posture-by-posture way from the start onto the path stays within the torque limits"
                " (the forearm's horizontal); only a swing gets there"
                if s.way_load >= 1.0
                else "a way at rest from the start onto the path exists with "
                f"{100 * (1 - s.way_load):.0f} % of a limit to spare"
            )
        )
    if tq.max_abs:
        worst = max(range(len(tq.limit)), key=lambda i: tq.max_abs[i] / tq.limit[i])
        lines.append(
            f"  torques: highest share of limit {tq.max_abs[worst]:.2f}/{tq.limit[worst]:.1f} N·m "
            f"({tq.actuators[worst]}), limit violations {s.torque_limit_violations}"
        )
    jl = s.joint_limits
    if jl.get("joints"):
        worst_j = max(range(len(jl["joints"])), key=lambda j: jl["max_excursion_rad"][j])
        lines.append(
            f"  joint limits ({'enforced' if jl['enforced'] else 'not enforced'}): largest excursion "
            f"{jl['max_excursion_rad'][worst_j]:.4f} rad ({jl['joints'][worst_j]}), "
            f"violations: {', '.join(jl['violations']) or 'none'}"
        )
    m = s.mpc_ms
    lines.append(
        f"  controller step: median {ms(m.median)}, p99 {ms(m.p99)}, max {ms(m.max)}; QP failures {s.qp_failures}, "
        f"over budget {s.overruns}"
    )
    if s.preparation_ms is not None:
        p = s.preparation_ms
        lines.append(f"  (the step's feedback; prepare() between steps: median {ms(p.median)}, p99 {ms(p.p99)})")
    pushes = (s.disturbances or {}).get("pushes")
    if pushes:
        lines.append(
            "  pushes: "
            + ", ".join(
                f"{p['force_n']:.1f} N {p['direction']} on {p['body']} at {p['time_s']:.2f} s "
                f"for {p['duration_s']:.3f} s ({p['impulse_ns']:.2f} N·s)"
                for p in pushes
            )
        )
    lost = (s.disturbances or {}).get("measurements_lost")
    if lost:
        bridged = s.disturbances.get("measurements_bridged", 0)
        lines.append(f"  measurements lost: {lost}, of which {bridged} bridged by the controller's prediction")
    if out is not None:
        lines.append(f"  results in {out}/")
    return "\n".join(lines)


def _oracle(s: Summary) -> bool:
    """Whether the run's controller had the plant's own model (``[mpc] controller_model = "plant"``)."""
    return ((s.disturbances or {}).get("model") or {}).get("controller_model") == "plant"


def _identified_latency(s: Summary) -> str:
    """The run line's note of the latency the estimator identified (d̂ > 0), else the empty string."""
    found = (s.disturbance_estimate or {}).get("delay_steps")
    if not found or not found.get("final"):
        return ""
    return f", latency identified: {found['final']} steps (from {found['settled_s']:.2f} s)"


EXIT_STATUS_HELP = (
    "Exit status: 0 ok (criterion met), 3 off-track (balanced, criterion not met), 4 fell, 1 failed, "
    "2 bad input, 130/143 interrupted by SIGINT/SIGTERM (the results so far are written)."
)


def option_label(key: str) -> str:
    """The command-line option of a :func:`wipmpc.run.run_scenario` keyword, for error messages."""
    return {
        "stability_constraint": "--no-stability-constraint",
        "payload_kg": "--payload",
        "payload_frame": "--payload",
        "delay_steps": "--delay",
        "latency_steps": "--latency",
        "pushes": "--push",
    }.get(key, "--" + key.replace("_", "-"))


@click.command(epilog=EXIT_STATUS_HELP)
@click.argument("scenario")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Output folder [default: out/SCENARIO].")
@click.option("--no-stability-constraint", is_flag=True, help="Drop the stability constraint (13): the ablation.")
@click.option("--solver", help="QP backend (see `wipmpc list`).")
@click.option("--duration", type=float, help="Simulated time [s].")
@click.option("--horizon", type=int, help="MPC horizon N (prediction stages).")
@click.option(
    "--stage-dt",
    type=float,
    help="Length δ_p of a prediction stage [s], ≥ δ: the plan previews N δ_p [default: the scenario's "
    "[mpc] stage_dt, else δ].",
)
@click.option("--transient", type=float, help="Time excluded from the tracking metrics [s] (< the duration).")
@click.option("--max-steps", type=int, help=f"Largest number of control steps a run may take [default: {MAX_STEPS}].")
@click.option(
    "--criterion",
    metavar="KIND:BOUND",
    help="Acceptance criterion: rms:M (RMS after the transient ≤ M metres), final:M, limits:RAD.",
)
@click.option("--plant", type=plant_choice(), help="Physics behind the simulation.")
@click.option(
    "--formulation",
    type=click.Choice(["condensed", "sparse"]),
    help="QP formulation [default: the scenario's]; sparse uses piqp unless --solver (or the scenario) names another.",
)
@click.option("--video", is_flag=True, help="Also write animation.mp4.")
@click.option(
    "--prepare/--no-prepare",
    default=None,
    help="Call the controller's prepare() between steps, as a real-time loop does while it waits for the "
    "next state: the same torques, each step's feedback shorter [default: the scenario's [simulation] prepare].",
)
@click.option(
    "--estimator/--no-estimator", default=None, help="Disturbance estimation (offset-free) [default: the scenario's]."
)
@click.option(
    "--adaptation/--no-adaptation",
    default=None,
    help="Online estimate of the body's mass and CoM, hand payloads and a mass scale, with the "
    "estimator [default: the scenario's].",
)
@click.option(
    "--friction-estimate/--no-friction-estimate",
    default=None,
    help="The estimator also estimates a damping and a Coulomb friction per actuated joint "
    "[default: the scenario's [estimator] friction].",
)
@click.option(
    "--identify-latency/--no-identify-latency",
    default=None,
    help="Identify a measurement latency the controller is not told (--latency 0) from the estimator's "
    "residuals [default: the scenario's [estimator] identify_delay].",
)
@click.option(
    "--velocity-noise",
    type=float,
    default=None,
    metavar="SIGMA",
    help="The sensor's velocity noise σ_ν, known to the estimator: its R follows from it "
    "[default: the scenario's [estimator] velocity_noise].",
)
@click.option(
    "--observer/--no-observer",
    default=None,
    help="Filter the measured ν with the model (a Kalman filter on (ν, w), its σ_ν from --velocity-noise) "
    "and plan from the filtered ν̂ [default: the scenario's [estimator] observer].",
)
@click.option("--no-plots", is_flag=True, help="Write the data only (summary, time series).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or summary.")
@click.option(
    "--push",
    "pushes",
    multiple=True,
    metavar="TIME:FORCE_N:DURATION_S[:BODY[:DIRECTION]]",
    help="A push (repeatable): FORCE_N signed (+ forward, - backward of the initial heading) or FX,FY "
    "in world; BODY a frame/link, a hand label or body (the root link) [body]; DIRECTION forward/backward/left/right.",
)
@click.option("--payload", metavar="KG[:FRAME]", help="Mass in a hand [right] that the controller does not know.")
@click.option("--mass-scale", type=float, help="Plant link masses = this x the controller's.")
@click.option("--inertia-scale", type=float, help="Plant link inertias = this x the controller's.")
@click.option("--com-offset", metavar="X,Y,Z", help="Shift of the plant's body centre of mass [m], body frame.")
@click.option("--wheel-radius-scale", type=float, help="Plant wheel radius = this x the controller's.")
@click.option("--friction-scale", type=float, help="Plant joint damping and friction = this x the URDF's.")
@click.option(
    "--joint-friction",
    metavar="DAMPING,COULOMB[,ARM_DAMPING,ARM_COULOMB]",
    help="Joint friction the plant adds to the URDF's and the controller does not know: viscous "
    "[N·m·s/rad] and Coulomb [N·m] on each wheel, then on each arm joint [0].",
)
@click.option(
    "--urdf-friction",
    metavar="DAMPING,COULOMB[,ARM_DAMPING,ARM_COULOMB]",
    help="Joint friction written into a copy of the robot's URDF (<dynamics>): both plants apply it and "
    "the controller models it. Viscous [N·m·s/rad] and Coulomb [N·m] on each wheel, then on each arm joint [0].",
)
@click.option(
    "--noise",
    metavar="SCALE|Q,../NU,..",
    help="Sensor noise: a scale of the default standard deviations, "
    "or per-component standard deviations of q and ν separated by '/'.",
)
@click.option("--delay", type=int, metavar="STEPS", help="Measurement delay in control steps.")
@click.option(
    "--dropout",
    type=float,
    metavar="P",
    help="Chance that a step's measurement is lost (the controller gets NaN and bridges it with its "
    "prediction, [mpc] dropout_steps at most in a row).",
)
@click.option("--seed", type=int, help="Seed of the sensor-noise generator.")
@click.option(
    "--latency",
    type=int,
    metavar="STEPS",
    help="The measurement latency the controller knows, in control steps: it predicts each measured "
    "state forward through the torques it applied since [default: the scenario's [mpc] latency_steps].",
)
@click.option(
    "--joint-stops/--no-joint-stops",
    default=None,
    help="The arm joints' URDF limits are mechanical stops that carry load: a joint its motor holds on a stop "
    "at its most is kept there in the plan [default: the scenario's [mpc] joint_stops; unset: on with MuJoCo].",
)
@click.option(
    "--controller-model",
    type=RegistryChoice("wipmpc.scenarios.schema", "CONTROLLER_MODELS"),  # read on use: the CLI imports stay light
    help="The controller's model: the robot file's (nominal), or the plant's own with this run's mismatch, "
    "payload and joint friction (plant: an oracle; a run that fails with it fails for another reason than "
    "the model error) [default: the scenario's [mpc] controller_model].",
)
def run(
    scenario: str,
    out: Path | None,
    no_stability_constraint: bool,
    solver: str | None,
    duration: float | None,
    horizon: int | None,
    stage_dt: float | None,
    transient: float | None,
    criterion: str | None,
    max_steps: int | None,
    plant: str | None,
    formulation: str | None,
    video: bool,
    prepare: bool | None,
    estimator: bool | None,
    adaptation: bool | None,
    friction_estimate: bool | None,
    identify_latency: bool | None,
    velocity_noise: float | None,
    observer: bool | None,
    no_plots: bool,
    quiet: bool,
    latency: int | None,
    controller_model: str | None,
    joint_stops: bool | None,
    urdf_friction: str | None,
    **disturbance_options: object,
) -> None:
    """Simulate SCENARIO (a built-in name or a .toml file) and write results and plots."""
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ConfigError("--duration", f"must be > 0, got {duration}")
    if horizon is not None and not 1 <= horizon <= 1_000_000:
        raise ConfigError("--horizon", f"must be ≥ 1 (and a QP that fits in memory), got {horizon}")
    if stage_dt is not None and not (math.isfinite(stage_dt) and stage_dt > 0):
        raise ConfigError("--stage-dt", f"must be > 0 s, got {stage_dt}")
    if transient is not None and not (math.isfinite(transient) and transient >= 0):
        raise ConfigError("--transient", f"must be ≥ 0 s, got {transient}")
    if max_steps is not None and not 1 <= max_steps <= 10**9:
        raise ConfigError("--max-steps", f"must be in [1, 1e9], got {max_steps}")
    from wipmpc.cli.disturbance_options import cli_overrides, parse_joint_friction_option
    from wipmpc.criterion import parse_criterion
    from wipmpc.run import run_scenario
    from wipmpc.scenarios.schema import load_scenario

    base = load_scenario(scenario)
    stable = not no_stability_constraint and base.mpc.stability_constraint
    out = out or Path("out") / (base.name + ("" if stable else "-no-stability"))
    with _Progress(base.name, quiet) as bar:
        result = run_scenario(
            base,
            out=out,
            plots=not no_plots,
            video=video,
            progress=bar.update,
            handle_signals=True,
            label=option_label,
            stability_constraint=False if no_stability_constraint else None,
            solver=solver,
            duration=duration,
            horizon=horizon,
            stage_dt=stage_dt,
            transient=transient,
            max_steps=max_steps,
            criterion=None if criterion is None else parse_criterion(criterion, "--criterion"),
            plant=plant,
            formulation=formulation,
            prepare=prepare,
            estimator=estimator,
            adaptation=adaptation,
            friction_estimate=friction_estimate,
            identify_latency=identify_latency,
            velocity_noise=velocity_noise,
            observer=observer,
            latency_steps=latency,
            controller_model=controller_model,
            joint_stops=joint_stops,
            urdf_friction=None
            if urdf_friction is None
            else parse_joint_friction_option(urdf_friction, "--urdf-friction"),
            **cli_overrides(**disturbance_options),  # type: ignore[arg-type]
        )
    if not quiet:
        click.echo(format_summary(result.summary, out))
    if result.summary.exit_status:
        raise SystemExit(result.summary.exit_status)


@click.command("list")
def list_scenarios() -> None:
    """List the built-in scenarios and robots, and the registered tasks, references, plants and QP solvers."""
    from wipmpc.plants import PLANTS
    from wipmpc.references import REFERENCES
    from wipmpc.robot.description import builtin_robots
    from wipmpc.scenarios.schema import builtin_scenarios, load_scenario
    from wipmpc.solvers.registry import available_solvers
    from wipmpc.tasks import TASKS

    click.echo("Scenarios:")
    for name in builtin_scenarios():
        click.echo(f"  {name:22s} {load_scenario(name).description}")
    click.echo("Robots:     " + ", ".join(builtin_robots()))
    click.echo("Tasks:      " + ", ".join(TASKS))
    click.echo("References: " + ", ".join(REFERENCES))
    click.echo("Plants:     " + ", ".join(PLANTS))
    click.echo("Solvers:    " + ", ".join(available_solvers()))
