"""Validation helpers of the config dataclasses, and their JSON round trip."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path


def positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be >= 1, got {value}")


def choice(obj, name: str, choices) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {choices}, got {value!r}")


def fraction(obj, name: str) -> None:
    value = getattr(obj, name)
    if not 0 <= value < 1:
        raise ValueError(f"{type(obj).__name__}.{name} must be in [0, 1), got {value}")


def to_dict(cfg) -> dict:
    """A config as plain JSON-compatible data."""
    return json_ready(dataclasses.asdict(cfg))


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested dict as one level of dotted keys: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out = {}
    for k, v in d.items():
        out |= flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v}
    return out


def json_ready(value):
    """Tuples as lists and paths as strings, as JSON stores them."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def from_dict(cls, data: dict):
    """Rebuild config dataclass ``cls`` from :func:`to_dict`'s output (validation included)."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
    kwargs = {name: _decode(hints[name], value) for name, value in data.items()}
    return cls(**kwargs)


def _decode(tp, value):
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        return _decode(inner[0], value)
    if origin is tuple:
        return tuple(value)
    if tp is Path:
        return Path(value)
    return value
