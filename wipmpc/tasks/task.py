"""Base class of task functions, eq. (7): r = h(q), ṙ = J(q) ν."""

from __future__ import annotations

import abc

import numpy as np


class Task(abc.ABC):
    """A task function of the reduced configuration q = (x, y, θ, φ, q_a).

    A new task type is a subclass that implements :meth:`value` and :meth:`jacobian`.

    Attributes:
        kind: Short name used in logs and plots.
        dim: Task dimension m.
    """

    kind: str = "task"
    dim: int = 0

    @abc.abstractmethod
    def value(self, q: np.ndarray) -> np.ndarray:
        """h(q), shape (m,)."""

    @abc.abstractmethod
    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) = ∂h/∂q G(q), shape (m, 3 + n_a): maps ν to ṙ."""

    def value_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h(q), J(q)); subclasses may share work between the two."""
        return self.value(q), self.jacobian(q)

    def values_and_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h and J at a stack of configurations q (K, 4 + n_a): shapes (K, m) and (K, m, 3 + n_a).

        The default loops over :meth:`value_and_jacobian`; subclasses may batch.
        """
        pairs = [self.value_and_jacobian(qk) for qk in q]
        return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
