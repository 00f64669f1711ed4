"""The tree's checks on the ego's own lane, vectorised over a level's candidates: the world it
plans against (`World`), hope, prepare and first-level safety with the stop fallback (the
closed forms are `planner.reach`'s; `planner.tree` says what each check asks)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planner.config import PlannerConfig
from planner.crossing import (
    EGO_LENGTH,
    CrossingWorld,
)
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
    extrema,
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
