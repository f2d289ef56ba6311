"""Reference trajectories, by type name as used in scenario files.

A new type registers itself with ``@wipmpc.references.register("name")`` (see
:mod:`wipmpc.references.base` and ``examples/custom_reference.py``).
"""

from wipmpc.references.base import REFERENCES, Reference, register
from wipmpc.references.trajectories import Circle, Helix, Line, SetPoint, Sine

REFERENCE_TYPES = REFERENCES  # the former name: a read-only mapping name -> class, kept up to date

__all__ = ["REFERENCES", "REFERENCE_TYPES", "Circle", "Helix", "Line", "Reference", "SetPoint", "Sine", "register"]
