"""One run of the report: its summary, folder and criterion; the figures each run contributes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass

FIGURES = (
    ("tracking_torques.png", "tracking error and torques (Fig. 5/7 layout)"),
    ("strobe.png", "stroboscopic view (Fig. 4/6 layout)"),
    ("pitch.png", "pitch φ with φ*, and η_u with its target (13)"),
    ("joints.png", "arm joints with their limits"),
)


@dataclass(frozen=True)
class Entry:
    """One run of the report.

    Attributes:
        name: Scenario name.
        description: The scenario's description.
        task_kind: "navigation" or "hand_position".
        reference_type: The reference's type name.
        summary: Its summary.json content.
        folder: Its output folder, relative to the report folder.
        criterion: What it must show: the scenario's criterion (:mod:`wipmpc.criterion`) for an
            IS-MPC run, "falls" for an ablation.
    """

    name: str
    description: str
    task_kind: str
    reference_type: str
    summary: dict[str, Any]
    folder: str
    criterion: str

    @property
    def stability_constraint(self) -> bool:
        """Whether the run had the stability constraint (13)."""
        return bool(self.summary["stability_constraint"])

    @property
    def met(self) -> bool:
        """Whether it meets its criterion: status ok for IS-MPC (the run's verdict), fell for an ablation."""
        return self.summary["status"] == ("ok" if self.stability_constraint else "fell")
