"""Typed configs: nested dataclasses with dotted command-line overrides and dict round trips.

Every config in md-bench is a tree of dataclasses whose leaves are ``int``, ``float``, ``bool``, ``str``
or tuples of those. ``apply_overrides(cfg, ["agent.horizon=10"])`` sets leaves by dotted path, parsing
the value by the field's declared type; unknown keys and unparsable values raise ``UserError``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from md_bench.errors import UserError

__all__ = ["apply_overrides", "diff", "flatten", "from_dict", "overlay", "parse_value", "to_dict"]

T = TypeVar("T")
_TRUE, _FALSE = {"true", "1", "yes", "on"}, {"false", "0", "no", "off"}


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain JSON-able data (tuples become lists)."""
    return dataclasses.asdict(cfg)


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Turn JSON data or a command-line string into a value of type ``tp``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            return None
        return _coerce(value, options[0], key)
    if origin is tuple:
        args = typing.get_args(tp)
        items = value.split(",") if isinstance(value, str) else list(value)
        items = [i for i in items if not (isinstance(i, str) and i.strip() == "")]
        elem = args[0] if args else str
        return tuple(_coerce(i.strip() if isinstance(i, str) else i, elem, key) for i in items)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise UserError(f"config key {key!r} is a section; set one of its fields, e.g. {key}.<field>=...")
        return from_dict(tp, value, prefix=f"{key}.")
    if tp is bool:
        if isinstance(value, bool):
            return value
        text = str(value).lower()
        if text in _TRUE | _FALSE:
            return text in _TRUE
        raise UserError(f"config key {key!r} takes true or false, got {value!r}")
    if tp in (int, float):
        try:
            number = float(value) if tp is float else _to_int(value)
        except (TypeError, ValueError):
            raise UserError(  # noqa: B904 - the parse error is the message
                f"config key {key!r} takes a{'n integer' if tp is int else ' number'}, got {value!r}"
            )
        if not math.isfinite(number):  # inf or nan would reach the loop (e.g. an int() of the ratio)
            raise UserError(f"config key {key!r} takes a finite number, got {value!r}")
        return number
    if tp is str:
        return str(value)
    raise TypeError(f"unsupported config field type {tp!r} at {key}")


def _to_int(value: Any) -> int:
    if isinstance(value, bool):
        raise ValueError(value)
    if isinstance(value, int):
        return value
    number = float(value)  # accepts "1e6"
    if not number.is_integer():
        raise ValueError(value)
    return int(number)


def from_dict(cls: type[T], data: Mapping[str, Any], prefix: str = "") -> T:
    """Build ``cls`` from nested dicts; keys not in the dataclass raise UserError."""
    types_ = _field_types(cls)
    unknown = sorted(set(data) - set(types_))
    if unknown:
        raise UserError(
            f"unknown config key {prefix + unknown[0]!r}; allowed: {', '.join(prefix + k for k in types_)}"
        )
    kwargs = {k: _coerce(v, types_[k], prefix + k) for k, v in data.items()}
    return cls(**kwargs)


def overlay(base: Mapping[str, Any], top: Mapping[str, Any], keep_extra: bool = True) -> dict[str, Any]:
    """``base`` with every value ``top`` has, nested sections merged key by key.

    ``keep_extra``: keys only ``top`` has are kept (else dropped: e.g. keys a later version removed).
    """
    out = dict(base)
    for key, value in top.items():
        if key in out and isinstance(out[key], Mapping) and isinstance(value, Mapping):
            out[key] = overlay(out[key], value, keep_extra)
        elif key in out or keep_extra:
            out[key] = value
    return out


def flatten(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted-path view of every leaf of a config or its dict form: ``{"agent.horizon": 15, ...}``."""
    items = (
        cfg.items()
        if isinstance(cfg, Mapping)
        else ((f.name, getattr(cfg, f.name)) for f in dataclasses.fields(cfg))
    )
    out: dict[str, Any] = {}
    for name, value in items:
        if dataclasses.is_dataclass(value) or isinstance(value, Mapping):
            out.update(flatten(value, f"{prefix}{name}."))
        else:
            out[prefix + name] = list(value) if isinstance(value, tuple) else value
    return out


def parse_value(cfg: Any, key: str, text: str) -> Any:
    """Parse ``text`` as the type of the leaf at dotted path ``key`` (UserError if there is none)."""
    node, parts = cfg, key.split(".")
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(node):
            raise UserError(f"config key {'.'.join(parts[:i])!r} is a value, not a section")
        types_ = _field_types(type(node))
        if part not in types_:
            here = ".".join(parts[:i])
            allowed = ", ".join((f"{here}.{k}" if here else k) for k in types_)
            raise UserError(f"unknown config key {key!r}; allowed at this level: {allowed}")
        if i == len(parts) - 1:
            if dataclasses.is_dataclass(getattr(node, part)):
                raise UserError(
                    f"config key {key!r} is a section; set one of its fields, e.g. {key}.<field>=..."
                )
            return _coerce(text, types_[part], key)
        node = getattr(node, part)
    raise UserError(f"empty config key in {key!r}")


def _replace(cfg: Any, parts: list[str], value: Any) -> Any:
    if len(parts) == 1:
        return dataclasses.replace(cfg, **{parts[0]: value})
    child = _replace(getattr(cfg, parts[0]), parts[1:], value)
    return dataclasses.replace(cfg, **{parts[0]: child})


def apply_overrides(cfg: T, overrides: Iterable[str]) -> T:
    """Return a copy of ``cfg`` with each ``dotted.key=value`` applied in order."""
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"override {item!r} is not of the form key=value (e.g. agent.horizon=10)")
        key = key.strip()
        value = parse_value(cfg, key, text.strip())
        cfg = _replace(cfg, key.split("."), value)
        if hasattr(cfg, "validate"):
            cfg.validate()
    return cfg


def diff(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """Leaves that differ between two flattened configs, as (key, a, b)."""
    keys = sorted(set(a) | set(b))
    return [(k, a.get(k), b.get(k)) for k in keys if a.get(k) != b.get(k)]
