"""The hope/prepare trajectory tree (Algorithm 1 of the paper), vectorised per level.

A level is a batch of candidate segments (`[parents × (Q + 1)]`: `Q` sampled quartics and the
brake action from every kept parent). Checks are pure functions returning boolean masks:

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

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.config import PlannerConfig
from planner.conflict import safe_fallbacks, targets
from planner.crossing import (
    EGO_LENGTH,
    CrossingWorld,
    accelerated,
    held,
    hope_conflict,
    time_to_cover,
)
from planner.margins import POSITION_SLACK, TIME_SLACK
from planner.reach import (
    MARGIN,
    ego_stop_position,
    fallback_clear_of_hidden,
    fallback_clear_of_seen,
    other_lower,
    other_rest,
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


def _none() -> np.ndarray:
    return np.zeros(0)


@dataclass(frozen=True, slots=True)
class World:
    """What the tree plans against, at the tree's root time (relative time 0).

    Tracked participants (seen before, hidden now: `planner.tracker`) are at `tracked_x` or
    beyond with a speed of at least `tracked_v`; their lowest positions later brake on from
    there. Hope ignores them, as it ignores every hidden participant; the fallback checks count
    them: first-level safety as seen participants braking from `(tracked_x, tracked_v)`, prepare
    at their braking state raised to the farthest view end the branch has had by then (in the
    hoped-for world, having seen nothing there).
    """

    x: np.ndarray  # seen participants' rear positions [m]
    u: np.ndarray  # their velocities [m/s]
    h0: float  # lower end of the untracked hidden set now [m] (inf: nothing can hide)
    tracked_x: np.ndarray = field(default_factory=_none)  # [m]
    tracked_v: np.ndarray = field(default_factory=_none)  # [m/s]
    crossings: tuple[CrossingWorld, ...] = ()  # in the order of their zones
    ego_length: float = EGO_LENGTH  # [m] (only crossings use it)

    def braking_from_now(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and speeds of every participant whose worst case is to brake from now:
        the seen ones and the tracked ones."""
        return (np.concatenate([self.x, self.tracked_x]), np.concatenate([self.u, self.tracked_v]))

    def tracked_at(self, tau: np.ndarray, a_min: float) -> tuple[np.ndarray, np.ndarray]:
        """The tracked participants' lowest positions and speeds at relative times `tau`
        (`[tracked, times]`), braking at `a_min` since now."""
        x, v = self.tracked_x[:, None], self.tracked_v[:, None]
        return other_lower(x, v, tau, a_min), np.maximum(v + a_min * tau, 0.0)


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


def planning_instants(start: float, duration: float, t_p: float) -> np.ndarray:
    """Segment-local times of the planning instants in `(start, start + duration]`."""
    first = math.floor(start / t_p + 1e-9) + 1
    last = math.floor((start + duration) / t_p + 1e-9)
    local = np.arange(first, last + 1) * t_p - start
    if local.size == 0 or local[-1] < duration - 1e-9:
        local = np.append(local, duration)  # the segment's end is always checked
    # An instant within rounding of the end (before or past it) is the end, exactly: a state
    # read just past the end of a braking segment would stand still with zero acceleration,
    # and checks that use the segment's end state for its last instant see that very state.
    local[-1] = duration
    return local


def brake_hope_gap(
    seg: Segments, start: float, x: float, u: float, cfg: PlannerConfig
) -> np.ndarray:
    """Exactly, the least `x + u (start + t) - min_gap - p(t)` over a *brake action* (braking
    at `a_min` to rest, rows of `seg`): the gap to a participant at constant velocity is convex
    while the ego brakes and grows once it rests, so it is least where the ego's speed is the
    participant's (or at the segment's start, or where the ego stops)."""
    a = cfg.ego_limits.a_min
    t_star = np.clip((seg.v0 - u) / -a, 0.0, seg.tau1)
    p_star = seg.p0 + t_star * (seg.v0 + 0.5 * a * t_star)
    return x + u * (start + t_star) - cfg.min_gap - p_star


def check_hope(
    seg: Segments, start: float, world: World, cfg: PlannerConfig, brakes: np.ndarray | None = None
) -> np.ndarray:
    """No contact with the seen participants at constant velocity (`seg` feasible).

    The gap `d(t) = x + u t - p(t)` is sampled every `t_p / 2`. Between two samples either of
    two sound conditions suffices: the gap's dip below the line through the samples is at most
    `max|a_ego| Δt² / 8` (its second derivative is the ego's acceleration, within the limits
    once feasible); or, the ego never reversing, `p(t_{i+1}) ≤ x + u t_i` (exact for a
    standing participant, so a stopped ego close behind one still hopes).

    Most candidates are decided by their end position alone, as the samples would decide them:
    one ending (by `MARGIN`) behind where the participant is at the segment's start never
    reaches it (the ego never reverses, the participant never does either); one ending ahead
    of where the participant is at the segment's end fails at the last sample. Only the rest
    is sampled.

    The rows flagged in `brakes` (brake actions) are decided exactly (`brake_hope_gap`)
    instead: the braking branch is what the next cycle falls back on, and a state the previous
    cycle left within the samples' margin of a participant must keep it.
    """
    ok = np.ones(len(seg), dtype=bool)
    if world.x.size == 0:
        return ok
    if brakes is not None and brakes.any():
        rest = np.flatnonzero(~brakes)
        ok[rest] = check_hope(seg.take(rest), start, world, cfg)
        exact = np.flatnonzero(brakes)
        bs = seg.take(exact)
        for x, u in zip(world.x, world.u, strict=True):
            ok[exact] &= brake_hope_gap(bs, start, x, u, cfg) >= 0.0
        return ok
    m = max(2, math.ceil(seg.T / (cfg.t_p / 2)) + 1)
    tl = np.linspace(0.0, seg.T, m)
    lim = cfg.ego_limits
    dip = max(-lim.a_min, lim.a_max) * (tl[1] - tl[0]) ** 2 / 8.0
    p_end = seg.end_state()[0]
    aheads = [x + u * (start + tl) - cfg.min_gap for x, u in zip(world.x, world.u, strict=True)]
    open_ = np.zeros(len(seg), dtype=bool)
    for ahead in aheads:
        ok &= p_end <= ahead[-1]
        open_ |= p_end + MARGIN > ahead[0]
    rows = np.flatnonzero(ok & open_)
    if rows.size == 0:
        return ok
    p = seg.take(rows).position_at(tl)
    for ahead in aheads:
        d = ahead - p
        chord = np.minimum(d[:, 1:], d[:, :-1]) >= dip
        bracket = p[:, 1:] <= ahead[:-1]
        ok[rows] &= (d[:, 0] >= 0.0) & np.all(chord | bracket, axis=1)
    return ok


def peak_state(seg: Segments, v_hi: np.ndarray, a_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The highest speed and acceleration over the (feasible) segment, its start included:
    `extrema`'s `v_hi`, `a_hi` or the start's; the acceleration at least 0 (the one held after
    the quartic)."""
    return np.maximum(v_hi, seg.v0), np.maximum(np.maximum(a_hi, seg.a0), 0.0)


def stop_bound(
    p_end: np.ndarray, v_top: np.ndarray, a_top: np.ndarray, cfg: PlannerConfig
) -> np.ndarray:
    """Where the fallback from any state of the segment comes to rest, at the most: from its
    end position `p_end` (the ego never reverses) at its `peak_state` `(v_top, a_top)`, as the
    stop position grows with each."""
    lim = cfg.ego_limits
    return ego_stop_position(p_end, v_top, a_top, cfg.t_p, lim.v_max, lim.a_min)


def lead_bound(seg: Segments, p_end: np.ndarray, v_top: np.ndarray, u: float) -> np.ndarray:
    """The most `p(t) - u t` reaches over the (feasible) segment, local `t` in `[0, T]`, for a
    speed `v_top` the ego never exceeds on it: at most its end position (`p` never falls), and
    at most its start position plus `(v_top - u)⁺ T`."""
    return np.minimum(p_end, seg.p0 + np.maximum(v_top - u, 0.0) * seg.T)


def check_prepare(
    seg: Segments,
    start: float,
    g_parent: np.ndarray,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    peaks: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prepare at every planning instant of the segment (`seg` feasible); returns
    `(ok, g at the end, top)`, `top` the segments' `stop_bound` (with `MARGIN`), which the
    crossings' prepare uses as well.

    `g_parent` is the farthest view end the branch has had by the segment's start (`-inf` at
    the root: the view now is in the belief already); in the hoped-for world nothing was seen
    up to there, so an instant's hidden bound is `h = max(h0, g)` and a tracked participant is
    at least at `g` too. `peaks` are the segments' highest speed and acceleration (`extrema`),
    if known.

    The fallback's stop position grows with the position, speed and acceleration it starts
    from, so the one from the segment's end position, highest speed and highest acceleration
    bounds them all: a candidate whose bound clears the hidden bound at the segment's start and
    every participant's position there passes at every instant, and one that fails at the
    segment's end (behind the hidden bound, or past where a participant braking from there
    comes to rest) fails. Only the rest is checked instant by instant.

    With a view whose range ahead never grows (`Visibility.range_nonincreasing`), the bound
    need only clear the hidden bound of the segment's end instead of its start's: the room
    ahead of the ego that an instant's hidden bound leaves, `h - p`, is never less than at the
    end. (The running maximum `h` either takes no new view after the instant, and `p` only
    grows; or it takes a later view `fov_end(p_k)`, whose room `fov_end(p_k) - p_k` is at most
    the instant's own view's, which `h` includes.) The stop from an instant's position at the
    highest speed and acceleration lies the same distance ahead of that position as `top`
    lies ahead of the end.

    Against a seen participant, the stop from each instant must lie behind where the
    participant is at that instant (it only moves on from there, in every evolution). An
    instant's position is at most the end's, and at most the start's plus the highest speed
    times the time since, while the participant gains `u` per second: `lead_bound` takes the
    nearer of the two. A tracked participant is never lower than where it can be at the
    segment's start.
    """
    lim, env = cfg.ego_limits, cfg.env_limits
    gap = cfg.min_gap + MARGIN
    local = planning_instants(start, seg.T, cfg.t_p)
    m = local.size
    pe, ve, ae = seg.held_end()  # (the acceleration the fallback holds: see `held_at`)
    # The ego never reverses, so with a monotone view the farthest one is from the segment's
    # end.
    monotone = vis.monotone
    g = (
        None
        if monotone
        else np.maximum(
            np.maximum.accumulate(vis.fov_end(seg.position_at(local)), axis=1), g_parent[:, None]
        )
    )
    g_end = np.maximum(vis.fov_end(pe), g_parent) if g is None else g[:, -1]
    h_end = np.maximum(g_end, world.h0)
    stop_end = ego_stop_position(pe, ve, ae, cfg.t_p, lim.v_max, lim.a_min)
    v_hi, a_hi = peaks if peaks is not None else extrema(seg)[1::2]
    # The bounds get `MARGIN` of room, so that (computed in another order of floating-point
    # operations) they decide as the instant-by-instant evaluation would.
    v_top, a_top = peak_state(seg, v_hi, a_hi)
    top = stop_bound(pe, v_top, a_top, cfg) + MARGIN
    ok = stop_end - MARGIN <= h_end - gap
    sure = top <= (h_end if vis.range_nonincreasing else np.maximum(g_parent, world.h0)) - gap
    t_end = start + local[-1]
    ahead = top - pe
    for x, u in zip(world.x, world.u, strict=True):
        ok &= stop_end - MARGIN <= other_rest(x + u * t_end, u, env.a_min) - gap
        sure &= lead_bound(seg, pe, v_top, u) + ahead <= x + u * start - gap
    x_tr, v_tr = world.tracked_at(np.array([start, t_end]), env.a_min)
    for (x_start, x_end), (_, v_end) in zip(x_tr, v_tr, strict=True):
        ok &= stop_end - MARGIN <= other_rest(np.maximum(x_end, g_end), v_end, env.a_min) - gap
        sure &= top <= x_start - gap
    rows = np.flatnonzero(ok & ~sure)
    if rows.size == 0:
        return ok, g_end, top
    p, v, a = seg.take(rows).held_at(np.broadcast_to(local, (rows.size, m)))
    g_rows = (
        g[rows]
        if g is not None
        else np.maximum(np.maximum.accumulate(vis.fov_end(p), axis=1), g_parent[rows, None])
    )
    full = np.all(
        fallback_clear_of_hidden(
            p, v, a, cfg.t_p, np.maximum(g_rows, world.h0), lim.v_max, lim.a_min, cfg.min_gap
        ),
        axis=1,
    )
    t_abs = start + local
    for x, u in zip(world.x, world.u, strict=True):  # at its predicted state
        _narrow(full, p, v, a, x + u * t_abs, np.full(m, u), cfg)
    x_tr, v_tr = world.tracked_at(t_abs, env.a_min)
    for x, u in zip(x_tr, v_tr, strict=True):  # braking since now, raised to the branch's view
        _narrow(full, p, v, a, np.maximum(x, g_rows), u, cfg)
    ok[rows] = full
    return ok, g_end, top


def _narrow(
    full: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    cfg: PlannerConfig,
) -> None:
    """Clear `full` (rows) where the fallback from some instant (columns of `p, v, a`) meets a
    participant braking from `x` (per instant, or per row and instant) at speed `u`."""
    sub = np.flatnonzero(full)
    if sub.size:
        lim = cfg.ego_limits
        clear = fallback_clear_of_seen(
            p[sub],
            v[sub],
            a[sub],
            cfg.t_p,
            x[sub] if x.ndim == 2 else x,
            u,
            lim.v_max,
            lim.a_min,
            cfg.env_limits.a_min,
            cfg.min_gap,
        )
        full[sub] = np.all(clear, axis=1)


def check_first_level(
    seg: Segments, world: World, cfg: PlannerConfig, brakes: np.ndarray | None = None
) -> np.ndarray:
    """First segment, then braking now — or, with crossings, any fallback (`first_level_safe`)
    — against every evolution from the current observation. The rows flagged in `brakes`
    (brake actions: the segment and what follows are one braking from its start) are decided
    exactly (`braking_clear`)."""
    ok = first_level_safe(
        seg.T,
        lambda tl: seg.state_at(np.broadcast_to(tl, (len(seg), tl.size)))[0],
        seg.end_state(),
        world,
        cfg,
    )
    if brakes is not None and brakes.any():
        if world.crossings:  # the segment and then any fallback, or braking on (exactly,
            # crossings too), asked only where the first did not pass
            on = np.flatnonzero(brakes & ~ok)
            if on.size:
                stop = fallback_now(seg.p0[on], seg.v0[on], world, cfg, stop_only=True)
                ok[on] = stop >= 0
        else:
            ok[brakes] = braking_clear(seg.p0[brakes], seg.v0[brakes], world, cfg)
    return ok


def first_level_safe(
    T: float,
    positions: Callable[[np.ndarray], np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
    world: World,
    cfg: PlannerConfig,
) -> np.ndarray:
    """First-level safety: the motion over `[0, T]` followed by a fallback is clear of every
    evolution from now — braking (`first_level_clear`), or, with crossings, any fallback of
    `planner.conflict` (the stop's lane check being `first_level_clear`'s)."""
    if not world.crossings:
        return first_level_clear(T, positions, end, world, cfg)
    during = segment_clear(T, positions, world, cfg)  # the first segment's own part, once
    stop_lane = first_level_clear(T, positions, end, world, cfg, during)
    pe, ve, ae = end
    bases = braking_at(T, world, cfg)
    arrivals = [cw.arrival(0.0, cw.h0) for cw in world.crossings]
    H = np.full_like(pe, world.h0)
    ok = np.zeros(pe.shape, dtype=bool)
    if min(float(x) for x in arrivals) >= T:  # no one can arrive during the segment: the
        # bounds settle most rows (braking or accelerating at once from its end, which they
        # allow for)
        lim = cfg.ego_limits
        rest = pe + ve * ve / (-2.0 * lim.a_min)
        v_held = np.maximum(ve + np.minimum(ae, 0.0) * cfg.t_p, 0.0)
        sure = crossings_sure(pe, v_held, rest, rest, T, arrivals, H, world, cfg)
        ok = stop_lane & sure
    rows = np.flatnonzero(~ok)
    if rows.size:
        chosen = safe_fallbacks(
            pe[rows],
            ve[rows],
            ae[rows],
            0.0,
            [(x[rows] if np.ndim(x) else x, u[rows] if np.ndim(u) else u) for x, u in bases],
            H[rows],
            arrivals,
            world.crossings,
            world.ego_length,
            cfg,
            stop_lane=stop_lane[rows],
            lane_before=during[rows],
            offset=T,
            before=lambda t: positions(np.array([t]))[rows, 0],
        )
        ok[rows] = chosen >= 0
    return ok


def braking_at(T: float, world: World, cfg: PlannerConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every seen and tracked participant braking since now, at `T`: the lane's bases of the
    fallbacks after the first level (`planner.conflict`)."""
    env = cfg.env_limits
    xs, us = world.braking_from_now()
    return [
        (
            other_lower(np.asarray(x), np.asarray(u), np.asarray(T), env.a_min),
            np.maximum(u + env.a_min * T, 0.0),
        )
        for x, u in zip(xs.tolist(), us.tolist(), strict=True)
    ]


def fallback_now(
    p: np.ndarray, v: np.ndarray, world: World, cfg: PlannerConfig, stop_only: bool = False
) -> np.ndarray:
    """Per state, the first fallback that is safe *now* against every evolution of the world
    (0: braking, k: clearing the k-th crossing; -1: none), exactly for braking (`braking_clear`).
    Without crossings, braking is the only one."""
    stop_lane = braking_clear(p, v, world, cfg)
    if not world.crossings:
        return np.where(stop_lane, 0, -1)
    arrivals = [cw.arrival(0.0, cw.h0) for cw in world.crossings]
    xs, us = world.braking_from_now()
    zero = np.zeros_like(p)
    chosen = safe_fallbacks(
        p,
        np.minimum(v, cfg.ego_limits.v_max),
        zero,
        0.0,
        list(zip(xs, us, strict=True)),
        np.full_like(p, world.h0),
        arrivals,
        world.crossings,
        world.ego_length,
        cfg,
        stop_lane=stop_lane,
        stop_only=stop_only,
    )
    return chosen


def check_hope_crossings(seg: Segments, start: float, world: World) -> np.ndarray:
    """No zone shared with a seen crossing vehicle at constant speed (`hope_conflict`)."""
    bad = np.zeros(len(seg), dtype=bool)
    for cw in world.crossings:
        hit = hope_conflict(seg.position_at, start, seg.T, cw, world.ego_length)
        if hit.size:
            bad |= hit
    return ~bad


def hidden_along(
    p: np.ndarray,
    t_abs: np.ndarray,
    start: float,
    hc_parent: np.ndarray,
    world: World,
    t_p: float,
    end_only: bool = False,
) -> list[np.ndarray]:
    """Each crossing's hidden edge at the planning instants of the rows (`p`: rows × instants)
    in the hoped-for world, where nothing is seen up the crossing roads: advanced from the
    parent's edges at `start` (`hc_parent`: rows × crossings) as the tracker will advance it,
    observing once every cycle `t_p`. With `end_only`, at the last instant alone (rows).

    The tracker's recursion `h_k = max(h_{k-1} - v_max (Δt + 2 TIME_SLACK), seen_k - slack)`
    (`CrossingTracker.update`) unrolls, with `τ = t (1 + 2 TIME_SLACK / t_p)` the time it
    allows for by the k-th cycle, to `h_k = max(h_parent + v_max τ_start, max_{i ≤ k} (seen_i -
    slack + v_max τ_i)) - v_max τ_k`: a running maximum, computed at once for all instants."""
    stretch = 1.0 + 2.0 * TIME_SLACK / t_p
    tau, tau_start = t_abs * stretch, start * stretch
    out = []
    for j, cw in enumerate(world.crossings):
        lifted = cw.view.seen(p) - POSITION_SLACK + cw.v_max * tau
        first = hc_parent[:, j] + cw.v_max * tau_start
        if end_only:
            out.append(np.maximum(lifted.max(axis=1), first) - cw.v_max * tau[-1])
        else:
            run = np.maximum(np.maximum.accumulate(lifted, axis=1), first[:, None])
            out.append(run - cw.v_max * tau)
    return out


def prepare_safe(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_abs: np.ndarray,
    g: np.ndarray,
    hc: list[np.ndarray],
    world: World,
    cfg: PlannerConfig,
) -> np.ndarray:
    """Prepare with crossings, per state (rows × instants at relative times `t_abs`): some
    fallback is safe against the hoped-for world then — lane participants as in
    `check_prepare`, the crossings' hidden edges `hc` and their seen vehicles at constant speed
    (`CrossingWorld.arrival`)."""
    env = cfg.env_limits
    bases: list[tuple[np.ndarray, np.ndarray]] = [
        (x + u * t_abs, np.full_like(t_abs, u))
        for x, u in zip(world.x.tolist(), world.u.tolist(), strict=True)
    ]
    x_tr, v_tr = world.tracked_at(t_abs, env.a_min)
    bases += [(np.maximum(x, g), u) for x, u in zip(x_tr, v_tr, strict=True)]
    arrivals = [cw.arrival(t_abs, h, cfg.t_p) for cw, h in zip(world.crossings, hc, strict=True)]
    chosen = safe_fallbacks(
        p,
        v,
        a,
        cfg.t_p,
        bases,
        np.maximum(g, world.h0),
        arrivals,
        world.crossings,
        world.ego_length,
        cfg,
    )
    return chosen >= 0


def check_prepare_crossings(
    seg: Segments,
    start: float,
    g_parent: np.ndarray,
    hc_parent: np.ndarray,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    ext: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Prepare with crossings (`hc_parent`: the parents' crossing edges, rows × crossings;
    `ext`: the segments' `extrema`); returns `(ok, g at the end)`.

    From a state some fallback is safe (`prepare_safe`) exactly when the stop passes the lane's
    checks and some fallback passes the crossings' (and its own lane checks): a clearing
    fallback is never behind the stop (the same hold, then `a_max` instead of `a_min`), so it
    passes the lane's checks only where the stop does. The stop's lane checks at every instant
    are `check_prepare`'s. The crossings' are settled by bounds (`crossings_sure`) for most
    rows at once, over their whole segment, then for most of the other rows' states one by
    one; what is left is checked exactly (`prepare_safe`)."""
    v_lo, v_hi, a_lo, a_hi = ext
    ok, g_end, top = check_prepare(seg, start, g_parent, world, cfg, vis, (v_hi, a_hi))
    # Most rows stop before every zone or start past it: the lane's checks decide them.
    gap, L = cfg.min_gap + MARGIN, world.ego_length
    near = np.zeros(len(seg), dtype=bool)
    for cw in world.crossings:
        near |= (top > cw.stop_line(gap)) & (seg.p0 < cw.exit(L))
    rows = np.flatnonzero(ok & near)
    if rows.size == 0:
        return ok, g_end
    lim = cfg.ego_limits
    H = np.maximum(g_parent[rows], world.h0)  # (the lane's hidden bound never falls below)
    floors = [
        cw.arrival_floor(hc_parent[rows, j], start, seg.T, cfg.t_p)
        for j, cw in enumerate(world.crossings)
    ]
    # The segment as one state: no nearer than its start, at its end time, holding at least
    # its least speed and acceleration (its start's included: `extrema` leaves it out; 0 after
    # a quartic; a second phase's braking), resting no nearer than braking from its start and
    # no farther than its stop bound.
    sub = seg.take(rows)
    a_held = np.minimum(np.minimum(a_lo[rows], sub.a0), 0.0)
    if sub.a2 is not None:
        a_held = np.minimum(a_held, sub.a2)
    whole = crossings_sure(
        sub.p0,
        np.maximum(np.minimum(v_lo[rows], sub.v0) + a_held * cfg.t_p, 0.0),
        sub.p0 + sub.v0 * sub.v0 / (-2.0 * lim.a_min),
        top[rows],
        start + seg.T,
        floors,
        H,
        world,
        cfg,
    )
    left = np.flatnonzero(~whole)
    if left.size == 0:
        return ok, g_end
    rows, H, floors = rows[left], H[left, None], [f[left, None] for f in floors]
    local = planning_instants(start, seg.T, cfg.t_p)
    t_abs = start + local
    # (the acceleration each fallback holds: braking where a clearing action brakes)
    p, v, a = sub.take(left).held_at(np.broadcast_to(local, (rows.size, local.size)))
    rest = ego_stop_position(p, v, a, cfg.t_p, lim.v_max, lim.a_min)
    v_held = np.maximum(v + np.minimum(a, 0.0) * cfg.t_p, 0.0)
    open_ = ~crossings_sure(p, v_held, rest, rest, t_abs, floors, H, world, cfg)
    some = np.flatnonzero(open_.any(axis=1))
    if some.size == 0:
        return ok, g_end
    rows, open_ = rows[some], open_[some]
    p, v, a, rest, v_held = p[some], v[some], a[some], rest[some], v_held[some]
    # With each open state's own earliest arrivals (less 1e-9 s for rounding, as the floors),
    # most are settled: by the same bounds, or as surely failing.
    g = np.maximum(np.maximum.accumulate(vis.fov_end(p), axis=1), g_parent[rows, None])
    hc = hidden_along(p, t_abs, start, hc_parent[rows], world, cfg.t_p)
    arrivals = [cw.arrival(t_abs, h, cfg.t_p) for cw, h in zip(world.crossings, hc, strict=True)]
    H = np.maximum(g, world.h0)
    open_ &= ~crossings_sure(
        p, v_held, rest, rest, t_abs, [t_abs + x - 1e-9 for x in arrivals], H, world, cfg
    )
    failed = (open_ & crossings_fail(p, v, a, rest, arrivals, world, cfg)).any(axis=1)
    open_[failed] = False
    if open_.any():  # the exact check, for what is left
        t_open = np.broadcast_to(t_abs, p.shape)[open_]
        safe = prepare_safe(
            p[open_], v[open_], a[open_], t_open, g[open_], [h[open_] for h in hc], world, cfg
        )
        unsafe = np.zeros(p.shape, dtype=bool)
        unsafe[open_] = ~safe
        failed |= unsafe.any(axis=1)
    ok[rows] = ~failed
    return ok, g_end


def crossings_sure(
    p: np.ndarray,
    v_held: np.ndarray,
    rest_lo: np.ndarray,
    rest_hi: np.ndarray,
    t: Any,
    floors: list[np.ndarray],
    H: np.ndarray,
    world: World,
    cfg: PlannerConfig,
) -> np.ndarray:
    """Where, by bounds, one fallback passes every crossing's checks from a state (or from
    every state of a segment: arrays broadcast together): the stop (whose lane checks
    `check_prepare` makes), or clearing through every zone (the last crossing's clearing
    fallback), its lane checks included. A state is described by bounds: at `p` or beyond, at
    time `t` or before, its speed after the one-cycle hold `v_held` or more, its stop resting
    in `[rest_lo, rest_hi]`; the earliest arrival at each zone no earlier than `floors`
    (`CrossingWorld.arrival_floor`, absolute), the lane's hidden bound at `H` or beyond.

    - **The stop**, for each zone: it rests before it (`rest_hi` before the `stop_line`), the
      state is past it, or it rests past it (`rest_lo`) before anyone can arrive: the stop
      lasts at most `t_p + v_max / -a_min`.
    - **Clearing**: after the hold it accelerates at `a_max` until past the last exit, so by
      each zone's floor it has covered at least what accelerating from `v_held` covers from
      `t + t_p` on, which must reach the exit. It begins to brake within a cycle after the
      last exit (or after the hold, where the stop does), so it rests at most at
      `max(rest_hi, last exit + v_max t_p)` plus braking from `v_max`: `min_gap` behind `H`.
      With seen or tracked participants on the lane this bound is not tried (the exact check
      is)."""
    lim = cfg.ego_limits
    gap, L = cfg.min_gap + MARGIN, world.ego_length
    stop_lasts = cfg.t_p + lim.v_max / -lim.a_min
    stop = np.ones(np.broadcast_shapes(np.shape(p), np.shape(t)), dtype=bool)
    for cw, floor in zip(world.crossings, floors, strict=True):
        exit_ = cw.exit(L)
        past = (rest_lo >= exit_ + MARGIN) & (floor - t >= stop_lasts)
        stop &= (rest_hi <= cw.stop_line(gap)) | (p >= exit_) | past
    if world.x.size or world.tracked_x.size:
        return stop
    last = world.crossings[-1].exit(L)
    rests = np.maximum(rest_hi, last + lim.v_max * cfg.t_p) + lim.v_max**2 / (-2.0 * lim.a_min)
    clear = rests + MARGIN <= H - gap
    for cw, floor in zip(world.crossings, floors, strict=True):
        # (out by the floor: what it covers until then, after the hold, reaches the exit)
        until = np.maximum(floor - t - cfg.t_p, 0.0)
        clear &= p + accelerated(v_held, until, lim.a_max, lim.v_max)[0] >= cw.exit(L)
    return stop | clear


def crossings_fail(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    rest: np.ndarray,
    arrivals: list[np.ndarray],
    world: World,
    cfg: PlannerConfig,
) -> np.ndarray:
    """States from which surely no fallback passes the crossings' checks, given each zone's
    earliest arrival after the state (`arrivals`) and where the stop rests (`rest`): the stop
    rests past a zone's stop line and short of its exit; and no clearing fallback is out of the
    first zone by its arrival (each holds for `t_p`, then accelerates at `a_max` at the most,
    until past the first exit and beyond). What is within `1e-6` (m, s) of either is left to
    the exact check."""
    lim = cfg.ego_limits
    L, room = world.ego_length, 1e-6  # (from the exact check's own stop line)
    stop = np.zeros(np.shape(p), dtype=bool)
    for cw in world.crossings:
        stop |= (rest > cw.stop_line(cfg.min_gap) + room) & (rest < cw.exit(L) - room)
    t_a, p_a, v_h = held(p, v, a, cfg.t_p, lim.v_max)
    p_h = p_a + v_h * (cfg.t_p - t_a)
    first = world.crossings[0].exit(L)
    out = cfg.t_p + time_to_cover(np.maximum(first - p_h, 0.0), v_h, lim.a_max, lim.v_max)
    return stop & (p_h < first - room) & (out > arrivals[0] + room)


def hidden_end(
    seg: Segments, start: float, hc_parent: np.ndarray, world: World, cfg: PlannerConfig
) -> np.ndarray:
    """The crossings' hidden edges at the segments' ends (rows × crossings), advanced along
    their planning instants from the parents' (`hidden_along`)."""
    local = planning_instants(start, seg.T, cfg.t_p)
    p = seg.position_at(local)
    hc = hidden_along(p, start + local, start, hc_parent, world, cfg.t_p, end_only=True)
    return np.stack(hc, axis=1)


def braking_clear(p: np.ndarray, v: np.ndarray, world: World, cfg: PlannerConfig) -> np.ndarray:
    """Exactly, whether braking at `a_min` now from `(p, v)` stays clear of every evolution of
    the world: behind the hidden bound, and behind every seen and tracked participant braking
    from its state now (the whole trace, in closed form). No motion of the ego is safer."""
    lim, env = cfg.ego_limits, cfg.env_limits
    v = np.minimum(v, lim.v_max)
    zero = np.zeros_like(p)
    ok = fallback_clear_of_hidden(
        p, v, zero, 0.0, np.full_like(p, world.h0), lim.v_max, lim.a_min, cfg.min_gap
    )
    xs, us = world.braking_from_now()
    for x, u in zip(xs, us, strict=True):
        ok &= fallback_clear_of_seen(
            p,
            v,
            zero,
            0.0,
            np.asarray(x),
            np.asarray(u),
            lim.v_max,
            lim.a_min,
            env.a_min,
            cfg.min_gap,
        )
    return ok


def first_level_clear(
    T: float,
    positions: Callable[[np.ndarray], np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
    world: World,
    cfg: PlannerConfig,
    during: np.ndarray | None = None,
) -> np.ndarray:
    """First-level safety of any ego motion over `[0, T]` (rows: candidates), given its
    `positions(times)` (`[n, m]`) and its state `end` at `T`; the tree and the smoother share it.
    Seen and tracked participants alike may brake from their state now (`World.braking_from_now`).

    During the first level the gap `x_low(t) - p(t)` is sampled every `dt_out`; an interval is
    clear by either of two sound conditions: the ego position and the participant's lower
    bound are both monotone, so `p(t_{i+1}) ≤ x_low(t_i)`; or the samples clear the gap's
    largest possible dip below their chord, `-a_min Δt² / 8` (its second derivative, the
    other's acceleration minus the ego's, is at most `-a_min` for a feasible ego). After `T`
    the braking trace is checked exactly. `during`: that first part (`segment_clear`), if
    computed already.
    """
    lim, env = cfg.ego_limits, cfg.env_limits
    pe, ve, ae = end
    ok = fallback_clear_of_hidden(
        pe, ve, ae, 0.0, np.full_like(pe, world.h0), lim.v_max, lim.a_min, cfg.min_gap
    )
    xs, us = world.braking_from_now()
    if xs.size == 0:
        return ok
    ok &= segment_clear(T, positions, world, cfg) if during is None else during
    for x, u in zip(xs, us, strict=True):
        s = min(T, u / -env.a_min)  # the other's lowest state at T: braking since now
        x_t = x + u * s + 0.5 * env.a_min * s * s
        u_t = max(u + env.a_min * T, 0.0)
        ok &= fallback_clear_of_seen(
            pe,
            ve,
            ae,
            0.0,
            np.asarray(x_t),
            np.asarray(u_t),
            lim.v_max,
            lim.a_min,
            env.a_min,
            cfg.min_gap,
        )
    return ok


def segment_clear(
    T: float, positions: Callable[[np.ndarray], np.ndarray], world: World, cfg: PlannerConfig
) -> np.ndarray:
    """The first level's own part of first-level safety: over `[0, T]` the motion keeps
    `min_gap` behind every seen and tracked participant braking from now (sampled every
    `dt_out` with the sound interval conditions of `first_level_clear`)."""
    lim, env = cfg.ego_limits, cfg.env_limits
    xs, us = world.braking_from_now()
    m = max(2, round(T / cfg.dt_out) + 1)
    tl = np.linspace(0.0, T, m)
    if xs.size == 0:  # (nobody to keep behind: only the rows are counted)
        return np.ones(positions(tl[:1]).shape[0], dtype=bool)
    p = positions(tl)
    ok = np.ones(p.shape[0], dtype=bool)
    dip = -lim.a_min * (tl[1] - tl[0]) ** 2 / 8.0
    for x, u in zip(xs, us, strict=True):
        low = other_lower(np.asarray(x), np.asarray(u), tl, env.a_min) - cfg.min_gap - MARGIN
        d = low - p
        chord = np.minimum(d[:, 1:], d[:, :-1]) >= dip
        bracket = p[:, 1:] <= low[:-1]
        ok &= (d[:, 0] >= 0.0) & np.all(chord | bracket, axis=1)
    return ok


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
