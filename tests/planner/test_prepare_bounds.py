"""The crossing prepare's shortcuts (`planner.tree.check_prepare_crossings`) against its
definition: from every planning instant of a segment, some fallback is safe (`prepare_safe`,
instant by instant, exactly).

The shortcuts rest on three claims, each checked here on its own: the earliest arrival at a zone
only recedes along a branch (`CrossingWorld.arrival_floor`), a clearing fallback passes the
lane's checks only where the stop does, and the bounds of `crossings_sure` never pass a state
the exact check fails. Then whole levels, drawn as the tree draws them, must come out the same.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner import PlannerConfig, RangeVisibility
from planner.checks import World, braking_at, first_level_clear, planning_instants, segment_clear
from planner.conflict import fallback_motion, lane_clear, safe_fallbacks, targets
from planner.crossing import CrossingView, CrossingWorld
from planner.crossing_checks import (
    check_prepare_crossings,
    crossings_fail,
    crossings_sure,
    first_level_safe,
    hidden_along,
    prepare_safe,
)
from planner.reach import ego_stop_position
from planner.segments import (
    Segments,
    accel_actions,
    brake_actions,
    clear_actions,
    extrema,
    feasible,
    quartic_actions,
    sample_targets,
)

CFG = PlannerConfig()
ENV_A_MAX = 3.0


@st.composite
def crossing_worlds(draw: st.DrawFn, z_lo: float = 20.0) -> CrossingWorld:
    """A crossing ahead, its view a table over the ego's position, its hidden edge, seen and
    tracked vehicles."""
    z = draw(st.floats(z_lo, z_lo + 50.0))
    zw = draw(st.floats(3.0, 8.0))
    near, far = draw(st.floats(0.0, 30.0)), draw(st.floats(0.0, 200.0))
    p_open = draw(st.floats(0.0, z + zw))
    view = CrossingView(((0.0, near), (p_open + 0.5, far)))
    seen = draw(st.lists(st.tuples(st.floats(-10.0, 80.0), st.floats(0.0, 14.0)), max_size=2))
    tracked = draw(st.lists(st.tuples(st.floats(0.0, 60.0), st.floats(0.0, 14.0)), max_size=1))
    d, v = (
        (np.array(c, dtype=float) for c in zip(*seen, strict=True)) if seen else [np.zeros(0)] * 2
    )
    td, tv = (
        (np.array(c, dtype=float) for c in zip(*tracked, strict=True))
        if tracked
        else [np.zeros(0)] * 2
    )
    return CrossingWorld(
        z,
        z + zw,
        draw(st.sampled_from([3.5, 7.0])),
        draw(st.sampled_from([8.0, 14.0])),
        ENV_A_MAX,
        view,
        draw(st.one_of(st.just(math.inf), st.floats(-5.0, 200.0))),
        d,
        v,
        np.full(d.size, 4.5),
        td,
        tv,
    )


def ego_stop(p: float, v: float, a: float) -> np.ndarray:
    lim = CFG.ego_limits
    one = lambda x: np.array([float(x)])  # noqa: E731
    return ego_stop_position(one(p), one(v), one(a), CFG.t_p, lim.v_max, lim.a_min)


def open_zone(z_in: float, z_out: float) -> CrossingWorld:
    """A zone whose crossing road is not seen at all, someone able to be there at once."""
    view = CrossingView(((0.0, 0.0),))
    return CrossingWorld(z_in, z_out, 7.0, 14.0, ENV_A_MAX, view, 0.0, *([np.zeros(0)] * 3))


def instants_of(start: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    local = planning_instants(start, T, CFG.t_p)
    return local, start + local


@settings(max_examples=150, deadline=None)
@given(
    cw=crossing_worlds(),
    level=st.integers(1, len(CFG.level_starts) - 1),
    p0=st.floats(0.0, 80.0),
    speeds=st.lists(st.floats(0.0, 15.0), min_size=1, max_size=7),
    h_parent=st.one_of(st.just(math.inf), st.floats(-5.0, 200.0)),
)
def test_the_arrival_floor_lies_below_every_instant_s_earliest_arrival(
    cw: CrossingWorld, level: int, p0: float, speeds: list[float], h_parent: float
) -> None:
    """`arrival_floor`: along any path of the ego (positions that never fall) through a view
    that may open, shrink or stay, the earliest arrival the tree computes at each instant,
    added to the instant's time, never lies before the floor."""
    start, T = CFG.level_starts[level], CFG.level_durations[level]
    local, t_abs = instants_of(start, T)
    steps = np.resize(np.array(speeds), local.size) * CFG.t_p
    p = (p0 + np.cumsum(steps))[None, :]
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=(cw,))
    h = hidden_along(p, t_abs, start, np.array([[h_parent]]), world, CFG.t_p)[0]
    earliest = t_abs + cw.arrival(t_abs, h[0], CFG.t_p)
    floor = cw.arrival_floor(np.array([h_parent]), start, T, CFG.t_p)
    assert np.all(floor <= earliest)
    # and it is a floor of that value, not far below (the shortcut's use of it)
    if math.isfinite(h_parent) and cw.d.size == 0 and cw.tracked_d.size == 0:
        assert floor[0] >= start + h_parent / cw.v_max - 0.02 * T - 1e-6


@settings(max_examples=200, deadline=None)
@given(
    p=st.floats(0.0, 80.0),
    v=st.floats(0.0, 15.0),
    a=st.floats(-5.0, 3.0),
    H=st.floats(0.0, 200.0),
    lead=st.one_of(st.none(), st.tuples(st.floats(0.0, 150.0), st.floats(0.0, 15.0))),
    x_clear=st.floats(0.0, 120.0),
)
def test_a_clearing_fallback_passes_the_lane_only_where_the_stop_does(
    p: float, v: float, a: float, H: float, lead: tuple[float, float] | None, x_clear: float
) -> None:
    """The claim that lets `check_prepare` make the stop's lane checks for every fallback: the
    clearing fallback holds the same cycle and then accelerates where the stop brakes, so it is
    never behind the stop, and a lane check that the stop fails the clearing fallback fails."""
    one = lambda x: np.array([float(x)])  # noqa: E731
    bases = [] if lead is None else [(one(lead[0]), one(lead[1]))]
    cw = CrossingWorld(
        x_clear - 12.0,
        x_clear - 4.5,
        7.0,
        14.0,
        ENV_A_MAX,
        CrossingView(((0.0, 0.0),)),
        0.0,
        *([np.zeros(0)] * 3),
    )
    clears = fallback_motion(one(p), one(v), one(a), CFG.t_p, 1, (cw,), 4.5, CFG)
    stop = fallback_motion(one(p), one(v), one(a), CFG.t_p, 0, (cw,), 4.5, CFG)
    if lane_clear(clears, bases, one(H), CFG)[0]:
        assert lane_clear(stop, bases, one(H), CFG)[0]


@st.composite
def levels(draw: st.DrawFn) -> dict[str, Any]:
    """One level of the tree near one or two crossings: a few parents, their sampled quartics,
    brake, accelerate and clearing actions (the feasible ones), the parents' view ends and
    crossing edges, and the world (crossings in zone order, sometimes lane participants)."""
    cws = [draw(crossing_worlds())]
    if draw(st.booleans()):
        cws.append(draw(crossing_worlds(z_lo=cws[0].z_out)))
    cws.sort(key=lambda c: (c.z_out, c.z_in))
    level = draw(st.integers(1, len(CFG.level_starts) - 1))
    start, T = CFG.level_starts[level], CFG.level_durations[level]
    n_par = draw(st.integers(1, 3))
    lim = CFG.ego_limits
    par_p = np.array(draw(st.lists(st.floats(0.0, 90.0), min_size=n_par, max_size=n_par)))
    par_v = np.array(draw(st.lists(st.floats(0.0, 15.0), min_size=n_par, max_size=n_par)))
    par_a = np.array(draw(st.lists(st.floats(-5.0, 3.0), min_size=n_par, max_size=n_par)))
    q = 12
    v_f, t_f = sample_targets(
        par_v, par_a, q, 12.0, lim.v_max, lim.a_min, lim.a_max, t_min=CFG.t_p, t_max=CFG.horizon
    )
    rep = lambda x: np.repeat(x, q)  # noqa: E731
    parts = [
        quartic_actions(rep(par_p), rep(par_v), rep(par_a), v_f.ravel(), t_f.ravel(), T),
        brake_actions(par_p, par_v, lim.a_min, T),
        accel_actions(par_p, par_v, lim.a_max, lim.v_max, T),
    ]
    parents = [np.repeat(np.arange(n_par), q), np.arange(n_par), np.arange(n_par)]
    for x in targets(tuple(cws), 4.5)[1:]:
        seg_c, which = clear_actions(par_p, par_v, x, lim.a_max, lim.a_min, CFG.t_p, T)
        parts.append(seg_c)
        parents.append(which)
    seg = Segments.concat(parts, T)
    parent = np.concatenate(parents)
    ok = feasible(seg, lim.v_max, lim.a_min, lim.a_max)
    assume(ok.any())
    rows = np.flatnonzero(ok)
    seg, parent = seg.take(rows), parent[rows]
    lane = draw(st.sampled_from(["none", "lead", "tracked"]))
    x = np.array([draw(st.floats(20.0, 200.0))]) if lane == "lead" else np.zeros(0)
    u = np.array([draw(st.floats(0.0, 15.0))]) if lane == "lead" else np.zeros(0)
    tx = np.array([draw(st.floats(20.0, 200.0))]) if lane == "tracked" else np.zeros(0)
    tv = np.array([draw(st.floats(0.0, 15.0))]) if lane == "tracked" else np.zeros(0)
    h0 = draw(st.one_of(st.just(math.inf), st.floats(30.0, 300.0)))
    world = World(x, u, h0, tx, tv, crossings=tuple(cws), ego_length=4.5)
    g_par = np.array(
        draw(
            st.lists(
                st.one_of(st.just(-math.inf), st.floats(0.0, 250.0)), min_size=n_par, max_size=n_par
            )
        )
    )
    hc_par = np.array(
        [
            [draw(st.one_of(st.just(math.inf), st.floats(-5.0, 200.0))) for _ in cws]
            for _ in range(n_par)
        ]
    )
    return {
        "seg": seg,
        "start": start,
        "g_parent": g_par[parent],
        "hc_parent": hc_par[parent],
        "world": world,
        "vis": RangeVisibility(draw(st.sampled_from([40.0, 150.0]))),
    }


def definition(lv: dict[str, Any]) -> np.ndarray:
    """Prepare with crossings by its definition: at every instant, some fallback is safe."""
    seg, start, world, vis = lv["seg"], lv["start"], lv["world"], lv["vis"]
    local, t_abs = instants_of(start, seg.T)
    p, v, a = seg.held_at(np.broadcast_to(local, (len(seg), local.size)))
    g = np.maximum(np.maximum.accumulate(vis.fov_end(p), axis=1), lv["g_parent"][:, None])
    hc = hidden_along(p, t_abs, start, lv["hc_parent"], world, CFG.t_p)
    return np.all(prepare_safe(p, v, a, t_abs, g, hc, world, CFG), axis=1)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lv=levels())
def test_the_shortcuts_decide_every_candidate_as_the_definition_does(lv: dict[str, Any]) -> None:
    seg = lv["seg"]
    got, _ = check_prepare_crossings(
        seg,
        lv["start"],
        lv["g_parent"],
        lv["hc_parent"],
        lv["world"],
        CFG,
        lv["vis"],
        extrema(seg),
    )
    want = definition(lv)
    assert np.array_equal(got, want), np.flatnonzero(got != want)


@settings(max_examples=600, deadline=None)
@given(
    p=st.floats(0.0, 60.0),
    v=st.floats(0.0, 15.0),
    a=st.floats(-5.0, 3.0),
    where=st.one_of(st.floats(-5.0, 40.0), st.floats(-1.5, 1.5).map(lambda d: ("rest", d))),
    late=st.floats(-0.5, 4.0),
    two=st.booleans(),
    room=st.one_of(st.floats(0.0, 40.0), st.floats(-3.0, 3.0).map(lambda d: ("rest", d))),
)
def test_crossings_sure_passes_no_state_the_exact_check_fails(
    p: float, v: float, a: float, where: Any, late: float, two: bool, room: Any
) -> None:
    """One state; the zones ahead at a random place or with the last exit within 1.5 m of
    where the stop rests; their hidden edges placed so that the earliest arrival falls `late`
    seconds after the clearing fallback could be out by the bound's own reckoning; the lane's
    hidden bound somewhere past the last exit or within 3 m of where the clearing fallback
    must rest behind it. Where the bound says a fallback is safe and the stop passes the
    lane's checks (`check_prepare` makes those), the exact check agrees."""
    lim = CFG.ego_limits
    one = lambda x: np.array([float(x)])  # noqa: E731
    rest = ego_stop(p, v, a)
    extent = 7.0 if two else 3.5
    # (a pair: the last exit that far past the stop's rest)
    z = float(rest[0]) + where[1] - 4.5 - extent - p if isinstance(where, tuple) else where
    view = CrossingView(((0.0, 0.0),))
    zones = [(p + z, p + z + 3.5)] + ([(p + z + 3.5, p + z + 7.0)] if two else [])
    v_held = max(v + min(a, 0.0) * CFG.t_p, 0.0)
    cws = []
    for z_in, z_out in zones:
        ahead = max(z_out + 4.5 - p, 0.0)
        t1 = (lim.v_max - v_held) / lim.a_max
        d1 = v_held * t1 + 0.5 * lim.a_max * t1 * t1
        reach = CFG.t_p + (
            (math.sqrt(v_held**2 + 2 * lim.a_max * ahead) - v_held) / lim.a_max
            if ahead <= d1
            else t1 + (ahead - d1) / lim.v_max
        )
        h = 14.0 * (reach + late)
        cws.append(CrossingWorld(z_in, z_out, 7.0, 14.0, ENV_A_MAX, view, h, *([np.zeros(0)] * 3)))
    clearing = fallback_motion(one(p), one(v), one(a), CFG.t_p, len(cws), tuple(cws), 4.5, CFG)
    last = targets(tuple(cws), 4.5)[-1]
    if isinstance(room, tuple):
        H = float(clearing.rest()[0]) + CFG.min_gap + room[1]
    else:
        H = last + room
    world = World(np.zeros(0), np.zeros(0), H, crossings=tuple(cws), ego_length=4.5)
    t = np.zeros(1)
    hc = [one(cw.h0) for cw in cws]
    floors = [t + cw.arrival(t, h, CFG.t_p) for cw, h in zip(cws, hc, strict=True)]
    sure = crossings_sure(one(p), one(v_held), rest, rest, t, floors, one(H), world, CFG)[0]
    stop = fallback_motion(one(p), one(v), one(a), CFG.t_p, 0, tuple(cws), 4.5, CFG)
    stop_lane = lane_clear(stop, [], one(H), CFG)[0]
    exact = prepare_safe(one(p), one(v), one(a), t, one(-math.inf), hc, world, CFG)[0]
    if sure and stop_lane:
        assert exact


@settings(max_examples=600, deadline=None)
@given(
    p=st.floats(0.0, 60.0),
    v=st.floats(0.0, 15.0),
    a=st.floats(-5.0, 3.0),
    where=st.one_of(
        st.floats(-5.0, 40.0),
        st.tuples(st.sampled_from(["exit", "line"]), st.floats(-1.5, 1.5)),
    ),
    late=st.floats(-0.5, 1.0),
    two=st.booleans(),
)
def test_crossings_fail_fails_no_state_the_exact_check_passes(
    p: float, v: float, a: float, where: Any, late: float, two: bool
) -> None:
    """One state, the zones ahead anywhere, or with the last exit or the first stop line
    within 1.5 m of where the stop rests, the earliest arrival `late` seconds after the
    clearing fallback is out of the first zone (exactly, from its hold), near that edge on
    either side. Where `crossings_fail` says no fallback can pass, the exact check finds
    none."""
    one = lambda x: np.array([float(x)])  # noqa: E731
    rest = float(ego_stop(p, v, a)[0])
    extent = 7.0 if two else 3.5
    if isinstance(where, tuple):  # the last exit, or the first stop line, this far past it
        kind, d = where
        z = rest + d - p + (-4.5 - extent if kind == "exit" else CFG.min_gap)
    else:
        z = where
    view = CrossingView(((0.0, 0.0),))
    zones = [(p + z, p + z + 3.5)] + ([(p + z + 3.5, p + z + 7.0)] if two else [])
    probe = CrossingWorld(*zones[0], 7.0, 14.0, ENV_A_MAX, view, 0.0, *([np.zeros(0)] * 3))
    clearing = fallback_motion(one(p), one(v), one(a), CFG.t_p, 1, (probe,), 4.5, CFG)
    # when its front reaches the first exit, on a 1 ms grid
    tau = np.arange(0.0, 30.0, 1e-3)
    reached = clearing.position_at(tau) >= probe.exit(4.5)
    assume(reached.any())
    out = float(tau[np.argmax(reached)])
    cws = [
        CrossingWorld(
            z_in,
            z_out,
            7.0,
            14.0,
            ENV_A_MAX,
            view,
            14.0 * max(out + late, 0.0),
            *([np.zeros(0)] * 3),
        )
        for z_in, z_out in zones
    ]
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=tuple(cws), ego_length=4.5)
    t = np.zeros(1)
    hc = [one(cw.h0) for cw in cws]
    arrivals = [cw.arrival(t, h, CFG.t_p) for cw, h in zip(cws, hc, strict=True)]
    fail = crossings_fail(one(p), one(v), one(a), one(rest), arrivals, world, CFG)[0]
    exact = prepare_safe(one(p), one(v), one(a), t, one(-math.inf), hc, world, CFG)[0]
    if fail:
        assert not exact


def test_crossings_fail_names_a_state_with_no_way_out() -> None:
    """At 12 m/s, 15 m before a zone: the stop rests in it, and someone can be there in half a
    second, before any clearing fallback is out."""
    one = lambda x: np.array([float(x)])  # noqa: E731
    cw = CrossingWorld(
        15.0, 18.5, 7.0, 14.0, ENV_A_MAX, CrossingView(((0.0, 0.0),)), 7.0, *([np.zeros(0)] * 3)
    )
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=(cw,), ego_length=4.5)
    t, hc = np.zeros(1), [one(cw.h0)]
    rest = ego_stop(0.0, 12.0, 0.0)
    assert cw.stop_line(CFG.min_gap) < rest[0] < cw.exit(4.5)
    arrivals = [cw.arrival(t, hc[0], CFG.t_p)]
    assert crossings_fail(one(0.0), one(12.0), one(0.0), rest, arrivals, world, CFG)[0]
    assert not prepare_safe(one(0.0), one(12.0), one(0.0), t, one(-math.inf), hc, world, CFG)[0]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lv=levels(), p0=st.floats(0.0, 90.0), v0=st.floats(0.0, 15.0), a0=st.floats(-5.0, 3.0))
def test_the_first_level_s_bounds_decide_as_its_fallbacks_do(
    lv: dict[str, Any], p0: float, v0: float, a0: float
) -> None:
    """First-level safety with crossings: where the bounds settle a candidate (no one can
    arrive during its segment), it is what trying every fallback from its end says."""
    world, lim, T = lv["world"], CFG.ego_limits, CFG.level_durations[0]
    v_f, t_f = sample_targets(
        np.array([v0]),
        np.array([a0]),
        24,
        12.0,
        lim.v_max,
        lim.a_min,
        lim.a_max,
        t_min=CFG.t_p,
        t_max=CFG.horizon,
    )
    one = lambda x: np.full(24, x)  # noqa: E731
    seg = quartic_actions(one(p0), one(v0), one(a0), v_f.ravel(), t_f.ravel(), T)
    seg = seg.take(np.flatnonzero(feasible(seg, lim.v_max, lim.a_min, lim.a_max)))
    assume(len(seg) > 0)
    positions = lambda tl: seg.state_at(np.broadcast_to(tl, (len(seg), tl.size)))[0]  # noqa: E731
    end = seg.end_state()
    got = first_level_safe(T, positions, end, world, CFG)
    # the definition: the first stop's lane checks, or any fallback, from the segment's end
    during = segment_clear(T, positions, world, CFG)
    stop_lane = first_level_clear(T, positions, end, world, CFG, during)
    bases = braking_at(T, world, CFG)
    want = (
        safe_fallbacks(
            *end,
            0.0,
            bases,
            np.full_like(end[0], world.h0),
            [cw.arrival(0.0, cw.h0) for cw in world.crossings],
            world.crossings,
            4.5,
            CFG,
            stop_lane=stop_lane,
            lane_before=during,
            offset=T,
            before=lambda t: positions(np.array([t]))[:, 0],
        )
        >= 0
    )
    assert np.array_equal(got, want)


def test_a_clearing_front_a_rounding_short_of_the_exit_is_decided_as_the_exact_check_does() -> None:
    """An ego standing before a zone, the hidden edge placed to the last bit where the last
    instant's arrival is when its clearing fallback would be out (a review's case): the front
    falls short by rounding, so the exact check fails that instant, and so must the shortcut
    (its bounds keep 1e-9 s)."""
    start, T = CFG.level_starts[2], CFG.level_durations[2]
    cw = open_zone(25.383600291028873, 27.496134620760238)
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=(cw,), ego_length=4.5)
    seg = brake_actions(np.array([23.853700281867475]), np.array([0.0]), CFG.ego_limits.a_min, T)
    lv = {
        "seg": seg,
        "start": start,
        "g_parent": np.array([-np.inf]),
        "hc_parent": np.array([[52.38616800928567]]),
        "world": world,
        "vis": RangeVisibility(150.0),
    }
    want = definition(lv)
    got, _ = check_prepare_crossings(
        seg, start, lv["g_parent"], lv["hc_parent"], world, CFG, lv["vis"], extrema(seg)
    )
    assert not want[0] and not got[0]


@settings(max_examples=300, deadline=None)
@given(
    p=st.floats(0.0, 40.0),
    v=st.floats(0.0, 15.0),
    a=st.floats(-5.0, 3.0),
    d=st.floats(-2e-6, 2e-6),
)
def test_crossings_fail_leaves_the_stop_line_to_the_exact_check(
    p: float, v: float, a: float, d: float
) -> None:
    """The stop resting within 2e-6 m of a zone's stop line (the exact check's, `min_gap`
    before it), someone arriving at once: the stop is safe where it rests before the line,
    and `crossings_fail` must not say otherwise."""
    rest = ego_stop(p, v, a)
    z_in = float(rest[0]) + CFG.min_gap + 1e-6 + d  # (stop_line adds MARGIN = 1e-6)
    cw = open_zone(z_in, z_in + 3.5)
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=(cw,), ego_length=4.5)
    one = lambda x: np.array([float(x)])  # noqa: E731
    t, hc = np.zeros(1), [one(0.0)]
    arrivals = [cw.arrival(t, hc[0], CFG.t_p)]
    fail = crossings_fail(one(p), one(v), one(a), rest, arrivals, world, CFG)[0]
    if fail:
        assert not prepare_safe(one(p), one(v), one(a), t, one(-math.inf), hc, world, CFG)[0]
