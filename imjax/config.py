"""Declarative configs: TOML files mapped onto frozen dataclasses, checked before any compute.

Every field may carry metadata: ``range=(lo, hi)`` (inclusive), ``choices=(...)``, ``doc`` (shown in
errors). Unknown keys, wrong types, out-of-range values and missing files are rejected with a
``ConfigError`` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A config or sweep file that cannot be used; the message names the key."""


def field(default, *, range=None, choices=None, doc: str = ""):
    """A dataclass field with validation metadata (default may be a list/tuple: stored as tuple)."""
    meta = {"range": range, "choices": choices, "doc": doc}
    if isinstance(default, (list, tuple)):
        value = _freeze(default)
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    if isinstance(default, dict):
        return dataclasses.field(default_factory=lambda: dict(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def require_whole_segments(trials: int, trials_per_segment: int) -> None:
    """A protocol's trials must be a whole number of segments (a test after each)."""
    if trials % trials_per_segment:
        raise ConfigError(f"protocol.trials ({trials}) must be a multiple of "
                          f"protocol.trials_per_segment ({trials_per_segment})")


def _freeze(x):
    if isinstance(x, (list, tuple)):
        return tuple(_freeze(v) for v in x)
    return x


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp, key: str):
    """Check value against the annotation tp (int, float, str, bool, tuple[...], dataclass)."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, prefix=key + ".")
    if origin is dict:
        key_type, value_type = typing.get_args(tp)
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__} {value!r}")
        return {_coerce(k, key_type, f"{key} (a key)"): _coerce(v, value_type, f"{key}.{k}") for k, v in value.items()}
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected a list of {len(args)} items, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{key}: bad value {value!r}")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true/false, got {type(value).__name__} {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):  # NaN passes every range comparison
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported field type {_type_name(tp)}")


def _check_meta(value, meta, key: str) -> None:
    rng, choices = meta.get("range"), meta.get("choices")
    items = value if isinstance(value, tuple) else (value,)
    flat = []
    for v in items:
        flat.extend(v if isinstance(v, tuple) else (v,))
    for v in flat:
        if choices is not None and v not in choices:
            raise ConfigError(f"{key}: {v!r} is not allowed; choose from {list(choices)}")
        if rng is not None and isinstance(v, (int, float)):
            lo, hi = rng
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise ConfigError(f"{key}: {v!r} is out of range [{lo}, {hi}]")


def from_dict(cls, data: dict, prefix: str = ""):
    """Build the frozen dataclass cls from a (TOML) dict, validating every key."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key {prefix}{unknown[0]!s}; known keys of "
                          f"{prefix.rstrip('.') or 'the config'}: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        key = prefix + name
        v = _coerce(value, hints[name], key)
        _check_meta(v, fields[name].metadata, key)
        kwargs[name] = v
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate()
    return obj


def to_dict(obj) -> dict:
    """The dataclass as plain nested dicts/lists (for writing the resolved config)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        else:
            out[f.name] = _thaw(v)
    return out


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested tables as one level of dotted keys: {"a": {"b": 1}} -> {"a.b": 1}."""
    out = {}
    for k, v in d.items():
        out.update(flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def _thaw(x):
    if isinstance(x, tuple):
        return [_thaw(v) for v in x]
    if dataclasses.is_dataclass(x):
        return to_dict(x)
    if isinstance(x, dict):
        return {k: _thaw(v) for k, v in x.items()}
    return x


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file, with a clear error for a missing or malformed file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {p}")
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not a text file in UTF-8 (byte {e.start}: {e.reason}); a config is TOML text") from None


def dumps_toml(d: dict, prefix: str = "") -> str:
    """A minimal TOML writer for resolved configs (tables, numbers, strings, bools, lists)."""
    scalars, tables, arrays = [], [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))  # an array of tables: [[k]]
        else:
            scalars.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(scalars) + ("\n" if scalars else "")
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + dumps_toml(v, prefix=name + ".")
    for k, entries in arrays:
        name = f"{prefix}{k}"
        for entry in entries:
            out += f"\n[[{name}]]\n" + dumps_toml(entry, prefix=name + ".")
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        raise ConfigError("None cannot be written to TOML")
    return repr(v)


def override(obj, dotted: str, value):
    """A new config with the field at dotted path (e.g. "predictor.lrs") replaced, re-validated."""
    return override_many(obj, {dotted: value})


def override_many(obj, changes: dict):
    """A new config with each field at a dotted path replaced, validated once with all of them (so that fields
    that must agree, e.g. chapter 4's conditions and signals, may change together)."""
    d = to_dict(obj)
    for dotted, value in changes.items():
        node = d
        parts = dotted.split(".")
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                raise ConfigError(f"unknown key {dotted}")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(f"unknown key {dotted}")
        node[parts[-1]] = value
    return from_dict(type(obj), d)
