"""Click choices read from a registry when used, so that every registered name is offered."""

from __future__ import annotations

import importlib
from typing import Any

import click


class RegistryChoice(click.Choice):
    """A :class:`click.Choice` over the names of a :class:`~wipmpc.registry.Registry`.

    The registry's module is imported on first use (not when the CLI is imported), and the names
    are read each time, so types registered after the CLI was imported are offered too.

    Args:
        module: The module that holds the registry, e.g. ``"wipmpc.plants"``.
        attribute: The registry's name in it, e.g. ``"PLANTS"``.
    """

    def __init__(self, module: str, attribute: str) -> None:
        self._source = (module, attribute)
        super().__init__((), case_sensitive=True)

    @property
    def choices(self) -> tuple[Any, ...]:
        """The names registered now."""
        module, attribute = self._source
        return tuple(getattr(importlib.import_module(module), attribute))

    @choices.setter
    def choices(self, value: Any) -> None:  # click.Choice.__init__ assigns the initial tuple
        pass


def plant_choice() -> RegistryChoice:
    """The registered plants (:data:`wipmpc.plants.PLANTS`)."""
    return RegistryChoice("wipmpc.plants", "PLANTS")
