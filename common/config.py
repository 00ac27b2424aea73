"""Typed configuration: dataclasses with defaults, overridable from TOML.

Each service declares one config dataclass (nested dataclasses for sections).
``load(cls, path, overrides)`` builds it from the defaults, then the TOML file,
then explicit overrides (e.g. command-line flags). Unknown keys and wrongly
typed values are refused with ``ConfigError`` naming the key and the file, so
a typo in a field config never silently falls back to a default; so is a rate (a key
named ``*_hz``) that is not a finite number > 0. :func:`check_number` is the one check of
a numeric value against its bounds, for config keys and command-line flags alike.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

C = TypeVar("C")


class ConfigError(ValueError):
    """A configuration file or value was refused; the text says which key and why."""


RATE_SUFFIX = "_hz"
"""A config field named ``*_hz`` is a rate: whatever its section, a value given for it
must be a finite number > 0 (:func:`from_dict` checks it before the dataclass is built)."""


def require_positive(obj: object, names: typing.Iterable[str], prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming the first attribute of ``obj`` in ``names`` not > 0."""
    for k in names:
        v = getattr(obj, k)
        if not v > 0:
            raise ConfigError(f"{prefix}{k} must be > 0, got {v}")


def check_number(
    name: str,
    value: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    integer: bool = False,
) -> None:
    """Refuse (:class:`ConfigError` naming ``name``, what is allowed and the value) a
    ``value`` that is not a finite number (an integer when ``integer``), or not ``> gt``,
    ``>= ge`` and ``<= le``: the one check of a numeric config key or command-line flag,
    e.g. ``--duration must be a finite number > 0, got -1.0``."""
    bounds = [f"{op} {b:g}" for op, b in ((">", gt), (">=", ge), ("<=", le)) if b is not None]
    what = ("an integer" if integer else "a finite number") + (
        " " + " and ".join(bounds) if bounds else ""
    )
    is_number = isinstance(value, int if integer else int | float) and not isinstance(value, bool)
    ok = is_number and math.isfinite(value)
    ok = ok and (gt is None or value > gt) and (ge is None or value >= ge)
    if not (ok and (le is None or value <= le)):
        raise ConfigError(f"{name} must be {what}, got {value!r}")


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _coerce(path: str, tp: Any, value: Any) -> Any:
    """Check ``value`` against the annotation ``tp``; returns the typed value."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(path, a, value)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{path}: unexpected value {value!r}")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if not any(type(value) is type(a) and value == a for a in allowed):
            raise ConfigError(f"{path}: must be one of {list(allowed)}, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{path}: expected {len(args)} items, got {len(value)}")
            pairs = enumerate(zip(args, value, strict=True))
            return tuple(_coerce(f"{path}[{i}]", a, v) for i, (a, v) in pairs)
        item = args[0] if args else Any
        seq = [_coerce(f"{path}[{i}]", item, v) for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        _, vt = typing.get_args(tp) or (str, Any)
        return {str(k): _coerce(f"{path}.{k}", vt, v) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, path)
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str | Path):
            raise ConfigError(f"{path}: expected a path string, got {value!r}")
        return Path(value)
    raise ConfigError(f"{path}: unsupported config type {tp!r}")


def _with_field_defaults(f: dataclasses.Field, value: Any) -> Any:
    """A partial nested section keeps the defaults of *its field* (``default_factory``),
    not only those of the section's class: ``RouterConfig.bus`` defaults to listening on
    the local router endpoint, and ``[bus] vehicle = "x"`` must not drop that."""
    if not isinstance(value, dict) or f.default_factory is dataclasses.MISSING:
        return value
    default = f.default_factory()
    if not dataclasses.is_dataclass(default) or isinstance(default, type):
        return value
    return _merge(_fields(default), value)


def _fields(obj: Any) -> dict[str, Any]:
    """A dataclass instance's init fields as a dict, nested dataclasses as dicts too."""
    out: dict[str, Any] = {}
    for k in dataclasses.fields(obj):
        if k.init:
            v = getattr(obj, k.name)
            is_dc = dataclasses.is_dataclass(v) and not isinstance(v, type)
            out[k.name] = _fields(v) if is_dc else v
    return out


def from_dict(cls: type[C], data: dict[str, Any], path: str = "") -> C:
    """Build dataclass ``cls`` from a (possibly partial) nested dict, validating it."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"[{path}]" if path else "top level"
        raise ConfigError(f"unknown key(s) {unknown} in {where}; known: {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        value = _with_field_defaults(fields[name], value)
        key = f"{path}.{name}" if path else name
        kwargs[name] = _coerce(key, hints[name], value)
        if name.endswith(RATE_SUFFIX) and isinstance(kwargs[name], int | float):
            check_number(key, kwargs[name], gt=0)
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{path or cls.__name__}: {e}") from e
    return obj


def to_dict(obj: Any) -> dict[str, Any]:
    """A config dataclass as a plain nested dict (for logging and round trips)."""
    return dataclasses.asdict(obj)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; refuses a missing or malformed file with the reason."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as e:
        raise ConfigError(f"config file {p} does not exist") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {p} is not valid TOML: {e}") from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {p} is not valid TOML: not UTF-8 ({e})") from e
    except OSError as e:
        raise ConfigError(f"config file {p} cannot be read: {e}") from e


def load(
    cls: type[C], path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> C:
    """Defaults of ``cls`` ← TOML file ``path`` ← ``overrides``; ``ConfigError`` on any problem."""
    data: dict[str, Any] = {}
    if path is not None:
        data = read_toml(path)
    if overrides:
        data = _merge(data, overrides)
    try:
        return from_dict(cls, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}" if path else str(e)) from e
