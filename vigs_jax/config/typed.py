"""The generic validator: a (YAML) mapping -> a tree of frozen dataclasses, and back.

Each section of a config is a frozen dataclass whose fields are the section's keys;
a field's annotation is its type and its default the default value. :func:`parse`
walks the fields, so the schema is the dataclasses themselves (no second table of
types keyed by leaf name that can drift from them). Supported annotations:

* ``float`` (ints are widened; bools, strings and non-finite numbers refused),
* ``int`` (an integral float such as YAML's ``1e3`` is accepted as the int),
* ``bool``, ``str``, ``Literal[...]`` (a closed set of choices),
* ``tuple[float, ...]`` of fixed length (a YAML list; stored as a tuple so that
  sections stay hashable),
* unions of the above (``str | None``, ``float | tuple[float, float, float]``),
* a nested section dataclass (a YAML mapping).

Unknown keys are refused naming the allowed ones; every message names the dotted
key and the offending value (:class:`ConfigError`).
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, Union


class ConfigError(ValueError):
    """A config value is missing, unknown, of the wrong type or non-physical."""


def require(cond: bool, key: str, value: Any, limit: str) -> None:
    """Raise ``'key' = value is out of range: must be limit`` unless ``cond``."""
    if not cond:
        raise ConfigError(f"'{key}' = {value!r} is out of range: must be {limit}")


@functools.lru_cache(maxsize=None)
def _hints(cls) -> dict:
    # the annotations are strings (from __future__ import annotations): resolve once per class
    return typing.get_type_hints(cls)


def section_keys(cls) -> tuple:
    """The keys a section accepts, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(cls) if f.init)


def parse(cls, user: Any, prefix: str = ""):
    """An instance of the section dataclass ``cls`` from the mapping ``user`` over its
    defaults. ``prefix`` is the dotted path of this section ('' at the top, else
    'scene.particles.') used in messages."""
    if user is None:
        user = {}
    if not isinstance(user, Mapping):
        if not prefix:
            raise ConfigError(f"a config must be a mapping at the top level, got {type(user).__name__}")
        raise ConfigError(f"'{prefix[:-1]}' must be a mapping, got {user!r}")
    names = section_keys(cls)
    hints = _hints(cls)
    kw = {}
    for k, v in user.items():
        key = f"{prefix}{k}"
        if k not in names:
            raise ConfigError(f"unknown key '{key}' (allowed here: {', '.join(names)})")
        kw[k] = coerce(key, hints[k], v)
    return cls(**kw)


def _describe(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(map(repr, typing.get_args(tp)))
    if origin is tuple:
        return f"a {len(typing.get_args(tp))}-vector"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            type(None): "null"}.get(tp, getattr(tp, "__name__", str(tp)))


def coerce(key: str, tp, v: Any) -> Any:
    """``v`` checked against (and converted to) the annotation ``tp``; ``key`` names it."""
    if dataclasses.is_dataclass(tp):
        return parse(tp, v, key + ".")
    origin = typing.get_origin(tp)
    if origin is Union or origin is types.UnionType:
        alts = typing.get_args(tp)
        if v is None and type(None) in alts:
            return None
        if isinstance(v, (list, tuple)):   # a vector: its own, more precise message
            for a in alts:
                if typing.get_origin(a) is tuple:
                    return coerce(key, a, v)
        for a in alts:
            if a is type(None):
                continue
            try:
                return coerce(key, a, v)
            except ConfigError:
                pass
        raise ConfigError(f"'{key}' must be {' or '.join(_describe(a) for a in alts)}, got {v!r}")
    if origin is Literal:
        choices = typing.get_args(tp)
        if isinstance(v, bool) or v not in choices:
            raise ConfigError(f"'{key}' = {v!r} is not one of {choices}")
        return v
    if origin is tuple:
        n = len(typing.get_args(tp))
        if (not isinstance(v, (list, tuple)) or len(v) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise ConfigError(f"'{key}' as a vector must have {n} numbers, got {v!r}")
        return tuple(coerce(f"{key}[{i}]", a, x) for i, (a, x) in enumerate(zip(typing.get_args(tp), v)))
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"'{key}' must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f"'{key}' must be finite, got {v!r}")
        return v
    if tp is int:
        # YAML 1.2 reads 1e3 as a float: an integral one is the integer the user meant
        if isinstance(v, float) and math.isfinite(v) and v == int(v):
            return int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"'{key}' must be an integer, got {v!r}")
        return v
    if tp is bool:
        if not isinstance(v, bool):
            raise ConfigError(f"'{key}' must be true or false, got {v!r}")
        return v
    if tp is str:
        if not isinstance(v, str):
            raise ConfigError(f"'{key}' must be a string, got {v!r}")
        return v
    if tp is Any:
        return v
    raise TypeError(f"config schema: unsupported annotation {tp!r} of '{key}'")


def to_dict(obj) -> Any:
    """A section tree back as plain YAML data (mappings, lists, scalars), in field order."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple):
        return [to_dict(x) for x in obj]
    return obj


class ItemAccess:
    """Read-only ``section["key"]`` access for callers written against the old dict
    configs (natural convection's scripts and tests); new code uses attributes."""

    def __getitem__(self, key: str):
        if key not in section_keys(type(self)):
            raise KeyError(key)
        return getattr(self, key)


def nest_dotted(d: Mapping) -> dict:
    """``d`` with every dotted key ('fluid.coupling_interval': 5) expanded into nested
    mappings and merged with the nested spelling, so the two spellings mean the same."""
    out: dict = {}
    for k, v in d.items():
        v = nest_dotted(v) if isinstance(v, Mapping) else v
        if isinstance(k, str) and "." in k:
            for part in reversed(k.split(".")):
                v = {part: v}
            k, v = next(iter(v.items()))
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = v
    return out


def deep_update(base: Mapping, upd: Mapping) -> dict:
    """A copy of ``base`` with ``upd`` merged in (mappings recursively, leaves replaced);
    dotted keys in either are expanded first (:func:`nest_dotted`)."""
    out = nest_dotted(base)
    for k, v in nest_dotted(upd).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = v
    return copy.deepcopy(out)
