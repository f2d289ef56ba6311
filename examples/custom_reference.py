"""A new reference type in one file: a ground figure-eight, registered, then tracked in a scenario.

The class registers itself with ``@wipmpc.references.register("figure8")``; from then on a scenario
file may say ``[reference] type = "figure8"`` with the class's fields as keys (checked by the schema
and by :meth:`FigureEight.check_params`), and ``wipmpc list`` shows it.

Run: ``python examples/custom_reference.py [--duration S]`` (or set WIPMPC_EXAMPLE_DURATION).
"""

from __future__ import annotations

import argparse
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import wipmpc
import wipmpc.references
from wipmpc.errors import ConfigError
from wipmpc.references import Reference
from wipmpc.scenarios.schema import scenario_from_dict


@wipmpc.references.register("figure8")
@dataclass(frozen=True)
class FigureEight(Reference):
    """Lemniscate of Gerono on the ground: x = c_x + a sin(ωt), y = c_y + b sin(ωt) cos(ωt), ω = 2π/T.

    It passes through its centre at t = 0 heading (a, b)ω, and again at T/2.

    Attributes:
        center: (c_x, c_y), the crossing point [m].
        width: a, half the extent along x [m].
        height: b, twice the largest |y − c_y| [m].
        period: T, the time of one figure-eight [s]; negative runs it backwards.
    """

    center: tuple[float, float] = (0.0, 0.0)
    width: float = 1.0
    height: float = 0.6
    period: float = 20.0
    dim: int = field(default=2, init=False)

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """A 2-D centre and a positive size (the schema already refuses a zero period)."""
        if "center" in params and len(params["center"]) != 2:
            raise error("center", "needs 2 entries (x, y)")
        for key in ("width", "height"):
            if key in params and params[key] <= 0:
                raise error(key, f"must be > 0, got {params[key]}")

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)), shapes (len(t), 2)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        w = 2 * np.pi / self.period
        s, c = np.sin(w * t), np.cos(w * t)
        r = np.stack([self.center[0] + self.width * s, self.center[1] + 0.5 * self.height * np.sin(2 * w * t)], 1)
        rd = np.stack([self.width * w * c, self.height * w * np.cos(2 * w * t)], 1)
        return r, rd


SCENARIO = """
name = "navigation-figure8"
description = "Point P (d = 0.2 m ahead of the axle) drives a 2 m x 0.6 m figure-eight in 20 s"

[robot]
description = "alter_ego"

[task]
type = "navigation"
d = 0.2

[reference]
type = "figure8"
center = [0.2, 0.0]     # P's start: the robot starts on the crossing point, at rest
width = 1.0
height = 0.6
period = 20.0

[mpc]
horizon = 25
dt = 0.02

[weights]
W_r = 50.0
W_u = [0.05, 0.05, 1.0, 1.0, 1.0, 1.0]

[simulation]
duration = 20.0
transient = 4.0       # [s] P starts at rest while the figure starts at 0.37 m/s, 31° to the left: P catches up first
"""


def main(duration_s: float | None = None) -> dict[str, Any]:
    """Runs the figure-eight scenario (for ``duration_s`` if given) and returns its summary."""
    scenario = scenario_from_dict(tomllib.loads(SCENARIO), Path(__file__).with_name("navigation-figure8.toml"))
    if duration_s is not None:
        transient = min(scenario.simulation.transient, 0.5 * duration_s)
        scenario = scenario.with_overrides(simulation={"duration": duration_s, "transient": transient})
    summary = wipmpc.run_scenario(scenario).summary.to_dict()
    rms = summary["tracking_error_m"]["rms_after_transient"]
    print(
        f"{scenario.name}: {summary['status']} after {summary['sim_time_s']:.1f} s, "
        f"RMS tracking error {1e3 * rms:.1f} mm (after {scenario.simulation.transient:.1f} s)"
    )
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=os.environ.get("WIPMPC_EXAMPLE_DURATION"))
    args = parser.parse_args()
    main(None if args.duration is None else float(args.duration))
