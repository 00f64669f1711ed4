"""The hope/prepare trajectory tree (Algorithm 1 of the paper), vectorised per level.

A level is a batch of candidate segments (`[parents × (Q + 1)]`: `Q` sampled quartics and the
brake action from every kept parent). Checks are pure functions returning boolean masks
(`planner.checks` on the lane, `planner.crossing_checks` with crossings):

- feasibility: `v` and `a` within the ego's limits over the whole segment (exact);
- hope: no contact with the seen participants' constant-velocity predictions;
- prepare: from the state at every planning instant inside the segment, the fallback (hold the
  acceleration one cycle, then brake at `a_min`) stays clear of the reachable sets of the
  hoped-for world at that instant: seen participants braking from their predicted states, hidden
  ones standing at the hidden set's lower end after *seeing nothing* along the branch,
  `h = max(h0, running max of fov_end(p))`;
- first-level safety (level 0): the first segment followed by braking now never touches the
  reachable sets from the current observation (every evolution of the others).

With crossings (`planner.crossing`, docs/PLANNER.md §8) every node also has an accelerate
action and, from the second level on, one clearing action per crossing (accelerate until the
cycle at which the rear is out of its zone, then brake: the clearing fallback, so that a branch
can follow it). Hope keeps the ego's zone occupancy clear of the seen crossing vehicles, and
prepare and the first level ask for *some* fallback — stop, or clear a zone — safe at each
instant (`planner.conflict`).

Pruning keeps the cheapest candidate per bin of end velocity over the range reached at that
level. The plan is the cheapest leaf's branch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.checks import World, check_hope, check_prepare
from planner.config import PlannerConfig
from planner.conflict import targets
from planner.crossing_checks import (
    check_first_level,
    check_hope_crossings,
    check_prepare_crossings,
    hidden_end,
)
from planner.segments import (
    Segments,
    accel_actions,
    brake_actions,
    clear_actions,
    cost,
    extrema,
    feasible,
    quartic_actions,
    sample_targets,
)
from planner.visibility import Visibility


@dataclass(frozen=True, slots=True)
class Checks:
    """Which conditions a candidate must pass (the three planners differ only here)."""

    prepare: bool
    first_level: bool


HOPE_ONLY = Checks(prepare=False, first_level=False)


CONTINGENCY = Checks(prepare=True, first_level=True)


@dataclass(slots=True)
class LevelStats:
    candidates: int
    feasible: int
    hope: int
    prepared: int
    kept: int

    def to_dict(self) -> dict[str, int]:
        return {
            "candidates": self.candidates,
            "feasible": self.feasible,
            "hope": self.hope,
            "prepared": self.prepared,
            "kept": self.kept,
        }


@dataclass(slots=True)
class Branch:
    """The chosen branch: one segment per level with the level's start time."""

    segments: list[Segments]
    starts: list[float]
    cost: float

    def sample(
        self, times: np.ndarray, joints: str = "left"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(p, v, a)` at relative `times`; at a joint between levels the `left` limit (the
        state the ego reaches; what is served) or the `right` one (the next level's start)."""
        return sample_branch(self.segments, self.starts, times, joints)


@dataclass(slots=True)
class TreeResult:
    branch: Branch | None
    levels: list[LevelStats] = field(default_factory=list)


def sample_branch(
    segments: list[Segments], starts: list[float], times: np.ndarray, joints: str = "left"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The branch's state at relative `times`. A time within 1e-9 s of a joint belongs to the
    level on the `joints` side of it (so a joint time that float rounding moves a hair is not
    read as the other level)."""
    if joints not in ("left", "right"):
        raise ValueError(f"joints: must be 'left' or 'right', got {joints!r}")
    # Each time's level, at once: past the start of level k (by the joint rule), level k.
    tol = 1e-9 if joints == "left" else -1e-9
    level = np.searchsorted(
        np.asarray(starts[1:], dtype=float) + tol,
        times,
        side="left" if joints == "left" else "right",
    )
    one = Segments.concat(segments, T=0.0).take(level)
    duration = np.array([seg.T for seg in segments])[level]
    local = np.clip(times - np.asarray(starts, dtype=float)[level], 0.0, duration)
    return one.state_at(local)


def prune(v_end: np.ndarray, cum_cost: np.ndarray, bins: int) -> np.ndarray:
    """Indices of the cheapest candidate per bin of end velocity (over the range reached), in
    the order of the bins; of equally cheap ones the first."""
    n = v_end.size
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = v_end.min(), v_end.max()
    width = (hi - lo) / bins
    b = (
        np.zeros(n, dtype=np.int64)
        if width <= 1e-12
        else np.minimum(((v_end - lo) / width).astype(np.int64), bins - 1)
    )
    # One pass instead of a sort: each bin's lowest cost, then its first candidate at that cost.
    best = np.full(bins, np.inf)
    np.fmin.at(best, b, cum_cost)
    cheapest = np.flatnonzero(cum_cost == best[b])
    first = np.full(bins, n)
    np.minimum.at(first, b[cheapest], cheapest)
    return first[first < n]


def keep_chain(
    keep: np.ndarray, rows: np.ndarray, brake: int | None
) -> tuple[np.ndarray, int | None]:
    """The kept candidates (indices into `rows`, the candidates that passed) with the brake
    chain's: the brake action of the node that braked at every level before (`brake`, its
    index among all candidates; None once the chain failed a check). Pruning keeps the
    cheapest node per velocity bin, and a cheaper node in the brake chain's bin may have no
    future the brake chain has: kept, braking at every level is always a branch whenever it
    passes every check. Returns the chain's index among the kept (None: it failed)."""
    if brake is None:
        return keep, None
    at = np.flatnonzero(rows == brake)
    if at.size == 0:
        return keep, None
    where = np.flatnonzero(keep == at[0])
    if where.size:
        return keep, int(where[0])
    return np.append(keep, at[0]), int(keep.size)


def build_tree(
    p0: float,
    v0: float,
    a0: float,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    checks: Checks,
) -> TreeResult:
    """Build the tree from the ego state and return the cheapest leaf's branch."""
    lim = cfg.ego_limits
    q = cfg.samples
    par_p = np.array([p0], dtype=float)
    par_v = np.array([v0], dtype=float)
    par_a = np.array([a0], dtype=float)
    par_cost = np.zeros(1)
    par_g = np.array([-np.inf])  # the farthest view end along each branch (see check_prepare)
    crossing = bool(world.crossings)
    # each branch's hidden edges of the crossings (see check_prepare_crossings)
    par_hc = np.array([[cw.h0 for cw in world.crossings]], dtype=float).reshape(1, -1)
    history: list[tuple[Segments, np.ndarray]] = []  # kept segments and their parents
    stats: list[LevelStats] = []
    t_max = cfg.horizon
    chain: int | None = 0  # the parent that braked at every level so far (see `keep_chain`)
    last_start = cfg.level_starts[-1]
    for start, T in zip(cfg.level_starts, cfg.level_durations, strict=True):
        n_par = par_p.size
        v_f, t_f = sample_targets(
            par_v,
            par_a,
            q,
            cfg.v_des,
            lim.v_max,
            lim.a_min,
            lim.a_max,
            t_min=min(cfg.t_p, T),
            t_max=t_max,
        )
        rep = lambda x: np.repeat(x, q)  # noqa: E731
        quart = quartic_actions(rep(par_p), rep(par_v), rep(par_a), v_f.ravel(), t_f.ravel(), T)
        brake = brake_actions(par_p, par_v, lim.a_min, T)
        parts = [quart, brake]
        parents = [np.repeat(np.arange(n_par), q), np.arange(n_par)]
        if crossing:  # the clearing fallback's first part
            parts.append(accel_actions(par_p, par_v, lim.a_max, lim.v_max, T))
            parents.append(np.arange(n_par))
        if crossing and start > 0.0:  # and all of it after its held cycle, braking included
            for x in targets(world.crossings, world.ego_length)[1:]:
                clear, which = clear_actions(par_p, par_v, x, lim.a_max, lim.a_min, cfg.t_p, T)
                parts.append(clear)
                parents.append(which)
        seg = Segments.concat(parts, T)
        parent = np.concatenate(parents)
        v_lo, v_hi, a_lo, a_hi = ext = extrema(seg)
        ok = feasible(seg, lim.v_max, lim.a_min, lim.a_max, ext=ext)
        if start == 0.0 and not (
            lim.a_min - 1e-9 <= a0 <= lim.a_max + 1e-9 and -1e-9 <= v0 <= lim.v_max + 1e-9
        ):
            ok[: n_par * q] = False  # quartics would start outside the limits: only braking
            ok[n_par * (q + 1) :] = False
        n_feas = int(ok.sum())
        rows = np.flatnonzero(ok)
        index = np.arange(len(seg))
        is_brake = (index >= n_par * q) & (index < n_par * (q + 1))  # after the quartics
        ok[rows] = check_hope(seg.take(rows), start, world, cfg, is_brake[rows])
        if any(cw.d.size for cw in world.crossings):  # (hope sees no one else there)
            rows = np.flatnonzero(ok)
            ok[rows] = check_hope_crossings(seg.take(rows), start, world)
        n_hope = int(ok.sum())
        g_end = np.full(len(seg), -np.inf)
        if checks.prepare:
            rows = np.flatnonzero(ok)
            if crossing:
                ok_p, g_rows = check_prepare_crossings(
                    seg.take(rows),
                    start,
                    par_g[parent[rows]],
                    par_hc[parent[rows]],
                    world,
                    cfg,
                    vis,
                    (v_lo[rows], v_hi[rows], a_lo[rows], a_hi[rows]),
                )
            else:
                ok_p, g_rows, _ = check_prepare(
                    seg.take(rows),
                    start,
                    par_g[parent[rows]],
                    world,
                    cfg,
                    vis,
                    (v_hi[rows], a_hi[rows]),
                )
            ok[rows] = ok_p
            g_end[rows] = g_rows
        if checks.first_level and start == 0.0:
            rows = np.flatnonzero(ok)
            ok[rows] = check_first_level(seg.take(rows), world, cfg, is_brake[rows])
        # Costs and end states only for the candidates that passed (the rest is never kept).
        rows = np.flatnonzero(ok)
        valid = seg.take(rows)
        cum = par_cost[parent[rows]] + cost(
            valid, cfg.v_des, cfg.lambda_v, par_a[parent[rows]], cfg.dt_out
        )
        p_end, v_end, a_end = valid.end_state()
        keep = prune(v_end, cum, cfg.bins)
        keep, chain = keep_chain(keep, rows, None if chain is None else n_par * q + chain)
        stats.append(LevelStats(len(seg), n_feas, n_hope, rows.size, int(keep.size)))
        if keep.size == 0:
            return TreeResult(None, stats)
        history.append((valid.take(keep), parent[rows[keep]]))
        par_p, par_v, par_a = p_end[keep], v_end[keep], a_end[keep]
        # the kept branches' crossing edges, for their children (the last level has none)
        if crossing and checks.prepare and start != last_start:
            par_hc = hidden_end(valid.take(keep), start, par_hc[parent[rows[keep]]], world, cfg)
        par_cost, par_g = cum[keep], g_end[rows[keep]]
    best = int(np.argmin(par_cost))
    segments: list[Segments] = []
    node = best
    for seg_kept, parents in reversed(history):
        segments.append(seg_kept.take(np.array([node])))
        node = int(parents[node])
    segments.reverse()
    return TreeResult(Branch(segments, list(cfg.level_starts), float(par_cost[best])), stats)
