"""Re-verification of a smoothed plan, and what the smoother reports.

The solution's jerks are integrated exactly from the ego state and the result goes through
`planner.trajcheck` — feasibility, hope, and, as the variant requires, first-level safety and
prepare at every planning instant — and its jerk must stay within the limits (or within the
branch's own, where the branch jumps). Only a profile that passes is served.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.checks import World
from planner.config import PlannerConfig
from planner.smoothing.solve import SmoothingStatus
from planner.trajcheck import JerkProfile, verify
from planner.visibility import Visibility

JERK_TOL = 1e-9  # [m/s³] rounding allowed beyond the jerk limits


@dataclass(frozen=True, slots=True)
class SmoothingResult:
    """What the smoother did: the profile to serve (None: serve the branch) and why."""

    profile: JerkProfile | None
    status: SmoothingStatus
    solve_ms: float
    reason: str
    iterations: int = 0

    @property
    def applied(self) -> bool:
        return self.profile is not None

    def to_dict(self) -> dict[str, Any]:
        """The PLAN document's `smoothing` field."""
        return {
            "applied": self.applied,
            "status": str(self.status),
            "solve_ms": round(self.solve_ms, 4),
            "reason": self.reason,
        }


def not_applied(status: SmoothingStatus, reason: str) -> dict[str, Any]:
    """The PLAN document's `smoothing` field when nothing was smoothed."""
    return SmoothingResult(None, status, 0.0, reason).to_dict()


def failure(
    prof: JerkProfile,
    ref: JerkProfile,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    *,
    prepare: bool,
    first_level: bool,
) -> str:
    """`""` if the smoothed `prof` passes every check of its variant, else the first failure
    (`ref`: the reference it was smoothed around, whose jerks may exceed the limits)."""
    why = verify(prof, world, cfg, vis, prepare=prepare, first_level=first_level)
    if why:
        return why
    j = prof.j
    j_lo = np.minimum(cfg.j_min, ref.j) - JERK_TOL
    j_hi = np.maximum(cfg.j_max, ref.j) + JERK_TOL
    if not np.all((j >= j_lo) & (j <= j_hi)):
        k = int(np.argmax(np.maximum(j_lo - j, j - j_hi)))
        return f"jerk {j[k]:.3f} m/s³ outside its limits at t = {prof.t[k]:.2f} s"
    return ""
