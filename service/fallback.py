"""The fallback served when a plan misses its deadline (or its worker fails).

The planner's own fallback (what `Planner.plan` serves when no branch survives): brake at the
ego's `a_min` from the observed state, over the horizon, at `dt_out` — or, with crossings,
where braking would stop inside a zone, clear it (`Planner.abandoned`, docs/PLANNER.md §8).
"""

from __future__ import annotations

from typing import Any

from planner import Belief, Observation, Planner, PlannerConfig, Status, Visibility
from planner import braking_plan as _braking
from planner.crossing import Crossing
from planner.planners import plan_view
from planner.smoothing import SmoothingStatus, not_applied
from planner.visibility import DEFAULT_VISIBILITY


def braking_plan(
    config: PlannerConfig,
    obs: Observation,
    hidden: float | Belief,
    reason: str,
    elapsed_ms: float,
    visibility: Visibility | None = None,
    crossings: tuple[Crossing, ...] = (),
) -> dict[str, Any]:
    """The PLAN document of braking at `a_min` from `obs.ego` (with `crossings`, of the
    fallback that is safe now: braking, or clearing a crossing), with status `fallback`;
    `hidden` is the hidden set's lower end, or a belief (a session's, or a stateless plan's
    crossings); `visibility` the model the plan would have used. The belief's crossings are
    reported as a plan reports them (`hidden.crossings`)."""
    belief = hidden if isinstance(hidden, Belief) else Belief(float(hidden))
    if crossings:  # braking may stop in a zone: the planner's own choice of fallback
        vis = visibility or DEFAULT_VISIBILITY
        planner = Planner(config, vis, "contingency", smoothing=False, crossings=crossings)
        plan = planner.abandoned(obs, belief, reason)
    else:
        plan = _braking(config, obs, belief.nearest, Status.FALLBACK, reason)
        plan.tracked, plan.warnings, plan.ignored = belief.tracked, belief.warnings, obs.ignored
        plan.crossings = belief.crossings
    if visibility is not None:
        plan.visibility = plan_view(visibility, obs)[1]
    plan.plan_ms = elapsed_ms
    plan.smoothing = not_applied(SmoothingStatus.SKIPPED, "the plan was abandoned for braking")
    return plan.to_dict()
