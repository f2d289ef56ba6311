"""The validation toolkit of the TOML files: a table whose keys are read once, checked, and named in errors."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from wipmpc.errors import ConfigError
from wipmpc.scenarios import checks as ck


class Table:
    """A TOML table being read: records which keys were used so unknown ones are reported."""

    def __init__(self, raw: Any, where: str, name: str) -> None:
        if not isinstance(raw, dict):
            raise ConfigError(where, f"[{name}] must be a table")
        self.raw = raw
        self.where = where
        self.name = name
        self.used: set[str] = set()

    def _loc(self, key: str) -> str:
        return f"{self.where}: [{self.name}] {key}" if self.name else f"{self.where}: {key}"

    def error(self, key: str, what: str) -> ConfigError:
        """A ConfigError located at this table's key."""
        loc = self._loc(key)
        file, _, rest = loc.partition(": ")
        return ConfigError(file, f"{rest}: {what}")

    def has(self, key: str) -> bool:
        """Whether the key is present (asking makes it a key of this table, listed as valid)."""
        self.used.add(key)
        return key in self.raw

    def get(self, key: str, default: Any = dataclasses.MISSING) -> Any:
        """The raw value; missing keys without a default are an error."""
        self.used.add(key)
        if key not in self.raw:
            if default is dataclasses.MISSING:
                raise self.error(key, "missing key")
            return default
        return self.raw[key]

    def number(
        self,
        key: str,
        default: Any = dataclasses.MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        integer: bool = False,
    ) -> Any:
        """A finite number, optionally > 0, ≥ 0 or integral."""
        value = self.get(key, default)
        if value is None:
            return None
        if not ck.is_finite_number(value):
            raise self.error(key, f"must be a number, got {ck.shown(value)}")
        if integer and not float(value).is_integer():
            raise self.error(key, f"must be a whole number, got {value!r}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if nonnegative and value < 0:
            raise self.error(key, f"must be ≥ 0, got {value!r}")
        return int(value) if integer else float(value)

    def numbers(
        self,
        key: str,
        default: Any = dataclasses.MISSING,
        *,
        size: int | None = None,
        positive: bool = False,
        nonnegative: bool = False,
        allow_scalar: bool = True,
    ) -> Any:
        """A number or a list of numbers (of a given size)."""
        value = self.get(key, default)
        if value is None:
            return None
        items = value if isinstance(value, list) else [value]
        if not isinstance(value, list) and not allow_scalar:
            raise self.error(key, f"must be a list of numbers, got {value!r}")
        for item in items:
            if not ck.is_finite_number(item):
                raise self.error(key, f"must be a number or a list of numbers, got {ck.shown(value)}")
            if positive and item <= 0:
                raise self.error(key, f"entries must be > 0, got {value!r}")
            if nonnegative and item < 0:
                raise self.error(key, f"entries must be ≥ 0, got {value!r}")
        if isinstance(value, list) and size is not None and len(value) != size:
            raise self.error(key, f"needs {size} entries, got {len(value)}")
        return [float(v) for v in value] if isinstance(value, list) else float(value)

    def string(self, key: str, default: Any = dataclasses.MISSING, choices: tuple[str, ...] | None = None) -> Any:
        """A string, optionally one of ``choices``."""
        value = self.get(key, default)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"'{value}' is not one of: {', '.join(choices)}")
        return value

    def boolean(self, key: str, default: Any = dataclasses.MISSING) -> Any:
        """A true/false value (or the default, which may be None: "decided later")."""
        value = self.get(key, default)
        if value is None and default is None:
            return None
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, got {value!r}")
        return value

    def table(self, key: str, required: bool = False) -> Table:
        """A sub-table (empty when absent and not required)."""
        if required and key not in self.raw:
            name = f"{self.name}.{key}" if self.name else key
            return_error = ConfigError(self.where, f"[{name}]: missing table")
            raise return_error
        self.used.add(key)
        name = f"{self.name}.{key}" if self.name else key
        return Table(self.raw.get(key, {}), self.where, name)

    def finish(self) -> None:
        """Rejects keys that were never read."""
        unknown = sorted(set(self.raw) - self.used)
        if unknown:
            valid = ", ".join(sorted(self.used)) or "(none)"
            raise self.error(unknown[0], f"unknown key; valid here: {valid}")


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The parsed TOML file ``path`` (a ``what``: "scenario file", "campaign file", ...).

    Raises:
        ConfigError: One line naming the file: unreadable, not text, or malformed TOML.
    """
    where = str(path)
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise ConfigError(where, f"cannot read {what} ({e.strerror})") from e
    except UnicodeDecodeError as e:
        raise ConfigError(where, "not a text file") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(where, f"malformed TOML ({e})") from e
