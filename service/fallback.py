"""The braking fallback served when a plan misses its deadline (or its worker fails).

Exactly the planner's own fallback: brake at the ego's `a_min` from the observed state, over the
horizon, sampled at `dt_out` (`planner.planners.Planner.plan` does the same when no branch
survives).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planner import Observation, PlannerConfig, Trajectory
from planner.planners import output_times
from planner.segments import brake_actions


def braking_plan(config: PlannerConfig, obs: Observation, hidden_lower: float,
                 reason: str, elapsed_ms: float) -> dict[str, Any]:
    """The PLAN document of braking at `a_min` from `obs.ego`, with status `fallback`."""
    times = output_times(config)
    ego = obs.ego
    seg = brake_actions(np.array([ego.p]), np.array([ego.v]), config.ego_limits.a_min,
                        config.horizon)
    p, v, a = (x[0] for x in seg.state_at(times[None, :]))
    traj = Trajectory.from_samples(config.dt_out, obs.t + times, p, v, a)
    return {
        "status": "fallback",
        "t0": obs.t,
        "reason": reason,
        "trajectory": traj.to_dict(),
        "smoothing": {"applied": False, "status": "skipped"},
        "hidden": {"lower": hidden_lower if math.isfinite(hidden_lower) else None},
        "stats": {"plan_ms": elapsed_ms, "levels": []},
    }
