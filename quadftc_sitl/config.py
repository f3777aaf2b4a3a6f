"""Reading and validating the TOML files under ``vehicles/`` and ``scenarios/``.

Every file is read with :mod:`tomllib` and checked key by key: an unknown key, a value of the
wrong type or outside its range is refused with a :class:`ConfigError` whose message names the
file, the key and what is allowed. Nothing here touches the plant or a socket.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Iterable


class ConfigError(ValueError):
    """A configuration file that cannot be used, with a message fit for the user."""


class Table:
    """One TOML table being read; remembers which keys were taken so leftovers can be refused."""

    def __init__(self, data: dict, file: str, where: str = ""):
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: [{where}] must be a table, got {type(data).__name__}")
        self.data, self.file, self.where = data, file, where
        self._taken: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, allowed: str, got: Any = None) -> ConfigError:
        shown = "" if got is None else f" (got {got!r})"
        return ConfigError(f"{self.file}: key '{self._key(key)}': {allowed}{shown}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        self._taken.add(key)
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self.file}: missing key '{self._key(key)}'")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., lo: float = -math.inf, hi: float = math.inf,
               lo_open: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, "must be a number", v)
        v = float(v)
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            lo_s = "(" if lo_open else "["
            raise self.error(key, f"must be a finite number in {lo_s}{lo:g}, {hi:g}]", v)
        return v

    def integer(self, key: str, default: Any = ..., lo: int = -(2**63), hi: int = 2**63) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo or v > hi:
            raise self.error(key, f"must be an integer in [{lo}, {hi}]", v)
        return v

    def string(self, key: str, default: Any = ..., choices: Iterable[str] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.error(key, "must be a string", v)
        if choices is not None and v not in choices:
            raise self.error(key, "must be one of " + ", ".join(repr(c) for c in choices), v)
        return v

    def numbers(self, key: str, n: int, default: Any = ..., lo: float = -math.inf,
                hi: float = math.inf) -> tuple[float, ...]:
        v = self.raw(key, default)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
        elif isinstance(v, tuple):  # a default given in code
            v = list(v)
        if not isinstance(v, list) or len(v) != n:
            raise self.error(key, f"must be a number or a list of {n} numbers", v)
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) \
                    or x < lo or x > hi:
                raise self.error(key, f"must hold finite numbers in [{lo:g}, {hi:g}]", v)
            out.append(float(x))
        return tuple(out)

    def table(self, key: str, default: Any = ...) -> "Table":
        v = self.raw(key, {} if default is ... else default)
        if key not in self.data and default is ...:
            raise ConfigError(f"{self.file}: missing table [{self._key(key)}]")
        return Table(v, self.file, self._key(key))

    def tables(self, key: str) -> list["Table"]:
        v = self.raw(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, "must be an array of tables ([[...]])", v)
        return [Table(x, self.file, f"{self._key(key)}[{i}]") for i, x in enumerate(v)]

    def done(self) -> None:
        """Refuse any key that nobody asked for: a typo must not be silently ignored."""
        extra = sorted(set(self.data) - self._taken)
        if extra:
            allowed = ", ".join(sorted(self._taken)) or "none"
            raise ConfigError(f"{self.file}: unknown key '{self._key(extra[0])}' "
                              f"(allowed here: {allowed})")


def load_toml(path: str | Path) -> tuple[Table, str]:
    """Read a TOML file; returns its top-level :class:`Table` and the text (for recording)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{p}: cannot read: {e}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    return Table(data, str(p)), text
