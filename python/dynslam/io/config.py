"""Reading the files a user writes by hand (detector configurations, world files) and the
configurations a run writes out, with one-line errors that name the file and what is wrong in the
user's terms.

:func:`read_text` refuses a file that is not UTF-8 with the line and byte offset of the first bad
byte; :func:`read_config` reads a TOML (or JSON) configuration and checks every value against the
type of its dataclass field, so that a NaN or a string where a number belongs is reported by its
key, not by a position in the JSON handed to the Rust core.

:class:`Config` is the base of the run configurations (``AutonomyConfig``, ``LiveConfig``,
``ClosedLoopConfig``): nested dataclasses that write themselves as JSON (TOML has no null, and
``goal = None`` is a setting) and read that file back, so that a run can be reproduced from the
config it wrote.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path, PurePath
from typing import Any, TypeVar

from dynslam.errors import DynslamError
from dynslam.io.outputs import write_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["Config", "check_config", "check_values", "read_config", "read_text"]

C = TypeVar("C", bound="Config")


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
    """The TOML file at ``path`` (JSON if it ends in ``.json``) as a dict whose values suit the
    dataclass ``cls`` (see :func:`check_config`); an unreadable, non-UTF-8 or malformed file
    raises :class:`DynslamError` naming the file (with the line and column of a syntax error)."""
    text = read_text(path, what)
    if Path(path).suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise DynslamError(f"{path}: {what}: {error}") from None
        if not isinstance(data, dict):
            raise DynslamError(f"{path}: {what}: expected a JSON object, got {type(data).__name__}")
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as error:
            raise DynslamError(f"{path}: {what}: {error}") from None
    check_config(data, cls, str(path))
    return data


class Config:
    """The base of a run configuration: a dataclass of settings and nested dataclasses, which
    checks itself (:meth:`validate`), becomes plain data (:meth:`to_dict`) and a JSON file
    (:meth:`write`), and is built back from either (:meth:`from_dict`, :meth:`read`)."""

    #: What the configuration is called in errors ("live config").
    WHAT = "config"

    def validate(self, source: str | None = None) -> None:
        """Raise :class:`DynslamError` naming the first bad setting (``source`` first: a file,
        or :attr:`WHAT`). This checks the types (:func:`check_config`); subclasses add their
        own rules."""
        check_config(self.to_dict(), type(self), source or self.WHAT)

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain data: tables for nested dataclasses, lists for tuples, text for
        paths, None kept (JSON's null)."""
        data = _plain(self)
        assert isinstance(data, dict)
        return data

    @classmethod
    def from_dict(cls: type[C], data: Mapping[str, Any], source: str | None = None) -> C:
        """The configuration of ``data`` (as :meth:`to_dict` gives it; missing keys keep their
        defaults), validated; an unknown key or a bad value raises :class:`DynslamError` naming
        it and ``source``."""
        where = source or cls.WHAT
        check_config(data, cls, where)
        config = _build(cls, data, where, "")
        config.validate(where)
        return config

    @classmethod
    def read(cls: type[C], path: str | Path) -> C:
        """The configuration in the file at ``path``: JSON as :meth:`write` writes it, or TOML."""
        return cls.from_dict(read_config(path, cls, cls.WHAT), str(path))

    def write(self, path: str | Path) -> Path:
        """Write the configuration to ``path`` as JSON (whole or not at all); returns ``path``.
        It is validated first: a file that would not read back is not written."""
        self.validate()
        return write_text(path, json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")


def _plain(value: Any) -> Any:
    """``value`` as JSON holds it (see :meth:`Config.to_dict`)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, PurePath):
        return str(value)
    return value


def _build(cls: type, data: Mapping[str, Any], source: str, prefix: str) -> Any:
    """``cls(**data)`` with the nested dataclasses built from their tables and lists made the
    tuples their fields hold; unknown keys raise naming them."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise DynslamError(f"{source}: unknown setting(s) {', '.join(prefix + k for k in unknown)}")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for name, value in data.items():
        default = _default(fields[name])
        if dataclasses.is_dataclass(default):
            values[name] = _build(type(default), value, source, f"{prefix}{name}.")
        elif isinstance(value, list) and _is_tuple(hints[name]):
            values[name] = tuple(value)
        else:
            values[name] = value
    return cls(**values)


def _is_tuple(hint: Any) -> bool:
    """Whether the annotation ``hint`` is a tuple or a union with one (``tuple[float, float] | None``)."""
    if typing.get_origin(hint) is tuple:
        return True
    return _is_union(hint) and any(_is_tuple(arg) for arg in typing.get_args(hint))


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def check_config(data: Mapping[str, Any], cls: type, source: str, prefix: str = "") -> None:
    """Raise :class:`DynslamError` naming the first value of ``data`` that does not suit its field
    of the dataclass ``cls``, whose default gives the type: a bool for a bool, a non-negative
    integer for an integer (they are counts), a finite number for a float, text for a string,
    a list of finite numbers for a list, a table for a nested dataclass.

    A field whose annotation admits other types than its default's (``float | str``, or
    ``float | None`` with the default None) takes a value of any of them: None (JSON's null)
    where None is admitted, text where ``str`` or a path is, else the annotated type's rules.

    Keys that are not fields are left for ``cls.from_dict`` to report. ``prefix`` (``"tracking."``)
    qualifies the keys of a nested table in the messages.
    """
    hints = typing.get_type_hints(cls)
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
        problem = _problem_for(value, default, hints.get(field.name))
        if problem is not None:
            raise DynslamError(f"{source}: {key} = {_shown(value)}: {problem}")


def check_values(data: Mapping[str, Any], defaults: Mapping[str, Any], source: str) -> None:
    """As :func:`check_config` for a configuration given as a mapping of defaults (the core's
    SLAM parameters): each value of ``data`` must suit its key's default. Keys without a
    default are left for the consumer to report."""
    for key, value in data.items():
        if key in defaults:
            problem = _problem(value, defaults[key])
            if problem is not None:
                raise DynslamError(f"{source}: {key} = {_shown(value)}: {problem}")


def _problem_for(value: object, default: object, hint: Any) -> str | None:
    """Why ``value`` cannot be the value of a field annotated ``hint`` whose default is
    ``default``, or None."""
    admitted = typing.get_args(hint) if _is_union(hint) else (hint,)
    if value is None:
        return None if type(None) in admitted else "expected a value (null is not allowed here)"
    if isinstance(value, str) and any(a is str or a is Path for a in admitted):
        return None
    if default is None:
        # The default gives no type: the one other type admitted does (``float | None``).
        kinds = [a for a in admitted if a in (bool, int, float, str)]
        if len(kinds) == 1:
            return _problem(value, kinds[0]())
        if any(_is_tuple(a) for a in admitted):
            return _problem(value, [])
        return None
    return _problem(value, default)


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
    if isinstance(default, Mapping):
        return None if isinstance(value, Mapping) else "expected a table"
    if isinstance(default, (list, tuple)):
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
