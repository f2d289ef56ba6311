"""Exceptions of wipmpc: one base class, subclasses that also derive from the fitting builtin."""

from __future__ import annotations


class WipmpcError(Exception):
    """Base class of every error wipmpc raises on purpose; its message is one line for the user."""


class ConfigError(WipmpcError, ValueError):
    """A scenario, robot or campaign file is malformed, incomplete or out of range.

    Args:
        where: The file (and key) at fault, e.g. ``"helix.toml: [mpc] horizon"``.
        what: What is wrong and what would be valid.
    """

    def __init__(self, where: str, what: str) -> None:
        self.where = where
        self.what = what
        super().__init__(f"{where}: {what}")

    def __reduce__(self):  # pickled from a pool worker to its parent with both fields
        return (type(self), (self.where, self.what))


def summarize_names(name: str, valid: list[str], shown: int = 24) -> str:
    """The valid names: all of a short list; the closest matches, a few names and a count of a long one."""
    if len(valid) <= shown:
        return f"valid: {', '.join(valid) or '(none)'}"
    import difflib

    close = difflib.get_close_matches(name, valid, n=5, cutoff=0.5)
    head = [v for v in valid if v not in close][: shown // 3]
    rest = len(valid) - len(close) - len(head)
    text = f"did you mean: {', '.join(close)}; " if close else ""
    return text + f"valid: {', '.join(head)} and {rest} more"


class UnknownNameError(WipmpcError, KeyError):
    """A name (scenario, solver, joint, frame, reference type) is not known.

    The message lists the valid names.
    """

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...], where: str = "") -> None:
        self.kind = kind
        self.name = name
        self.valid = list(valid)
        self._where = where
        prefix = f"{where}: " if where else ""
        self.message = f"{prefix}unknown {kind} '{name}'; {summarize_names(name, self.valid)}"
        super().__init__(self.message)

    def __str__(self) -> str:  # KeyError would quote the message
        return self.message

    def __reduce__(self):  # pickled from a pool worker to its parent with every field
        return (type(self), (self.kind, self.name, self.valid, self._where))


class SolverError(WipmpcError, RuntimeError):
    """A QP backend is missing or failed in a way the controller cannot recover from."""
