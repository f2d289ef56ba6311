"""Reference trajectories, by type name as used in scenario files."""

from wipmpc.references.trajectories import Circle, Helix, Line, Reference, SetPoint, Sine

REFERENCE_TYPES: dict[str, type[Reference]] = {
    "sine": Sine,
    "circle": Circle,
    "helix": Helix,
    "setpoint": SetPoint,
    "line": Line,
}

__all__ = ["REFERENCE_TYPES", "Circle", "Helix", "Line", "Reference", "SetPoint", "Sine"]
