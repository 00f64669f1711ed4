"""The braking fallback served when a plan misses its deadline (or its worker fails).

The planner's own fallback (`planner.braking_plan`, what `Planner.plan` serves when no branch
survives): brake at the ego's `a_min` from the observed state, over the horizon, at `dt_out`.
"""

from __future__ import annotations

from typing import Any

from planner import Observation, PlannerConfig, Status
from planner import braking_plan as _braking
from planner.smoothing import SmoothingStatus, not_applied


def braking_plan(config: PlannerConfig, obs: Observation, hidden_lower: float,
                 reason: str, elapsed_ms: float) -> dict[str, Any]:
    """The PLAN document of braking at `a_min` from `obs.ego`, with status `fallback`."""
    plan = _braking(config, obs, hidden_lower, Status.FALLBACK, reason)
    plan.plan_ms = elapsed_ms
    plan.smoothing = not_applied(SmoothingStatus.SKIPPED, "the plan was abandoned for braking")
    return plan.to_dict()
