"""wipmpc: whole-body Intrinsically Stable MPC for wheeled inverted pendulum robots with arms.

``wipmpc.run_scenario(scenario, **overrides)`` runs a scenario (see :mod:`wipmpc.run`);
``wipmpc.ismpc.controller.ISMPC`` is the controller for a real-time loop.
"""

from __future__ import annotations

from importlib import metadata
from typing import TYPE_CHECKING, Any

try:
    __version__ = metadata.version("wipmpc")  # the one place is pyproject.toml
except metadata.PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"
__all__ = ["RunResult", "run_scenario"]

if TYPE_CHECKING:
    from wipmpc.run import RunResult, run_scenario


def __getattr__(name: str) -> Any:
    # lazy: `import wipmpc` stays light for a controller-only user
    if name in __all__:
        from wipmpc import run

        return getattr(run, name)
    raise AttributeError(f"module 'wipmpc' has no attribute {name!r}")
