"""Range checks for config fields: one-line ``ValueError``s naming the field, so a value from
``--set``, a config file or a checkpoint header that would build something absurd (a
million-image history, an infinite learning rate, a NaN scale) is refused before any work."""

from __future__ import annotations

import math
import numbers

__all__ = ["check_bool", "check_int", "check_number"]


def check_int(name: str, value: object, low: int, high: int | None = None) -> None:
    """``ValueError`` unless ``value`` is an integer (not a bool) in ``[low, high]``."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low
            or (high is not None and value > high)):
        span = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {span}, got {value!r}")


def check_number(name: str, value: object, low: float, high: float, *,
                 low_open: bool = False) -> None:
    """``ValueError`` unless ``value`` is a finite real number (not a bool) in ``[low, high]``
    (``(low, high]`` with ``low_open``)."""
    ok = (not isinstance(value, bool) and isinstance(value, numbers.Real)
          and math.isfinite(value) and (value > low if low_open else value >= low)
          and value <= high)
    if not ok:
        span = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{name} must be a finite number in {span}, got {value!r}")


def check_bool(name: str, value: object) -> None:
    """``ValueError`` unless ``value`` is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")
