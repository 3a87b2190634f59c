"""Frozen-dataclass configurations loaded from TOML.

Every configuration in the project is a frozen dataclass; `load_toml(cls, path)` fills one from a TOML table,
rejecting unknown keys (a typo must not silently fall back to a default) and checking types of numbers.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any], *, where: str = "") -> T:
    """Build dataclass `cls` from a mapping; nested dataclass fields are built recursively."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where or cls.__name__}: unknown key(s) {sorted(unknown)}; expected some of {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = from_dict(hint, value, where=f"{where}.{f.name}" if where else f.name)
        elif hint is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif hint is float and not isinstance(value, float):
            raise ValueError(f"{where}.{f.name if where else f.name}: expected a number, got {value!r}")
        elif typing.get_origin(hint) is tuple and isinstance(value, list):
            value = tuple(float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value)
        kwargs[f.name] = value
    return cls(**kwargs)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file. A file that does not parse is a ValueError naming the file (tomllib's own
    message gives only the line and column); a missing file stays a FileNotFoundError (it names the file)."""
    with open(path, "rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not a valid TOML file ({exc})") from None
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not a TOML text file ({exc.reason})") from None


def load_toml(cls: type[T], path: str | Path, *, table: str | None = None) -> T:
    """Load dataclass `cls` from a TOML file (optionally from one table of it)."""
    data = read_toml(path)
    if table is not None:
        if table not in data:
            raise ValueError(f"{path}: no table [{table}]")
        data = data[table]
    return from_dict(cls, data, where=str(Path(path).name) + (f"[{table}]" if table else ""))


def finite_tuple(v, n: int, name: str) -> tuple[float, ...]:
    """`v` as a tuple of `n` finite floats, or a ValueError naming `name`."""
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} finite numbers, got {v!r}") from None
    if len(t) != n or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name} must be {n} finite numbers, got {v!r}")
    return t
