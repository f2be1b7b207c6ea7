"""Reading TOML: the document from a file, and one table with typed accessors that
name the key in every error (:class:`Section`)."""

import dataclasses
import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from towjax.errors import ConfigError


def field_default(cls: type, name: str) -> Any:
    """The dataclass default of ``cls.name``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory()


def type_name(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


class Section:
    """One TOML table: typed accessors that name the key in every error."""

    def __init__(self, name: str, table: Any, allowed: tuple[str, ...]):
        if not isinstance(table, Mapping):
            raise ConfigError(name, table, f"must be a table ([{name}]), got a "
                              f"{type_name(table)}")
        self.name, self.table = name, dict(table)
        for key in self.table:
            if key not in allowed:
                raise ConfigError(f"{name}.{key}", self.table[key],
                                  f"unknown key in [{name}]; allowed keys: "
                                  + ", ".join(allowed))

    def field(self, key: str) -> str:
        return f"{self.name}.{key}"

    def has(self, key: str) -> bool:
        return key in self.table

    def number(self, key: str, default: Any = None, *, minimum: float | None = None,
               strict: bool = False, maximum: float | None = None) -> Any:
        """A finite float (TOML integer or float), optionally bounded; ``default`` if absent."""
        if key not in self.table:
            return default
        return number(self.field(key), self.table[key], minimum=minimum, strict=strict,
                       maximum=maximum)

    def integer(self, key: str, default: Any = None, *, minimum: int | None = None,
                maximum: int | None = None) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(self.field(key), v,
                              f"expected an integer, got a {type_name(v)}")
        if minimum is not None and v < minimum:
            raise ConfigError(self.field(key), v, f"must be an integer >= {minimum}")
        if maximum is not None and v > maximum:
            raise ConfigError(self.field(key), v, f"must be an integer <= {maximum}")
        return v

    def boolean(self, key: str, default: Any = None) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if not isinstance(v, bool):
            raise ConfigError(self.field(key), v, f"expected a boolean, got a {type_name(v)}")
        return v

    def string(self, key: str, default: Any = None, choices: tuple[str, ...] | None = None
               ) -> Any:
        if key not in self.table:
            return default
        v = self.table[key]
        if not isinstance(v, str):
            raise ConfigError(self.field(key), v, f"expected a string, got a {type_name(v)}")
        if choices is not None and v not in choices:
            raise ConfigError(self.field(key), v,
                              "must be one of " + ", ".join(f'"{c}"' for c in choices))
        return v

    def vector(self, key: str, default: Any = None, length: int | None = None,
               minimum: float | None = None) -> Any:
        """A list of finite numbers (of ``length`` entries if given)."""
        if key not in self.table:
            return default
        v = self.table[key]
        f = self.field(key)
        if not isinstance(v, list):
            raise ConfigError(f, v, f"expected an array of numbers, got a {type_name(v)}")
        if length is not None and len(v) != length:
            raise ConfigError(f, v, f"expected an array of {length} numbers, got {len(v)}")
        if length is None and not v:
            raise ConfigError(f, v, "expected a non-empty array of numbers")
        return [number(f"{f}[{i}]", x, minimum=minimum) for i, x in enumerate(v)]

    def matrix(self, key: str, n: int, default: Any = None) -> Any:
        """An n x n array of finite numbers (a list of n rows of n numbers)."""
        if key not in self.table:
            return default
        v = self.table[key]
        f = self.field(key)
        if not isinstance(v, list) or len(v) != n or not all(
                isinstance(row, list) and len(row) == n for row in v):
            raise ConfigError(f, v, f"expected a {n}x{n} array (a list of {n} rows of {n} "
                              "numbers)")
        return [[number(f"{f}[{i}][{j}]", x) for j, x in enumerate(row)]
                for i, row in enumerate(v)]


def number(field: str, v: Any, *, minimum: float | None = None, strict: bool = False,
            maximum: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(field, v, f"expected a number, got a {type_name(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(field, v, "must be a finite number")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise ConfigError(field, v, f"must be a finite number {'>' if strict else '>='} "
                          f"{minimum:g}")
    if maximum is not None and v > maximum:
        raise ConfigError(field, v, f"must be a finite number <= {maximum:g}")
    return v


def _tomllib():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover (Python 3.10)
        try:
            import tomli as tomllib
        except ImportError as exc:
            raise ConfigError("config", "tomli", "reading TOML on Python < 3.11 needs the "
                              "'tomli' package (pip install tomli)") from exc
    return tomllib


def read_toml(path: str | os.PathLike) -> dict:
    """The parsed TOML document at ``path``.

    The file must be UTF-8 text (TOML's encoding; a leading byte-order mark is
    accepted). Raises ConfigError if it is missing, not a regular file, unreadable, not
    UTF-8, or not valid TOML.
    """
    p = Path(path)
    tomllib = _tomllib()
    if not p.is_file():
        raise ConfigError("config", str(path), "no such file" if not p.exists()
                          else "not a regular file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError("config", str(path), f"cannot be read: {exc.strerror}") from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ConfigError("config", str(path), f"is not UTF-8 text (byte 0x{raw[exc.start]:02x} "
                          f"on line {line}); TOML files are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("config", str(path), f"not valid TOML: {exc}") from exc
