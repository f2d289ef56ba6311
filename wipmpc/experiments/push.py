"""Push-recovery study: the largest push impulse a scenario survives, by bracketing and bisection.

For a direction (forward or backward of the initial heading), a body, a start time and a push
duration, the force magnitude F is bracketed (doubled or halved from a first guess until one run
survives and one falls) and then bisected until the bracket is narrower than the tolerance in
impulse, F · duration. Survival means the run ends with status "ok" (|φ| never passed the
scenario's fall threshold) ``settle_s`` after the push. The search assumes survival is monotone
in F; every evaluation is kept in the result so that this can be checked.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from wipmpc.disturbances import DIRECTIONS, Push
from wipmpc.errors import ConfigError

#: [N·s] the finest bracket `study push` bisects to (see PushStudy)
MIN_TOLERANCE_NS = 1e-3


@dataclass(frozen=True)
class PushStudy:
    """What to search.

    Attributes:
        scenario: Scenario name or path.
        plant: "reduced" or "mujoco".
        direction: "forward", "backward", "left" or "right" of the initial heading.
        at_s: Push start [s].
        duration_s: Push duration [s].
        body: Frame or body name, or hand label.
        settle_s: Simulated time after the push [s].
        tolerance_ns: Width of the final bracket in impulse [N·s].
        first_force_n: First force tried [N].
        max_force_n: Give up bracketing above this [N].
    """

    scenario: str
    plant: str = "reduced"
    direction: str = "forward"
    at_s: float = 3.0
    duration_s: float = 0.1
    body: str = "body"
    settle_s: float = 3.0
    tolerance_ns: float = 0.1
    first_force_n: float = 20.0
    max_force_n: float = 5000.0

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ConfigError("--directions", f"'{self.direction}' is not one of: {', '.join(DIRECTIONS)}")
        options = {
            "duration_s": "--duration-s",
            "settle_s": "--settle-s",
            "tolerance_ns": "--tolerance",
            "first_force_n": "first_force_n",
            "max_force_n": "max_force_n",
        }
        for key, option in options.items():
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(option, f"must be a finite number > 0, got {value}")
        if not (math.isfinite(self.at_s) and self.at_s >= 0):
            raise ConfigError("--at", f"must be ≥ 0, got {self.at_s}")
        for key in ("duration_s", "settle_s", "at_s"):
            if getattr(self, key) > 1e4:
                raise ConfigError(
                    options.get(key, "--at"), f"must be ≤ 1e4 s (hours of simulation), got {getattr(self, key)}"
                )
        if self.tolerance_ns < MIN_TOLERANCE_NS:
            raise ConfigError(
                "--tolerance",
                f"must be ≥ {MIN_TOLERANCE_NS:g} N·s, got {self.tolerance_ns:g}: every halving of the bracket is a "
                "whole simulated run, and below that the outcome is decided by the integration error",
            )


@dataclass
class PushLimit:
    """The result of one direction.

    Attributes:
        study: What was searched.
        survived_force_n: Largest force survived [N] (0 if none).
        failed_force_n: Smallest force that made the robot fall [N] (None if none up to the max).
        evaluations: (force [N], impulse [N·s], survived, status message) of every run, in order.
        interrupted: The search was stopped (SIGINT, SIGTERM) before its bracket reached the tolerance;
            survived/failed are the bracket reached.
    """

    study: PushStudy
    survived_force_n: float = 0.0
    failed_force_n: float | None = None
    evaluations: list[tuple[float, float, bool, str]] = field(default_factory=list)
    interrupted: bool = False  # stopped by SIGINT/SIGTERM: the bracket is the one reached so far

    @property
    def survived_impulse_ns(self) -> float:
        """Largest impulse survived [N·s]."""
        return self.survived_force_n * self.study.duration_s

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        d = self.study.duration_s
        return {
            "direction": self.study.direction,
            "largest_survived_impulse_ns": self.survived_impulse_ns,
            "largest_survived_force_n": self.survived_force_n,
            "smallest_failed_impulse_ns": None if self.failed_force_n is None else self.failed_force_n * d,
            "smallest_failed_force_n": self.failed_force_n,
            "interrupted": self.interrupted,
            "evaluations": [
                {"force_n": f, "impulse_ns": i, "survived": s, "status": m} for f, i, s, m in self.evaluations
            ],
        }


def study_scenario(study: PushStudy, force_n: float) -> Any:
    """The scenario of one trial: the study's plant, duration at + push + settle, and the push."""
    from wipmpc.scenarios.schema import load_scenario

    scenario = load_scenario(study.scenario)
    duration = study.at_s + study.duration_s + study.settle_s
    # the transient does not matter here: survival is the only outcome
    scenario = scenario.with_overrides(simulation={"plant": study.plant, "duration": duration, "transient": 0.0})
    scenario.origins.update({"simulation.duration": "--at/--duration-s/--settle-s"})
    push = Push(study.at_s, force_n, study.duration_s, study.direction, study.body, "--at/--body")
    return dataclasses.replace(scenario, disturbances=dataclasses.replace(scenario.disturbances, pushes=(push,)))


def _survives(study: PushStudy, force_n: float) -> tuple[bool, str]:
    """Whether the robot stays balanced (status ok or off-track) under the push, and its status."""
    from wipmpc.run import run_scenario

    summary = run_scenario(study_scenario(study, force_n)).summary
    return summary.status in ("ok", "off-track"), summary.status + (f": {summary.message}" if summary.message else "")


class _StoppedError(Exception):
    """A run of the search ended as interrupted: the search stops with the bracket it has."""


def largest_push(study: PushStudy) -> PushLimit:
    """Brackets then bisects the force until the impulse bracket is within the tolerance.

    A run interrupted (SIGINT, SIGTERM) ends the search: the result is the bracket reached, marked
    ``interrupted``.
    """
    out = PushLimit(study)
    lo, hi = 0.0, None

    def survives(force: float) -> bool:
        try:
            ok, message = _survives(study, force)
        except KeyboardInterrupt:
            raise _StoppedError from None
        if message.startswith("interrupted"):
            raise _StoppedError
        out.evaluations.append((force, force * study.duration_s, ok, message))
        return ok

    try:
        lo, hi = _search(study, survives)
    except _StoppedError:
        out.interrupted = True
        passed = [f for f, _, ok, _ in out.evaluations if ok]
        failed = [f for f, _, ok, _ in out.evaluations if not ok]
        lo, hi = max(passed, default=0.0), min(failed, default=None)
    out.survived_force_n, out.failed_force_n = lo, hi
    return out


def _search(study: PushStudy, survives: Any) -> tuple[float, float | None]:
    """The bracketing and bisection of :func:`largest_push`: (largest force survived, smallest failed or None)."""
    force = study.first_force_n
    lo, hi = 0.0, None
    if survives(force):
        lo = force
        while hi is None and force < study.max_force_n:
            force = min(2.0 * force, study.max_force_n)
            if survives(force):
                lo = force
            else:
                hi = force
    else:
        hi = force
        while lo == 0.0 and (hi * study.duration_s) > study.tolerance_ns:
            force = 0.5 * hi
            if survives(force):
                lo = force
            else:
                hi = force
    if hi is not None:
        while (hi - lo) * study.duration_s > study.tolerance_ns:
            mid = 0.5 * (lo + hi)
            if survives(mid):
                lo = mid
            else:
                hi = mid
    return lo, hi


def format_markdown(limits: list[PushLimit]) -> str:
    """The results as a markdown table."""
    s = limits[0].study
    lines = [
        f"# Push recovery: {s.scenario} on the {s.plant} plant",
        "",
        f"Push on `{s.body}` at t = {s.at_s:g} s for {s.duration_s:g} s, survival judged {s.settle_s:g} s after it; "
        f"bisection on the force to {s.tolerance_ns:g} N·s.",
        "",
        "| direction | largest survived [N·s] | force [N] | smallest fall [N·s] | runs |",
        "| --- | --- | --- | --- | --- |",
    ]
    for lim in limits:
        d = lim.as_dict()
        fail = d["smallest_failed_impulse_ns"]
        none = "none yet (interrupted)" if lim.interrupted else "none up to the max"
        runs = f"{len(d['evaluations'])}" + (" (interrupted)" if lim.interrupted else "")
        lines.append(
            f"| {d['direction']} | {d['largest_survived_impulse_ns']:.2f} | {d['largest_survived_force_n']:.1f} | "
            f"{none if fail is None else f'{fail:.2f}'} | {runs} |"
        )
    return "\n".join(lines) + "\n"
