"""Smoothing of the tree's chosen branch by a quadratic program (PLANNER.md §7).

The branch is piecewise quartic with kinks in jerk (and jumps in acceleration where a brake
action starts or ends). The smoother refines it in four steps, one module each:

- `model`: the QP on a time grid (constant jerk per piece, exact dynamics), its variables the
  deviations from the branch projected onto the grid (the *reference*), its cost `∫ j²` plus
  the speed reward, formulated once with CasADi;
- `bounds`: the row bounds of a cycle — the limits, hope, and the first-level and prepare
  checks of the tree turned into linear budgets around the reference;
- `solve`: OSQP (warm-started from the previous cycle) finds the active set, DAQP solves
  the QP exactly from it;
- `verify`: the solution's jerks integrated exactly and re-checked by `planner.trajcheck`
  with every check of the variant; only a profile that passes is served.

Anything else — bounds that cross, a solver status other than `solved`, a failed check —
serves the branch, and the result says why.
"""

from __future__ import annotations

import numpy as np

from planner.checks import World
from planner.config import PlannerConfig
from planner.smoothing.bounds import QP_MARGIN, QPBounds
from planner.smoothing.model import QPModel, qp_grid, shared_model
from planner.smoothing.solve import EXACT_STEPS, QPSolution, QPSolver, SmoothingStatus
from planner.smoothing.verify import SmoothingResult, failure, not_applied
from planner.trajcheck import JerkProfile
from planner.tree import Branch
from planner.visibility import Visibility

__all__ = [
    "EXACT_STEPS",
    "QP_MARGIN",
    "QPBounds",
    "QPModel",
    "QPSolution",
    "QPSolver",
    "Smoother",
    "SmoothingResult",
    "SmoothingStatus",
    "not_applied",
    "qp_grid",
]


class Smoother:
    """The smoothing QP of one configuration: set up once, updated and re-solved per cycle."""

    def __init__(
        self,
        cfg: PlannerConfig,
        visibility: Visibility,
        *,
        prepare: bool,
        first_level: bool,
        exact_step: str = "daqp",
    ) -> None:
        self.cfg = cfg
        self.visibility = visibility
        self.prepare = prepare
        self.first_level = first_level
        self.model = shared_model(cfg)
        self.bounds_of = QPBounds(self.model, prepare=prepare, first_level=first_level)
        self.solver = QPSolver(self.model, prepare=prepare, exact_step=exact_step)

    def reference(self, ego: tuple[float, float, float], branch: Branch) -> JerkProfile:
        """The branch projected onto the grid (`QPModel.reference`)."""
        return self.model.reference(ego, branch)

    def linear_cost(self, ref: JerkProfile) -> np.ndarray:
        """The cost's linear term around `ref` (`QPModel.linear_cost`)."""
        return self.model.linear_cost(ref)

    def bounds(
        self, ref: JerkProfile, world: World, vis: Visibility | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The row bounds around `ref` (`QPBounds`), under `vis` (default: the smoother's)."""
        return self.bounds_of(ref, world, vis or self.visibility)

    def smooth(
        self,
        ego: tuple[float, float, float],
        branch: Branch,
        world: World,
        t0: float | None = None,
        vis: Visibility | None = None,
    ) -> SmoothingResult:
        """Refine `branch` from the ego state `(p, v, a)` at time `t0`, under the visibility
        model `vis` the branch was planned with (default: the smoother's own).

        Never returns a profile that failed its checks. With `t0`, the previous cycle's solution
        (shifted by the elapsed time) is the warm start; else OSQP's last iterate is.
        """
        vis = vis or self.visibility
        ref = self.reference(ego, branch)
        q = self.linear_cost(ref)
        lo, hi = self.bounds(ref, world, vis)
        crossed = np.flatnonzero(lo > hi)
        if crossed.size:  # no point meets them; OSQP would refuse them (and print so)
            self.solver.forget()
            kind, i = self.model.tags[int(crossed[0])]
            return SmoothingResult(
                None,
                SmoothingStatus.INFEASIBLE,
                0.0,
                f"bounds cross (lower above upper) in row {kind}[{i}]",
            )
        try:
            sol = self.solver.solve(q, lo, hi, t0, ego, ref)
        except Exception as exc:  # a solver error is a failed solve: serve the branch
            self.solver.forget()
            return SmoothingResult(None, SmoothingStatus.FAILED, 0.0, f"solver error: {exc}")
        if sol.status is not SmoothingStatus.SOLVED or sol.x is None:
            return SmoothingResult(
                None, sol.status, sol.solve_ms, f"solver status {sol.status}", sol.iterations
            )
        j = ref.j + self.model.jerks(sol.x)
        prof = JerkProfile.simulate(self.model.t, ego[0], ego[1], ego[2], j)
        why = failure(
            prof, ref, world, self.cfg, vis, prepare=self.prepare, first_level=self.first_level
        )
        if why:
            return SmoothingResult(
                None, sol.status, sol.solve_ms, f"rejected: {why}", sol.iterations
            )
        return SmoothingResult(prof, sol.status, sol.solve_ms, "", sol.iterations)
