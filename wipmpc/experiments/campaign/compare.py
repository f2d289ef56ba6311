"""Two campaigns' results on the same draws, run by run (``wipmpc compare A B``).

Two results folders of campaigns that differ in what the controller does but not in what it faces —
the same seed, scenarios and distributions, e.g. ``offset-free-full.toml`` and its oracle
``offset-free-full-oracle.toml`` (the controller on each plant's own model) — give, run by run,
which runs both pass, which only one passes and which neither: with the oracle as B, "A fails, B
passes" are the failures the model error makes and "both fail" the ones it does not.

The runs are paired by index; a pair whose records were not drawn alike (another run seed or other
sampled parameters) is refused: the folders are not the same draws.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wipmpc.errors import ConfigError
from wipmpc.experiments.files import run_records

OUTCOMES = ("ok/ok", "fail/ok", "ok/fail", "fail/fail")  # A's verdict / B's verdict


@dataclass(frozen=True)
class Comparison:
    """The 2 × 2 table of two campaigns' successes on the same draws.

    Attributes:
        a, b: The results folders (A first in every outcome's name).
        names: The two campaigns' names.
        outcomes: Count per outcome of :data:`OUTCOMES` over the paired runs.
        by_scenario: The same per scenario.
        falls: Runs that fell, in A and in B.
        differ: (index, scenario, outcome, A's RMS, B's RMS [m]) of the runs whose verdicts differ.
        unpaired: Indices done in one folder only.
    """

    a: Path
    b: Path
    names: tuple[str, str]
    outcomes: dict[str, int]
    by_scenario: dict[str, dict[str, int]]
    falls: tuple[int, int]
    differ: list[tuple[int, str, str, float | None, float | None]] = field(default_factory=list)
    unpaired: list[int] = field(default_factory=list)

    @property
    def paired(self) -> int:
        """Runs done in both folders."""
        return sum(self.outcomes.values())

    def successes(self) -> tuple[int, int]:
        """A's and B's successes over the paired runs."""
        o = self.outcomes
        return o["ok/ok"] + o["ok/fail"], o["ok/ok"] + o["fail/ok"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "a": str(self.a),
            "b": str(self.b),
            "names": list(self.names),
            "paired": self.paired,
            "successes": list(self.successes()),
            "outcomes": self.outcomes,
            "by_scenario": self.by_scenario,
            "falls": list(self.falls),
            "differ": [
                {"index": i, "scenario": s, "outcome": o, "rms_a_m": ra, "rms_b_m": rb}
                for i, s, o, ra, rb in self.differ
            ],
            "unpaired": self.unpaired,
        }


def _records(folder: Path, where: str) -> tuple[str, dict[int, dict[str, Any]]]:
    """The campaign's name and its run records by index."""
    runs = folder / "runs"
    if not runs.is_dir():
        raise ConfigError(where, f"'{folder}' is not a campaign results folder (no runs/ in it)")
    records = run_records(runs)
    if not records:
        raise ConfigError(where, f"'{folder}' has no finished runs")
    name = folder.name
    meta = folder / "campaign.json"
    if meta.is_file():
        try:
            name = str(json.loads(meta.read_text()).get("name", name))
        except (OSError, ValueError, AttributeError):  # unreadable, not UTF-8, not JSON, not an object
            pass
    return name, records


def compare_campaigns(a: Path, b: Path) -> Comparison:
    """Pairs the runs of two results folders by index (see the module docstring).

    Raises:
        ConfigError: A folder is not a results folder, or a pair was not drawn alike.
    """
    a, b = Path(a), Path(b)
    name_a, ra = _records(a, "A")
    name_b, rb = _records(b, "B")
    common = sorted(set(ra) & set(rb))
    outcomes: Counter[str] = Counter({k: 0 for k in OUTCOMES})
    by_scenario: dict[str, Counter[str]] = {}
    differ = []
    for i in common:
        x, y = ra[i], rb[i]
        if x.get("scenario") != y.get("scenario"):
            raise ConfigError(
                "B", f"run {i} is not the same draw as in A (scenario {y.get('scenario')} against {x.get('scenario')})"
            )
        if x.get("run_seed") != y.get("run_seed"):
            raise ConfigError(
                "B", f"run {i} is not the same draw as in A (seed {y.get('run_seed')} against {x.get('run_seed')})"
            )
        for key in set(x.get("sampled") or {}) & set(y.get("sampled") or {}):
            if x["sampled"][key] != y["sampled"][key]:
                raise ConfigError("B", f"run {i} drew {key} = {y['sampled'][key]!r}, A drew {x['sampled'][key]!r}")
        outcome = f"{'ok' if x.get('success') else 'fail'}/{'ok' if y.get('success') else 'fail'}"
        outcomes[outcome] += 1
        by_scenario.setdefault(str(x.get("scenario")), Counter({k: 0 for k in OUTCOMES}))[outcome] += 1
        if outcome in ("fail/ok", "ok/fail"):
            differ.append((i, str(x.get("scenario")), outcome, x.get("tracking_rms_m"), y.get("tracking_rms_m")))
    falls = (
        sum(ra[i].get("status") == "fell" for i in common),
        sum(rb[i].get("status") == "fell" for i in common),
    )
    unpaired = sorted(set(ra) ^ set(rb))
    return Comparison(
        a=a,
        b=b,
        names=(name_a, name_b),
        outcomes=dict(outcomes),
        by_scenario={s: dict(c) for s, c in sorted(by_scenario.items())},
        falls=falls,
        differ=differ,
        unpaired=unpaired,
    )


def format_comparison(c: Comparison) -> str:
    """A few terminal lines: the 2 × 2 table, per scenario, and the runs whose verdicts differ."""

    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{1e3 * x:.1f}"

    sa, sb = c.successes()
    width = max([18, *(len(s) for s in c.by_scenario)])  # whole scenario names
    lines = [
        f"A = {c.names[0]} ({c.a}): {sa}/{c.paired} successes, {c.falls[0]} falls (of the runs both have)",
        f"B = {c.names[1]} ({c.b}): {sb}/{c.paired} successes, {c.falls[1]} falls (of the runs both have)",
        f"  {'A/B':{width}s} " + " ".join(f"{k:>9s}" for k in OUTCOMES),
        f"  {'all':{width}s} " + " ".join(f"{c.outcomes[k]:9d}" for k in OUTCOMES),
    ]
    for scenario, counts in c.by_scenario.items():
        lines.append(f"  {scenario:{width}s} " + " ".join(f"{counts[k]:9d}" for k in OUTCOMES))
    if c.differ:
        lines.append("  verdicts that differ (index scenario A/B, RMS after the transient A → B [mm]):")
        for i, scenario, outcome, x, y in c.differ:
            lines.append(f"    #{i} {scenario} {outcome}: {mm(x)} → {mm(y)}")
    if c.unpaired:
        lines.append(f"  done in one folder only: {len(c.unpaired)} runs ({', '.join(map(str, c.unpaired[:10]))}...)")
    return "\n".join(lines)
