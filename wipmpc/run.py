"""Run a scenario from the library: ``run_scenario(scenario, **overrides) -> RunResult``.

This is the one pipeline every front end uses (the CLI, the report, the studies, the campaigns):

    scenario (name, path or Scenario) + overrides -> Problem -> plant -> closed loop
    -> Summary (status judged against the scenario's criterion) -> files (optional)

Overrides are the command line's options as keyword arguments: ``duration``, ``transient``,
``horizon``, ``dt``, ``stage_dt`` (δ_p of a prediction stage), ``solver``, ``formulation``,
``stability_constraint``, ``W_pitch``, ``plant``,
``fall_pitch``, ``max_steps``, ``prepare`` (the loop calls the controller's ``prepare()`` between
steps, :mod:`wipmpc.ismpc.preparation`), ``latency_steps`` (the known latency, :mod:`wipmpc.ismpc.latency`),
``controller_model`` ("plant": the controller gets the plant's own model, :func:`wipmpc.problem.plant_model`),
``joint_stops`` (the arm limits carry load, :mod:`wipmpc.ismpc.joint_stops`; unset: on with MuJoCo),
``criterion`` (a :class:`~wipmpc.criterion.Criterion`), ``estimator`` (on/off), ``observer`` (the
estimator's state observer on/off, :mod:`wipmpc.ismpc.observer`), ``adaptation``
(the estimator's inertial-parameter adaptation on/off), ``velocity_noise`` (the sensor's σ_ν, known
to the estimator), ``identify_latency`` (an untold latency identified on/off, ``[estimator]
identify_delay``), ``friction_estimate`` (the estimator's
joint damping and Coulomb friction terms on/off, ``[estimator] friction``) and the disturbances
``pushes``, ``payload_kg``, ``payload_frame``, ``mass_scale``, ``inertia_scale``, ``com_offset``,
``wheel_radius_scale``, ``friction_scale``, the plant's extra joint friction ``wheel_damping``,
``wheel_friction``, ``arm_damping``, ``arm_friction``, ``noise``, ``delay_steps``, ``seed``.
``urdf_friction`` (same keys as the plant's extra friction) writes the joint friction into a copy of
the robot's URDF instead: both plants apply it and the controller models it (:func:`with_urdf_friction`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wipmpc.errors import ConfigError, UnknownNameError
from wipmpc.log import SimulationLog
from wipmpc.problem import Problem, build_problem
from wipmpc.scenarios.schema import Scenario, load_scenario
from wipmpc.simulation import SimulationResult, make_plant, simulate
from wipmpc.summary import Summary

#: Overrides of scenario fields: keyword -> (section, field).
SCENARIO_OVERRIDES = {
    "horizon": ("mpc", "horizon"),
    "dt": ("mpc", "dt"),
    "stage_dt": ("mpc", "stage_dt"),
    "solver": ("mpc", "solver"),
    "formulation": ("mpc", "formulation"),
    "stability_constraint": ("mpc", "stability_constraint"),
    "W_pitch": ("mpc", "W_pitch"),
    "latency_steps": ("mpc", "latency_steps"),
    "controller_model": ("mpc", "controller_model"),
    "joint_stops": ("mpc", "joint_stops"),
    "duration": ("simulation", "duration"),
    "transient": ("simulation", "transient"),
    "plant": ("simulation", "plant"),
    "fall_pitch": ("simulation", "fall_pitch"),
    "max_steps": ("simulation", "max_steps"),
    "prepare": ("simulation", "prepare"),
}
#: Where a disturbance override lands in the scenario (for messages that name the option).
_DISTURBANCE_KEYS = {
    "delay_steps": "disturbances.delay_steps",
    "dropout": "disturbances.dropout",
    "noise": "disturbances.noise",
    "payload_kg": "disturbances.payload.frame",
}
#: Overrides of the disturbances (keywords of :func:`wipmpc.disturbances.with_overrides`).
DISTURBANCE_OVERRIDES = (
    "pushes",
    "payload_kg",
    "payload_frame",
    "mass_scale",
    "inertia_scale",
    "com_offset",
    "wheel_radius_scale",
    "friction_scale",
    "wheel_damping",
    "wheel_friction",
    "arm_damping",
    "arm_friction",
    "noise",
    "delay_steps",
    "dropout",
    "seed",
)


@dataclass
class RunResult:
    """A finished run.

    Attributes:
        scenario: The scenario as run (overrides applied).
        problem: Robot, task, reference and controller configuration.
        simulation: The closed loop's log and how it ended.
        summary: What it showed (``summary.to_dict()`` is summary.json).
        out: The folder written, or None.
        written: The files written.
    """

    scenario: Scenario
    problem: Problem
    simulation: SimulationResult
    summary: Summary
    out: Path | None = None
    written: list[Path] = field(default_factory=list)

    @property
    def log(self) -> SimulationLog:
        """The time series."""
        return self.simulation.log

    @property
    def status(self) -> str:
        """The summary's status."""
        return self.summary.status


def apply_overrides(scenario: Scenario, label: Callable[[str], str] | None = None, **overrides: Any) -> Scenario:
    """``scenario`` with the given overrides (keywords of :func:`run_scenario`); None values are skipped.

    Args:
        scenario: The scenario.
        label: The command-line option of each override (the CLI's): recorded in
            ``scenario.origins`` so that range errors name the option, not the file. None: the
            overrides are the library caller's (e.g. a run shortened below its transient is fine).
        **overrides: See the module docstring.

    Raises:
        ConfigError: An unknown keyword or an invalid value.
    """
    from wipmpc.disturbances import with_overrides
    from wipmpc.solvers import sparse_solvers

    given = {k: v for k, v in overrides.items() if v is not None}
    estimator_keys = {"estimator", "adaptation", "friction_estimate", "velocity_noise", "observer", "identify_latency"}
    valid = {*SCENARIO_OVERRIDES, *DISTURBANCE_OVERRIDES, "criterion", *estimator_keys}
    unknown = sorted(set(given) - valid)
    if unknown:
        raise UnknownNameError("override", unknown[0], sorted(valid))
    for key in ("estimator", "adaptation", "friction_estimate", "identify_latency", "observer", "joint_stops"):
        if key in given and not isinstance(given[key], (bool, np.bool_)):  # "no" is truthy
            where = key if label is None else label(key)
            raise ConfigError(where, f"must be True or False, got {given[key]!r}")
    sections: dict[str, dict[str, Any]] = {"mpc": {}, "simulation": {}}
    for key, value in given.items():
        if key in SCENARIO_OVERRIDES:
            section, name = SCENARIO_OVERRIDES[key]
            sections[section][name] = value
    implied_solver = (
        given.get("formulation") == "sparse" and "solver" not in given and scenario.mpc.solver not in sparse_solvers()
    )
    if implied_solver:
        sections["mpc"]["solver"] = "piqp"  # the scenario's solver takes dense matrices only
    scenario = scenario.with_overrides(**sections)
    if label is not None:
        origins = {".".join(SCENARIO_OVERRIDES[k]): label(k) for k in given if k in SCENARIO_OVERRIDES}
        origins.update({_DISTURBANCE_KEYS[k]: label(k) for k in given if k in _DISTURBANCE_KEYS})
        if implied_solver:
            origins["mpc.solver"] = label("formulation")
        scenario = dataclasses.replace(scenario, origins={**scenario.origins, **origins})
    if "criterion" in given:
        scenario = dataclasses.replace(scenario, criterion=given["criterion"])
    if "estimator" in given:  # on/off; the [estimator] section's other settings stay
        estimator = dataclasses.replace(scenario.estimator, enabled=bool(given["estimator"]))
        scenario = dataclasses.replace(scenario, estimator=estimator)
    if "adaptation" in given:  # on/off; the [estimator.adaptation] section's other settings stay
        adaptation = dataclasses.replace(scenario.estimator.adaptation, enabled=bool(given["adaptation"]))
        scenario = dataclasses.replace(
            scenario, estimator=dataclasses.replace(scenario.estimator, adaptation=adaptation)
        )
    if "friction_estimate" in given:  # the estimator's Δb, Δτ_c per actuated joint ([estimator] friction)
        estimator = dataclasses.replace(scenario.estimator, friction=bool(given["friction_estimate"]))
        scenario = dataclasses.replace(scenario, estimator=estimator)
    if "velocity_noise" in given:  # the sensor's σ_ν, known to the estimator ([estimator] velocity_noise)
        sigma = given["velocity_noise"]
        from wipmpc.scenarios import checks as ck

        if isinstance(sigma, bool) or not (ck.is_finite_number(sigma) and 0 < sigma <= 1e3):
            where = "velocity_noise" if label is None else label("velocity_noise")
            raise ConfigError(where, f"out of range: {ck.shown(sigma)} (valid: a standard deviation in (0, 1000])")
        estimator = dataclasses.replace(scenario.estimator, velocity_noise=float(sigma))
        scenario = dataclasses.replace(scenario, estimator=estimator)
    if "identify_latency" in given:  # an untold latency identified ([estimator] identify_delay)
        estimator = dataclasses.replace(scenario.estimator, identify_delay=bool(given["identify_latency"]))
        scenario = dataclasses.replace(scenario, estimator=estimator)
    if "observer" in given:  # the state observer on/off ([estimator] observer)
        estimator = dataclasses.replace(scenario.estimator, observer=bool(given["observer"]))
        scenario = dataclasses.replace(scenario, estimator=estimator)
    if given.get("adaptation") and scenario.estimator.observer:  # asked for both (else the observer wins)
        where = "adaptation" if label is None else label("adaptation")
        raise ConfigError(where, "does not combine with the state observer ([estimator] observer)")
    rest = {k: v for k, v in given.items() if k in DISTURBANCE_OVERRIDES}
    if rest:
        scenario = dataclasses.replace(scenario, disturbances=with_overrides(scenario.disturbances, **rest))
    return scenario


def with_urdf_friction(
    scenario: Scenario, values: dict[str, float], folder: Path, where: str = "urdf_friction"
) -> Scenario:
    """``scenario`` on a copy of its robot whose URDF carries the joint friction ``values``.

    ``values``: ``wheel_damping`` [N·m·s/rad] and ``wheel_friction`` [N·m] (Coulomb) on each wheel
    joint, ``arm_damping`` and ``arm_friction`` on each joint of q_a (missing keys: 0). They replace
    the URDF's ``<dynamics>`` of those joints in the copy (written into ``folder``, its meshes the
    original's), so that the reduced plant and MuJoCo apply them and the controller models them,
    as it models a URDF's friction (unless the joint map says ``model_joint_friction = false``).
    This is a robot whose URDF is right about its friction, unlike ``wheel_damping`` & co. of the
    disturbances, which only the plant has.

    Raises:
        ConfigError: An unknown key or a value out of range (named by ``where``).
    """
    from wipmpc.disturbances import MAX_JOINT_DAMPING, MAX_JOINT_FRICTION
    from wipmpc.robot.joint_dynamics import write_with_joint_dynamics
    from wipmpc.robot.joint_map import load_joint_map, resolve_robot_file
    from wipmpc.robot.perturbation import JOINT_FRICTION_KEYS
    from wipmpc.scenarios import checks as ck

    unknown = sorted(set(values) - set(JOINT_FRICTION_KEYS))
    if unknown:
        raise UnknownNameError(f"{where} key", unknown[0], list(JOINT_FRICTION_KEYS))
    for key, value in values.items():
        high = MAX_JOINT_DAMPING if key.endswith("damping") else MAX_JOINT_FRICTION
        if isinstance(value, bool) or not (ck.is_finite_number(value) and 0.0 <= value <= high):
            raise ConfigError(where, f"{key} out of range: {ck.shown(value)} (valid: [0, {high:g}])")
    map_file = resolve_robot_file(scenario.robot, scenario.source.parent, f"{scenario.source}: [robot] description")
    joint_map = load_joint_map(map_file)
    if not joint_map.urdf_path.is_file():
        raise ConfigError(joint_map.source, f"URDF file not found: {joint_map.urdf_path}")
    wheel = (float(values.get("wheel_damping", 0.0)), float(values.get("wheel_friction", 0.0)))
    arm = (float(values.get("arm_damping", 0.0)), float(values.get("arm_friction", 0.0)))
    joints = {joint_map.wheel_right: wheel, joint_map.wheel_left: wheel} | {j: arm for j in joint_map.actuated}
    copy = write_with_joint_dynamics(map_file, folder, joints, joint_map.model_joint_friction)
    return dataclasses.replace(scenario, robot=str(copy.resolve()))


def run_scenario(
    scenario: str | Path | Scenario,
    *,
    out: str | Path | None = None,
    plots: bool = True,
    video: bool = False,
    progress: Callable[[int, int], None] | None = None,
    handle_signals: bool = False,
    label: Callable[[str], str] | None = None,
    urdf_friction: dict[str, float] | None = None,
    **overrides: Any,
) -> RunResult:
    """Loads, simulates and summarizes one scenario; writes its files when ``out`` is given.

    Args:
        scenario: A built-in scenario name, a path to a scenario file, or a :class:`Scenario`.
        out: Folder for summary.json, the time series and (``plots``) the figures; created and
            checked writable before the run. None writes nothing.
        plots: Also write the figures (with ``out``).
        video: Also write animation.mp4 (with ``out``).
        progress: Called with (step, steps) after each control step.
        handle_signals: Turn SIGINT/SIGTERM into a stop at the next step (status
            "interrupted", results kept); only from the main thread. Without it a
            KeyboardInterrupt still ends the run as "interrupted".
        label: The command-line option of each override (see :func:`apply_overrides`).
        urdf_friction: Joint friction written into a copy of the robot's URDF, known to the
            controller (:func:`with_urdf_friction`; the copy is in a temporary folder kept for
            the run).
        **overrides: The command line's options (see the module docstring).

    Returns:
        The run: scenario, problem, log, summary, files.

    Raises:
        ConfigError: Bad input (unknown scenario, invalid override, unwritable ``out``), before
            anything is simulated.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(str(scenario))
    scenario = apply_overrides(scenario, label, **overrides)
    with contextlib.ExitStack() as files:
        if urdf_friction:  # the robot copy lives as long as the run (MuJoCo reads its URDF)
            import tempfile

            robot_dir = Path(files.enter_context(tempfile.TemporaryDirectory(prefix="wipmpc-robot-")))
            where = "urdf_friction" if label is None else label("urdf_friction")
            scenario = with_urdf_friction(scenario, urdf_friction, robot_dir, where)
        problem = build_problem(scenario)
        folder = None if out is None else prepare_out(Path(out), "out" if label is None else label("out"))
        return _run(problem, folder, plots, video, progress, handle_signals)


def _run(
    problem: Problem,
    folder: Path | None,
    plots: bool,
    video: bool,
    progress: Callable[[int, int], None] | None,
    handle_signals: bool,
) -> RunResult:
    """:func:`run_scenario` once the problem is built and ``folder`` prepared."""
    scenario = problem.scenario
    plant = make_plant(problem)
    start = time.perf_counter()
    try:
        with _stop_on_signals(handle_signals) as stop:
            with np.errstate(all="ignore"):  # a diverging (falling) run is a result, not a warning
                result = simulate(problem, plant=plant, progress=progress, stop=stop)
        rolled = _rolled_over(plant, scenario.simulation.fall_pitch)
    finally:
        plant.close()
    if result.status == "ok" and rolled:
        result = dataclasses.replace(result, status="fell", message=rolled)
    from wipmpc.metrics import summarize

    summary = summarize(result, problem, wall_s=time.perf_counter() - start)
    if summary.status == "off-track":  # balanced but off its path: could any posture have held it?
        stops = bool(getattr(plant, "joint_stops", True))  # the reduced plant's limits carry no load
        static, reach = _static_load(problem, stops)
        summary = dataclasses.replace(
            summary, static_load=static, out_of_reach=reach, way_load=None if reach else _way_load(problem, stops)
        )
    run = RunResult(scenario=scenario, problem=problem, simulation=result, summary=summary, out=folder)
    if folder is not None:
        from wipmpc.outputs import write_outputs

        run.written = write_outputs(run, folder, plots=plots, video=video)
    return run


def _way_load(problem: Any, stops: bool = True) -> float | None:
    """ℓ_way of the run's start onto its path on its plant (an arm task), or None."""
    from wipmpc.experiments.feasibility import way_load

    return _explanation(lambda p: way_load(p, stops=stops), problem)


def _static_load(problem: Any, stops: bool = True) -> tuple[float | None, dict[str, Any] | None]:
    """(ℓ of the run's path on its plant, where the path leaves the arm's reach) of an arm task.

    ℓ None: a ground task, not computable, or a point out of reach; then the second is that
    point's time [s], target [m] and how far the closest posture found stays from it [m].
    """
    from wipmpc.experiments.feasibility import path_load

    load = _computed(lambda p: path_load(p, stops=stops), problem)
    if load is None:
        return None, None
    if np.isfinite(load.load):
        return float(load.load), None
    return None, {
        "t_s": load.t_s,
        "target_m": [float(x) for x in load.target],
        "reach_error_m": float(load.reach_error_m),
    }


def _computed(compute: Callable[[Any], Any], problem: Any) -> Any:
    """``compute(problem)``, or None when it could not be computed."""
    try:
        return compute(problem)
    except Exception:  # an explanation that could not be computed does not fail the run
        return None


def _explanation(compute: Callable[[Any], Any], problem: Any) -> float | None:
    """``compute(problem).load`` as a float, or None when there is none or it could not be computed."""
    load = _computed(compute, problem)
    return None if load is None or not np.isfinite(load.load) else float(load.load)


def prepare_out(out: Path, where: str = "out") -> Path:
    """Creates ``out`` and checks that a file can be written in it, before any computation."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".wipmpc-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(where, f"cannot write into '{out}' ({e.strerror or type(e).__name__})") from e
    return out


def check_output_file(path: Path, where: str) -> Path:
    """Creates ``path``'s folder and checks that a file can be written there, before any computation."""
    prepare_out(Path(path).parent, where)
    if Path(path).is_dir():
        raise ConfigError(where, f"'{path}' is a folder; give a file name")
    return Path(path)


def _rolled_over(plant: object, limit_rad: float) -> str:
    """Why the plant's robot lies on its side at the end (|roll| > limit), or "" (plants without roll: "")."""
    roll = getattr(plant, "roll", None)
    if roll is None or not np.isfinite(roll) or abs(roll) <= limit_rad:
        return ""
    return f"|roll| = {abs(roll):.2f} rad > {limit_rad} at the end (rolled over sideways)"


@contextlib.contextmanager
def _stop_on_signals(enabled: bool) -> Iterator[Callable[[], str]]:
    """A ``stop()`` for :func:`simulate` that returns "SIGINT"/"SIGTERM" once one has arrived."""
    received: list[str] = []
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield lambda: ""
        return

    def handler(signum: int, frame: object) -> None:
        received.append(signal.Signals(signum).name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: received[0] if received else ""
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
