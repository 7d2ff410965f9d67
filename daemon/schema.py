"""Strict reading of nested TOML tables: unknown keys and wrong types name their key path."""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")

INT_LIMIT = 2**63  # no integer key is anywhere near this: larger ones are refused as such


class ConfigError(ValueError):
    """A config problem, as one line naming the file and the key path."""


class Table:
    """A TOML table being read: every key must be taken, or ``finish`` complains.

    Every number it returns is finite, and every integer is smaller than ``INT_LIMIT`` in
    magnitude: the checks of each key only need to state its range.
    """

    def __init__(self, data: dict[str, Any], path: str, source: str) -> None:
        self._data = data
        self._path = path
        self._source = source
        self._taken: set[str] = set()
        self._asked: set[str] = set()  # every key the schema looked for: for suggestions

    def key_path(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self._source}: {self.key_path(key)}: {message}")

    def has(self, key: str) -> bool:
        self._asked.add(key)
        return key in self._data

    def names(self) -> list[str]:
        """The keys present in this table (for tables of named entries, like buses)."""
        return list(self._data)

    def _take(self, key: str) -> Any:
        self._taken.add(key)
        return self._data[key]

    def get(self, key: str, kind: type[T] | tuple[type, ...], default: T) -> T:
        """An optional value of ``kind`` (int accepted where float is asked)."""
        self._asked.add(key)
        if key not in self._data:
            return default
        return self._typed(key, kind)

    def require(self, key: str, kind: type[T] | tuple[type, ...]) -> T:
        self._asked.add(key)
        if key not in self._data:
            raise self.error(key, "is required")
        return self._typed(key, kind)

    def _typed(self, key: str, kind: type[T] | tuple[type, ...]) -> T:
        value = self._take(key)
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and bool not in kinds:
            raise self.error(key, f"expected {_names(kinds)}, got a boolean")
        if not isinstance(value, kinds):
            shown = f" {value!r}"[:60] if isinstance(value, str | int | float | bool) else ""
            raise self.error(key, f"expected {_names(kinds)}, got {type(value).__name__}{shown}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.error(key, f"{value!r} is not a finite number")
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= INT_LIMIT:
            raise self.error(key, "integer out of range")
        return value  # type: ignore[return-value]

    def number(self, key: str, default: float, check: Callable[[float], bool], rule: str) -> float:
        """An optional number that must satisfy ``check`` (``rule`` says how, for the error)."""
        value = self.get(key, float, default)
        if not check(value):
            raise self.error(key, f"{value!r} is out of range ({rule})")
        return value

    def table(self, key: str, required: bool = False) -> Table:
        self._asked.add(key)
        if key not in self._data:
            if required:
                raise self.error(key, "is required (a table)")
            return Table({}, self.key_path(key), self._source)
        value = self._take(key)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {type(value).__name__}")
        return Table(value, self.key_path(key), self._source)

    def finish(self) -> None:
        unknown = sorted(set(self._data) - self._taken)
        if unknown:
            raise self.error(unknown[0], "unknown key" + _suggest(unknown[0], self._asked))


def _names(kinds: tuple[type, ...]) -> str:
    return " or ".join(
        {
            "str": "a string",
            "int": "an integer",
            "float": "a number",
            "bool": "a boolean",
            "list": "a list",
            "dict": "a table",
        }.get(k.__name__, k.__name__)
        for k in kinds
    )


def _suggest(key: str, asked: set[str]) -> str:
    """' (did you mean X?)' for a near miss among the keys the schema knows, else ''."""
    close = difflib.get_close_matches(key, sorted(asked), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
