"""Reading the files a user writes by hand (detector configurations, world files), with one-line
errors that name the file and what is wrong in the user's terms.

:func:`read_text` refuses a file that is not UTF-8 with the line and byte offset of the first bad
byte; :func:`read_config` reads a TOML configuration and checks every value against the type of
its dataclass field, so that a NaN or a string where a number belongs is reported by its key,
not by a position in the JSON handed to the Rust core.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dynslam.errors import DynslamError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["check_config", "read_config", "read_text"]


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of ``path``, a ``what`` (e.g. "world file") named in the errors.

    A file that cannot be read or is not UTF-8 raises :class:`DynslamError`:
    ``world.toml:3: world file is not UTF-8 text (byte 41: invalid start byte)``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise DynslamError(f"{path}: cannot read {what}: {error.strerror or error}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise DynslamError(
            f"{path}:{line}: {what} is not UTF-8 text (byte {error.start}: {error.reason})"
        ) from None


def read_config(path: str | Path, cls: type, what: str = "config") -> dict[str, Any]:
    """The TOML file at ``path`` as a dict whose values suit the dataclass ``cls`` (see
    :func:`check_config`); unreadable, non-UTF-8 or malformed TOML raises :class:`DynslamError`
    naming the file (TOML errors give the line and column)."""
    text = read_text(path, what)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise DynslamError(f"{path}: {what}: {error}") from None
    check_config(data, cls, str(path))
    return data


def check_config(data: Mapping[str, Any], cls: type, source: str, prefix: str = "") -> None:
    """Raise :class:`DynslamError` naming the first value of ``data`` that does not suit its field
    of the dataclass ``cls``, whose default gives the type: a bool for a bool, a non-negative
    integer for an integer (they are counts), a finite number for a float, text for a string,
    a list of finite numbers for a list, a table for a nested dataclass.

    Keys that are not fields are left for ``cls.from_dict`` to report. ``prefix`` (``"tracking."``)
    qualifies the keys of a nested table in the messages.
    """
    for field in dataclasses.fields(cls):
        if field.name not in data:
            continue
        value = data[field.name]
        default = _default(field)
        key = prefix + field.name
        if dataclasses.is_dataclass(default):
            if not isinstance(value, Mapping):
                raise DynslamError(f"{source}: [{key}] must be a table, got {value!r}")
            check_config(value, type(default), source, f"{key}.")
            continue
        problem = _problem(value, default)
        if problem is not None:
            raise DynslamError(f"{source}: {key} = {_shown(value)}: {problem}")


def _default(field: dataclasses.Field[Any]) -> Any:
    """The default of ``field`` (None for a field without one: any value is left to ``cls``)."""
    if field.default is not dataclasses.MISSING:
        return field.default
    factory = field.default_factory
    return factory() if callable(factory) else None


def _problem(value: object, default: object) -> str | None:
    """Why ``value`` cannot replace ``default``, or None."""
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "expected true or false"
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return "expected a whole number"
        return None if value >= 0 else "expected a count (>= 0)"
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "expected a number"
        return None if math.isfinite(value) else "expected a finite number"
    if isinstance(default, str):
        return None if isinstance(value, str) else "expected a string"
    if isinstance(default, list):
        if not isinstance(value, list):
            return "expected a list of numbers"
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                return f"item {_shown(item)}: expected a finite number"
    return None


def _shown(value: object) -> str:
    """``value`` as TOML would spell it where that differs from Python (nan, inf, booleans)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, list):
        return "[" + ", ".join(_shown(item) for item in value) + "]"
    return repr(value)
