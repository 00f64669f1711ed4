"""The simulator's exceptions; they need nothing but the standard library."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario file or document is malformed; the message names the field."""


class SumoError(RuntimeError):
    """SUMO cannot be driven as asked (no such scenario, the ego never departs, a step length
    that does not divide the planning cycle, a step method that is not ballistic)."""
