"""Base class of task functions, eq. (7): r = h(q), ṙ = J(q) ν; the registry of task types."""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from wipmpc.registry import Registry

if TYPE_CHECKING:
    from wipmpc.robot.description import Robot
    from wipmpc.scenarios.schema import Table


class Task(abc.ABC):
    """A task function of the reduced configuration q = (x, y, θ, φ, q_a).

    A new task type is a subclass that implements :meth:`value` and :meth:`jacobian`, registered
    with ``@wipmpc.tasks.register("name")``. Its keys in the scenario's ``[task]`` table are read
    and checked by :meth:`params_from_table`; :meth:`from_params` builds it for a robot.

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

    def values(self, q: np.ndarray) -> np.ndarray:
        """h at a stack of configurations q (K, 4 + n_a), shape (K, m) (default: of :meth:`values_and_jacobians`)."""
        return self.values_and_jacobians(q)[0]

    def heading_derivative(self, q: np.ndarray, nu: np.ndarray, J: np.ndarray) -> np.ndarray:
        """∂(J(q) ν)/∂θ at a stack of (q, ν), shape (K, m): how the task velocity turns with the heading.

        The QP's task velocity is J(q̄) ν, linearized about the auxiliary trajectory; with this
        term it is J(q̄) ν + ∂(J ν̄)/∂θ (θ − θ̄) (:mod:`wipmpc.ismpc.cost`). The default differentiates
        :meth:`values_and_jacobians` in θ (central differences, two batched evaluations); a task
        that is the world position of a robot point has it in closed form
        (:func:`world_point_heading_derivative`).

        Args:
            q: Configurations, shape (K, 4 + n_a).
            nu: Velocities, shape (K, 3 + n_a).
            J: J(q), shape (K, m, 3 + n_a) (unused by the default).
        """
        eps = 1e-6
        shift = np.zeros(q.shape[1])
        shift[2] = eps
        _, J_pm = self.values_and_jacobians(np.vstack([q + shift, q - shift]))
        K = q.shape[0]
        return np.einsum("kmn,kn->km", J_pm[:K] - J_pm[K:], nu) / (2 * eps)

    def heading_position_derivative(self, q: np.ndarray, h: np.ndarray) -> np.ndarray:
        """∂h/∂θ at a stack of configurations, shape (K, m): how the task value moves with the heading.

        It linearizes the feedback term K (r_d − h) of eq. (16) in θ as :meth:`heading_derivative`
        does J ν. The default takes central differences of :meth:`values_and_jacobians` in θ; a
        world point of the robot has it in closed form (:func:`world_point_heading_position_derivative`).

        Args:
            q: Configurations, shape (K, 4 + n_a).
            h: h(q), shape (K, m) (unused by the default).
        """
        eps = 1e-6
        shift = np.zeros(q.shape[1])
        shift[2] = eps
        h_pm, _ = self.values_and_jacobians(np.vstack([q + shift, q - shift]))
        K = q.shape[0]
        return (h_pm[:K] - h_pm[K:]) / (2 * eps)

    @classmethod
    def params_from_table(cls, table: Table) -> dict[str, Any]:
        """The task's parameters from the scenario's ``[task]`` table (default: it takes none).

        Read keys with the table's typed getters (``table.number``, ``table.string``, ...) and
        raise ``table.error(key, message)`` on a bad value; keys never read are rejected after.
        """
        return {}

    @classmethod
    def from_params(cls, robot: Robot, params: dict[str, Any], where: str) -> Task:
        """The task for ``robot`` from the parameters of :meth:`params_from_table` (default: ``cls(**params)``).

        Args:
            robot: The robot model.
            params: The parameters.
            where: Context for error messages (the scenario file and ``[task]``).
        """
        return cls(**params)


T = TypeVar("T", bound=type[Task])

TASKS: Registry[type[Task]] = Registry("task type")


def register(name: str) -> Callable[[T], T]:
    """Class decorator: registers a :class:`Task` subclass as task type ``name`` (its ``kind`` if unset).

    Raises:
        TypeError: If the class is not a subclass of :class:`Task`.
    """

    def decorate(cls: T) -> T:
        if not (isinstance(cls, type) and issubclass(cls, Task)):
            raise TypeError(f"task type '{name}' must be a subclass of Task, got {cls!r}")
        if cls.kind == Task.kind:
            cls.kind = name
        TASKS.add(name, cls)
        return cls

    return decorate


def world_point_heading_derivative(J: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """∂(J(q) ν)/∂θ for the world position of a robot point: E J ν, E the yaw generator.

    A change of heading rotates the whole robot about the vertical through its base, so the
    velocity of any of its points rotates with it: ∂ṙ/∂θ = (−ṙ_y, ṙ_x[, 0]).

    Args:
        J: Task Jacobians, shape (K, m, 3 + n_a), m = 2 (ground point) or 3.
        nu: Velocities, shape (K, 3 + n_a).
    """
    r_dot = np.einsum("kmn,kn->km", J, nu)
    out = np.zeros_like(r_dot)
    out[:, 0], out[:, 1] = -r_dot[:, 1], r_dot[:, 0]
    return out


def world_point_heading_position_derivative(q: np.ndarray, h: np.ndarray) -> np.ndarray:
    """∂h/∂θ for the world position of a robot point: its offset from the base (x, y) turned by E.

    Args:
        q: Configurations, shape (K, 4 + n_a).
        h: World positions, shape (K, m), m = 2 or 3.
    """
    out = np.zeros_like(h)
    out[:, 0] = -(h[:, 1] - q[:, 1])
    out[:, 1] = h[:, 0] - q[:, 0]
    return out
