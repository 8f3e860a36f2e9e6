"""Validation helpers of the config dataclasses, and their JSON round trip."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path

# Precision and compilation settings; what "auto" resolves to is mimicd.hardware's rule.
AMP_CHOICES = ("auto", "none", "bf16")
COMPILE_CHOICES = ("auto", "true", "false")


def positive(obj, *names: str, most: int | None = None) -> None:
    """Each field named is an integer >= 1 (and <= ``most``, where given)."""
    for name in names:
        value = getattr(obj, name)
        if value < 1 or (most is not None and value > most):
            bound = f"in [1, {most}]" if most is not None else ">= 1"
            raise ValueError(f"{type(obj).__name__}.{name} must be {bound}, got {value}")


def choice(obj, name: str, choices) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{type(obj).__name__}.{name} must be one of {choices}, got {value!r}")


def fraction(obj, name: str) -> None:
    value = getattr(obj, name)
    if not 0 <= value < 1:
        raise ValueError(f"{type(obj).__name__}.{name} must be in [0, 1), got {value}")


def compile_setting(value) -> str:
    """A compile setting as ``"auto"``, ``"true"`` or ``"false"`` (booleans and any case
    accepted, as YAML and the command line give them)."""
    text = str(value).lower()
    if text not in COMPILE_CHOICES:
        raise ValueError(f"compile must be one of {COMPILE_CHOICES}, got {value!r}")
    return text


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


def from_dict(cls, data: dict, where: str | None = None):
    """Rebuild config dataclass ``cls`` from :func:`to_dict`'s output, type-checked field by
    field before the dataclass's own validation runs: a value of the wrong type (a width of
    ``"abc"``, a horizon of ``[8]``) is a ``ValueError`` naming the field, never a TypeError
    from deep inside."""
    where = where or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    data = dict(data)
    rename(data, getattr(cls, "RENAMED", {}))  # a stored run's old field names
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{where}: unknown fields {sorted(map(str, unknown))}")
    kwargs = {name: _decode(hints[name], value, f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, OverflowError) as e:  # a check the field types alone do not make
        raise ValueError(f"{where}: {e}") from e


def rename(data: dict, renamed: dict[str, str]) -> list[str]:
    """Move, in place, each value of nested mapping ``data`` found under an old dotted name of
    ``renamed`` (``"num_threads"``, ``"grasp_cue"``) to its new one (``"threads"``,
    ``"expert.grasp_cue"``), unless the new one is given too; returns the old names moved."""
    moved = []
    for old, new in renamed.items():
        *up, name = old.split(".")
        src = data
        for part in up:
            src = src.get(part) if isinstance(src, dict) else None
        if not isinstance(src, dict) or name not in src:
            continue  # nothing under the old name: data is left as it is
        *up, last = new.split(".")
        dst = data
        for part in up:
            dst = dst.setdefault(part, {}) if isinstance(dst, dict) else None
        if isinstance(dst, dict) and last not in dst:
            dst[last] = src.pop(name)
            moved.append(old)
    return moved


def renamed_fields(cls, prefix: str = "") -> dict[str, str]:
    """Every field of config dataclass ``cls`` (its nested configs too) that was once called
    otherwise, as dotted ``old -> new`` (each class's ``RENAMED``); :func:`from_dict` reads
    the old names, ``recipes/_cli.py`` the old flags and config files."""
    out = {f"{prefix}{old}": f"{prefix}{new}" for old, new in getattr(cls, "RENAMED", {}).items()}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out |= renamed_fields(hints[f.name], f"{prefix}{f.name}.")
    return out


def _decode(tp, value, where: str):
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        errors = []
        for a in inner:
            try:
                return _decode(a, value, where)
            except ValueError as e:
                errors.append(e)
        raise errors[0]
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"{where}: must be one of {list(args)}, got {value!r}")
        return value
    if origin is tuple or tp is tuple:
        if not isinstance(value, list | tuple):
            raise _wrong(where, "a list", value)
        if args and args[-1] is Ellipsis:
            return tuple(_decode(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ValueError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _decode(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin in (list, dict) or tp in (list, dict):
        if not isinstance(value, origin or tp):
            raise _wrong(where, f"a {(origin or tp).__name__}", value)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise _wrong(where, "true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _wrong(where, "an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _wrong(where, "a number", value)
        return float(value)
    if tp is str or tp is Path:
        if not isinstance(value, str):
            raise _wrong(where, "a string", value)
        return Path(value) if tp is Path else value
    return value


def _wrong(where: str, expected: str, value) -> ValueError:
    shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
    return ValueError(f"{where}: expected {expected}, got {shown} ({type(value).__name__})")
