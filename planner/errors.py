"""The planner's exceptions.

    HopeplanError            base of everything the planner raises on purpose
    ├── ConfigError          a configuration, visibility model or state is invalid (names the field)
    └── SmoothingError       the smoothing QP could not be set up

"No feasible branch" is not an exception: it is the normal `fallback` result of a plan.
"""

from __future__ import annotations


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
