"""Config overrides from the command line: ``--set SECTION.FIELD=VALUE`` on frozen dataclasses.

A value is read as JSON where it parses (``3e-4``, ``48``, ``true``, ``null``, ``[1, 2]``) and
as a string otherwise, then checked against the field it replaces: unknown fields and values of
the wrong kind are one-line ``ValueError``s, and the dataclass's own validation runs on the
result.
"""

from __future__ import annotations

import dataclasses
import json
import numbers
from typing import Any, TypeVar

__all__ = ["override", "parse_sets"]

_Config = TypeVar("_Config")


def parse_sets(items: list[str] | None) -> dict[str, dict[str, Any]]:
    """``["train.lr=3e-4", "window.glimpse_px=48", "steps=7"]`` -> ``{"train": {"lr": 3e-4},
    "window": {"glimpse_px": 48}, "": {"steps": 7}}`` (``""``: a top-level field)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items or ():
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--set takes FIELD=VALUE or SECTION.FIELD=VALUE, got {item!r}")
        section, _, name = key.strip().rpartition(".")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out.setdefault(section, {})[name] = value
    return out


def override(cfg: _Config, values: dict[str, Any], where: str = "") -> _Config:
    """``cfg`` (a dataclass) with ``values`` replacing its fields, each checked against the kind
    of the value it replaces."""
    if not values:
        return cfg
    names = {f.name: f for f in dataclasses.fields(cfg)}
    prefix = f"{where}." if where else ""
    changes = {}
    for name, value in values.items():
        if name not in names:
            raise ValueError(f"unknown field {prefix}{name}; {where or 'the config'} has "
                             f"{', '.join(names)}")
        current = getattr(cfg, name)
        if current is None:  # an optional field: its annotation says what it holds
            kind = str(names[name].type)
            current = 0.0 if "float" in kind else (0 if "int" in kind else "")
            if value is None:
                changes[name] = None
                continue
        changes[name] = _coerce(current, value, f"{prefix}{name}")
    try:
        return dataclasses.replace(cfg, **changes)
    except TypeError as exc:
        raise ValueError(f"bad value for {where or 'the config'}: {exc}") from None


def _coerce(current, value, name: str):
    """``value`` as the kind of ``current`` (the field's present value)."""
    def bad(want: str):
        return ValueError(f"{name} takes {want}, got {value!r}")

    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(current, numbers.Integral):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise bad("an integer")
        return int(value)
    if isinstance(current, numbers.Real):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise bad("a number")
        return float(value)
    if isinstance(current, tuple):
        if not isinstance(value, list):
            raise bad(f"a list like {json.dumps(_plain(current))}")
        if current and dataclasses.is_dataclass(current[0]):
            kind = type(current[0])
            try:
                return tuple(kind(**v) if isinstance(v, dict) else kind(*v) for v in value)
            except TypeError as exc:
                raise ValueError(f"{name}: {exc}") from None
        return tuple(value)
    if isinstance(current, str):
        if isinstance(value, bool) or not isinstance(value, str | numbers.Real):
            raise bad("a string")
        return value if isinstance(value, str) else json.dumps(value)
    if dataclasses.is_dataclass(current):
        if not isinstance(value, dict):
            raise bad("an object of its fields")
        return override(current, value, name)
    return value


def _plain(x):
    if dataclasses.is_dataclass(x):
        return dataclasses.asdict(x)
    if isinstance(x, tuple):
        return [_plain(v) for v in x]
    return x
