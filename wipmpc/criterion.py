"""A scenario's acceptance criterion and the verdict of a run against it.

A status is a claim: a run that stays balanced is ``ok`` only when its criterion is met, and
``off-track`` otherwise. The criterion is stated in the scenario's ``[criterion]`` section, or
follows from the task and reference when the section is absent:

* ``rms``: RMS task error after the transient ≤ bound [m] (15 mm navigation, 25 mm hand tasks);
* ``final``: task error at the end of the run ≤ bound [m] (5 mm, the default of set-points);
* ``limits``: the arm joints keep to their limits (bound: tolerance [rad]), for demonstrations
  whose target lies beyond reach by design.

Every kind also requires that no commanded torque exceeded its limit and no joint left its
limits by more than the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wipmpc.errors import ConfigError

if TYPE_CHECKING:
    from wipmpc.scenarios.schema import Table

KINDS = ("rms", "final", "limits")
#: Default bounds [m] of the RMS criterion by task kind (other task kinds: the hand's).
RMS_BOUND_M = {"navigation": 0.015, "hand_position": 0.025}
FINAL_BOUND_M = 0.005
JOINT_TOLERANCE_RAD = 0.01


@dataclass(frozen=True)
class Criterion:
    """What a run must show to be ``ok``.

    Attributes:
        kind: One of :data:`KINDS`.
        bound: The bound [m] for "rms" and "final", the joint tolerance [rad] for "limits".
    """

    kind: str
    bound: float

    def describe(self) -> str:
        """A few words for tables: ``RMS ≤ 15 mm``."""
        if self.kind == "rms":
            return f"RMS ≤ {1e3 * self.bound:g} mm"
        if self.kind == "final":
            return f"final ≤ {1e3 * self.bound:g} mm"
        return f"joint limits hold (≤ {self.bound:g} rad)"


@dataclass(frozen=True)
class Verdict:
    """A criterion judged on one run (``summary.json``'s ``criterion`` block).

    Attributes:
        kind: The criterion's kind.
        bound: Its bound.
        value: The measured value (RMS or final error [m], largest joint excursion [rad]); None
            when the run produced none (e.g. ended before the transient).
        met: Whether the value is within the bound and no torque or joint limit was violated.
        why: When not met, one line saying why.
    """

    kind: str
    bound: float
    value: float | None
    met: bool
    why: str = ""


def default_criterion(task_kind: str, reference_type: str) -> Criterion:
    """The criterion of a scenario without a ``[criterion]`` section."""
    if reference_type == "setpoint":
        return Criterion("final", FINAL_BOUND_M)
    return Criterion("rms", RMS_BOUND_M.get(task_kind, RMS_BOUND_M["hand_position"]))


def criterion_from_table(tab: Table, default: Criterion | None) -> Criterion | None:
    """Parses a ``[criterion]`` section (``kind``, ``bound``); ``default`` when it is absent."""
    if not tab.raw:
        tab.finish()
        return default
    kind = tab.string("kind", choices=KINDS)
    fallback = {"rms": RMS_BOUND_M["hand_position"], "final": FINAL_BOUND_M, "limits": JOINT_TOLERANCE_RAD}[kind]
    bound = tab.number("bound", fallback, positive=True)
    if not math.isfinite(bound):
        raise tab.error("bound", f"must be finite, got {bound}")
    tab.finish()
    return Criterion(kind, float(bound))


def parse_criterion(text: str, where: str) -> Criterion:
    """A criterion written ``KIND:BOUND`` (e.g. ``rms:0.02``), as on the command line."""
    kind, _, bound_text = text.partition(":")
    if kind not in KINDS:
        raise ConfigError(where, f"unknown criterion kind '{kind}' in '{text}'; valid: {', '.join(KINDS)}")
    try:
        bound = float(bound_text)
    except ValueError as e:
        raise ConfigError(where, f"expected KIND:BOUND (e.g. rms:0.02), got '{text}'") from e
    if not (math.isfinite(bound) and bound > 0):
        raise ConfigError(where, f"the bound must be a finite number > 0, got '{bound_text}'")
    return Criterion(kind, bound)


def judge(
    criterion: Criterion,
    rms_m: float,
    final_m: float,
    max_joint_excursion_rad: float,
    torque_limit_violations: int,
    joint_violations: list[str],
) -> Verdict:
    """The verdict of a run that ran to its end balanced.

    Args:
        criterion: What it must show.
        rms_m: RMS task error after the transient [m] (NaN if none).
        final_m: Task error at the last step [m].
        max_joint_excursion_rad: Largest excursion of an arm joint beyond its limits [rad].
        torque_limit_violations: Steps × actuators whose commanded torque exceeded τ_M.
        joint_violations: Joints whose excursion passed the tolerance, each with what it passed
            (e.g. "el_r 0.015 rad past its position limit").
    """
    value = {"rms": rms_m, "final": final_m, "limits": max_joint_excursion_rad}[criterion.kind]
    finite = value is not None and math.isfinite(value)
    why = ""
    if not finite:
        why = f"no {criterion.kind} value (the run ended before the transient?)"
    elif value > criterion.bound:
        unit = "rad" if criterion.kind == "limits" else "m"
        why = f"{criterion.kind} {value:.4g} {unit} > {criterion.bound:g} {unit}"
    elif torque_limit_violations or joint_violations:  # the task met, the limits not
        unit = "rad" if criterion.kind == "limits" else "m"
        met = f"{criterion.kind} {value:.4g} {unit} within {criterion.bound:g} {unit}, but "
        if torque_limit_violations:
            why = met + f"{torque_limit_violations} commanded torques beyond their limits"
        else:
            why = met + "joints beyond their limits: " + ", ".join(joint_violations)
    return Verdict(criterion.kind, criterion.bound, float(value) if finite else None, not why, why)
