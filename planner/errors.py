"""The planner's exceptions.

    HopeplanError            base of everything the planner raises on purpose
    ├── ConfigError          a configuration, visibility model or state is invalid (names the field)
    └── SmoothingError       the smoothing QP could not be set up

"No feasible branch" is not an exception: it is the normal `fallback` result of a plan.
"""

from __future__ import annotations

import math
from typing import Any


class HopeplanError(Exception):
    """Base class of the planner's exceptions."""


class ConfigError(HopeplanError, ValueError):
    """Invalid input; `field` names the offending field (dotted path)."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class SmoothingError(HopeplanError):
    """The smoothing QP could not be built."""


def checked_number(field: str, value: Any, lo: float = -1e7, hi: float = 1e7) -> float:
    """`value` as a float if it is a finite number in `[lo, hi]`, else a ConfigError naming
    `field` (booleans are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(field, f"must be a number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(field, "must be finite")
    if not lo <= value <= hi:
        raise ConfigError(field, f"must be a finite number in [{lo}, {hi}], got {value}")
    return value
