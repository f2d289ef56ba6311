"""The QP backend contract: a class with explicit capabilities and one ``solve`` method.

The controller chooses the QP it builds from a backend's :class:`Capabilities` (native bounds:
the condensed QP in w-variables; sparse: the multistage formulation; opaque: the whole reference
QP, once per step; warm start: an initial guess from the previous plan), never from the backend's
name. A new backend is one file: a :class:`QPBackend` subclass registered with
``@wipmpc.solvers.register("name")``.
"""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass

import numpy as np

from wipmpc.ismpc.qp import QP


@dataclass(frozen=True)
class QPResult:
    """A backend's answer.

    Attributes:
        x: The solution, or None when the solver failed or found the QP infeasible.
        status: A short word from the backend ("solved", "infeasible", ...).
        z: Multipliers of G x ≤ h (≥ 0), when the backend reports them.
        y: Multipliers of A x = b, when the backend reports them.
        z_box: Multipliers of lb ≤ x ≤ ub (> 0 at an active upper bound, < 0 at a lower one).
    """

    x: np.ndarray | None
    status: str
    z: np.ndarray | None = None
    y: np.ndarray | None = None
    z_box: np.ndarray | None = None

    @functools.cached_property
    def ok(self) -> bool:
        """True when a finite solution came back (checked once: a result is not modified)."""
        return self.x is not None and bool(np.isfinite(self.x).all())


@dataclass(frozen=True)
class Capabilities:
    """What a QP backend takes and what helps it.

    Attributes:
        sparse: It takes scipy.sparse matrices (so it can solve the sparse formulation).
        warm_start: An initial guess helps it (the controller passes one from the previous plan).
        native_bounds: Simple bounds lb ≤ x ≤ ub are cheaper for it than general rows, so the
            condensed QP is better posed in the torque-like variables w (:mod:`wipmpc.ismpc.condensed`).
        opaque: Nothing is known of it: it must be handed the reference path's QP whole, over
            (U, slacks) with every row, once per step (no constraint generation, no soft-row
            screening).
    """

    sparse: bool = False
    warm_start: bool = False
    native_bounds: bool = False
    opaque: bool = False


class QPBackend(abc.ABC):
    """A QP solver made once per controller; it may keep memory between the solves of a closed loop.

    Subclasses set :attr:`name` and :attr:`capabilities` (class attributes, or in ``__init__`` when
    they depend on arguments) and implement :meth:`solve`.

    Attributes:
        name: The solver name.
        capabilities: What it takes and what helps it.
    """

    name: str
    capabilities: Capabilities

    @abc.abstractmethod
    def solve(self, qp: QP, warm_start: np.ndarray | None = None) -> QPResult:
        """Solves ``qp``; never raises on a numerical failure (the result says so).

        Args:
            qp: The QP; its matrices are dense unless ``capabilities.sparse``.
            warm_start: An initial guess of x, or None (always None unless ``capabilities.warm_start``).
        """


def check_backend(backend: object, name: str) -> QPBackend:
    """Returns ``backend`` if it fulfils the contract (a :class:`QPBackend` with :class:`Capabilities`).

    Raises:
        TypeError: Otherwise (a programming error in the backend's file, not bad input).
    """
    if not isinstance(backend, QPBackend) or not isinstance(getattr(backend, "capabilities", None), Capabilities):
        raise TypeError(
            f"QP backend '{name}' must be a wipmpc.solvers.backend.QPBackend with a Capabilities "
            f"'capabilities' attribute, got {type(backend).__name__}"
        )
    return backend
