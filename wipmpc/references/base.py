"""The reference contract and the registry of reference types, by the name used in scenario files."""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from wipmpc.errors import ConfigError
from wipmpc.registry import Registry


class Reference(abc.ABC):
    """A desired task trajectory; ``dim`` is its task dimension m.

    A reference type is a frozen dataclass: its init fields are the keys of the scenario's
    ``[reference]`` table (numbers, lists of numbers for tuple fields, strings for str fields),
    checked generically by the schema and then by :meth:`check_params`.
    """

    dim: int = 0

    @abc.abstractmethod
    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r_d(t), ṙ_d(t)) for an array of times, each of shape (len(t), m)."""

    @classmethod
    def check_params(cls, params: dict[str, Any], error: Callable[[str, str], ConfigError]) -> None:
        """Checks the parameters read from a ``[reference]`` table beyond their types (default: none).

        Args:
            params: The keys given in the table, already typed.
            error: ``error(key, message)`` makes the ConfigError to raise, located at the key.
        """
        return None


MAX_SPEED = 100.0  # [m/s] of r_d: no wheeled robot's point moves faster


def check_speed(speed: float, key: str, error: Callable[[str, str], ConfigError]) -> None:
    """For :meth:`Reference.check_params`: a peak |ṙ_d| within :data:`MAX_SPEED`, else ``error`` at ``key``.

    A tiny period or wavelength asked 10⁷ m/s, and the run was tracked 3·10⁷ m off.
    """
    if not speed <= MAX_SPEED:
        raise error(key, f"the reference would move at {speed:.3g} m/s, above {MAX_SPEED:g} m/s")


R = TypeVar("R", bound=type[Reference])

REFERENCES: Registry[type[Reference]] = Registry("reference type")


def register(name: str) -> Callable[[R], R]:
    """Class decorator: registers a :class:`Reference` dataclass as reference type ``name``.

    Raises:
        TypeError: If the class is not a dataclass subclass of :class:`Reference`.
    """

    def decorate(cls: R) -> R:
        if not (isinstance(cls, type) and issubclass(cls, Reference) and dataclasses.is_dataclass(cls)):
            raise TypeError(f"reference type '{name}' must be a dataclass subclass of Reference, got {cls!r}")
        REFERENCES.add(name, cls)
        return cls

    return decorate
