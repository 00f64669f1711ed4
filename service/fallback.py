"""The braking fallback served when a plan misses its deadline (or its worker fails).

The planner's own fallback (`planner.braking_plan`, what `Planner.plan` serves when no branch
survives): brake at the ego's `a_min` from the observed state, over the horizon, at `dt_out`.
"""

from __future__ import annotations

from typing import Any

from planner import Belief, Observation, PlannerConfig, Status, Visibility
from planner import braking_plan as _braking
from planner.planners import plan_view
from planner.smoothing import SmoothingStatus, not_applied


def braking_plan(
    config: PlannerConfig,
    obs: Observation,
    hidden: float | Belief,
    reason: str,
    elapsed_ms: float,
    visibility: Visibility | None = None,
) -> dict[str, Any]:
    """The PLAN document of braking at `a_min` from `obs.ego`, with status `fallback`;
    `hidden` is the hidden set's lower end, or a belief (a session's, or a stateless plan's
    crossings); `visibility` the model the plan would have used. The belief's crossings are
    reported as a plan reports them (`hidden.crossings`)."""
    belief = hidden if isinstance(hidden, Belief) else Belief(float(hidden))
    plan = _braking(config, obs, belief.nearest, Status.FALLBACK, reason)
    plan.tracked, plan.warnings, plan.ignored = belief.tracked, belief.warnings, obs.ignored
    plan.crossings = belief.crossings
    if visibility is not None:
        plan.visibility = plan_view(visibility, obs)[1]
    plan.plan_ms = elapsed_ms
    plan.smoothing = not_applied(SmoothingStatus.SKIPPED, "the plan was abandoned for braking")
    return plan.to_dict()
