"""The tree's checks with crossings on the path (docs/PLANNER.md §8): hope against the seen
crossing vehicles, prepare and first-level safety with some fallback — stop, or clear a zone —
safe at each instant (`planner.conflict`), and the bounds that settle most of them
(`check_prepare_crossings`). Without crossings the first level is the lane's braking check."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from planner.checks import (
    World,
    braking_at,
    braking_clear,
    check_prepare,
    first_level_clear,
    planning_instants,
    segment_clear,
)
from planner.config import PlannerConfig
from planner.conflict import safe_fallbacks
from planner.crossing import (
    accelerated,
    held,
    hope_conflict,
    time_to_cover,
)
from planner.margins import POSITION_SLACK, TIME_SLACK
from planner.reach import (
    MARGIN,
    ego_stop_position,
)
from planner.segments import (
    Segments,
)
from planner.visibility import Visibility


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
        rest = ego_stop_position(pe, ve, ae, 0.0, lim.v_max, lim.a_min)
        v_held = slowest_after_hold(ve, ae, cfg.t_p)
        sure = crossings_sure(pe, v_held, rest, rest, T, arrivals, H, world, cfg)
        ok = stop_lane & sure
    rows = np.flatnonzero(~ok)
    if rows.size:
        chosen = safe_fallbacks(
            pe[rows],
            ve[rows],
            ae[rows],
            0.0,
            bases,  # (each participant's state at T: one for every row)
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
        slowest_after_hold(np.minimum(v_lo[rows], sub.v0), a_held, cfg.t_p),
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
    v_held = slowest_after_hold(v, a, cfg.t_p)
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
    stop = np.ones(np.shape(p), dtype=bool)  # (`p` has the states' shape)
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


def slowest_after_hold(v: np.ndarray, a: np.ndarray, t_p: float) -> np.ndarray:
    """The least speed after holding an acceleration of at least `a` for `t_p` from the speed
    `v` (a fallback's hold: it never reverses), from which the bounds let clearing accelerate."""
    return np.maximum(v + np.minimum(a, 0.0) * t_p, 0.0)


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
    _, _, v_h, p_h = held(p, v, a, cfg.t_p, lim.v_max)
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
