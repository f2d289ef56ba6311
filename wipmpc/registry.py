"""A registry of named extensions (reference types, tasks, plants, QP backends).

Each kind of extension has one :class:`Registry`; a new type is one file that registers itself::

    import wipmpc.references

    @wipmpc.references.register("figure8")
    @dataclass(frozen=True)
    class FigureEight(Reference): ...

The scenario schema, the CLI's choices and ``wipmpc list`` read the registries, so a registered
name is accepted everywhere as soon as the file that registers it has been imported.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Generic, TypeVar

from wipmpc.errors import UnknownNameError

T = TypeVar("T")


class Registry(Mapping[str, T], Generic[T]):
    """Names → entries of one kind, in registration order; read-only as a mapping.

    Args:
        kind: What an entry is, for error messages ("reference type", "plant", ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """A decorator that registers the decorated class or function under ``name``.

        Raises:
            ValueError: If ``name`` is empty or already taken by another entry.
        """

        def decorate(entry: T) -> T:
            self.add(name, entry)
            return entry

        return decorate

    def add(self, name: str, entry: T) -> None:
        """Registers ``entry`` under ``name`` (re-registering the same entry is a no-op).

        Raises:
            ValueError: If ``name`` is empty or already taken by another entry.
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"a {self.kind} needs a non-empty name, got {name!r}")
        current = self._entries.get(name)
        if current is not None and current is not entry and not _same_definition(current, entry):
            raise ValueError(f"{self.kind} '{name}' is already registered ({current!r})")
        self._entries[name] = entry  # the same class re-defined (a module run twice) replaces it

    def remove(self, name: str) -> None:
        """Unregisters ``name`` (nothing happens if it is not registered), e.g. after a test."""
        self._entries.pop(name, None)

    def get(self, name: str, where: str = "") -> T:  # type: ignore[override]
        """The entry registered under ``name``.

        Args:
            name: The registered name.
            where: Context for the error message (file and key, or CLI option).

        Raises:
            UnknownNameError: If nothing is registered under ``name``; the message lists the names.
        """
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise UnknownNameError(self.kind, str(name), self.names(), where) from None

    def names(self) -> list[str]:
        """The registered names, in registration order."""
        return list(self._entries)

    def __getitem__(self, name: str) -> T:
        return self.get(name)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._entries))

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._entries)})"


def _same_definition(a: object, b: object) -> bool:
    """Whether two classes or functions have the same module and qualified name."""
    names = [(getattr(x, "__module__", None), getattr(x, "__qualname__", None)) for x in (a, b)]
    return names[0][1] is not None and names[0] == names[1]
