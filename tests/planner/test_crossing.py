"""Crossings (`planner.crossing`) against slow, scalar brute force written from the module doc.

The references step time on a 1 ms grid with exact constant-acceleration steps (speed clipped
to its bounds), so that on the grid they are exact up to rounding; where a decision of theirs
sits on a grid effect (a tie at a braking check, an overlap shorter than a step) the property
is stated both ways with a margin that covers it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from clients.sim.scenario import scenario_from_dict
from clients.sim.simulator import (
    advance,  # the simulator's exact step, for the worlds
    simulate,
)
from planner import EgoState, Observation, Planner, PlannerConfig, PlanningSession, RangeVisibility
from planner.checks import World
from planner.conflict import targets
from planner.crossing import (
    Crossing,
    CrossingObs,
    CrossingTracker,
    CrossingVehicle,
    CrossingView,
    CrossingWorld,
    Motion,
    arrival_time,
    hope_conflict,
)
from planner.crossing_checks import check_prepare_crossings, hidden_along
from planner.margins import POSITION_SLACK, TIME_SLACK
from planner.reach import MARGIN, ego_stop_position
from planner.segments import Segments, clear_actions, extrema, feasible, quartic_actions

DT = 1e-3  # [s] the references' grid
EGO_V_MAX, EGO_A_MIN, EGO_A_MAX = 15.0, -5.0, 3.0
ENV_A_MIN, ENV_A_MAX = -8.0, 3.0
EGO_LENGTH = 4.5


# Motion ---------------------------------------------------------------------------------------


class RefMotion:
    """The fallback motion stepped on the grid: hold `a` for `t_hold` (speed in `[0, v_max]`),
    then at every multiple of `step` after the hold brake if the front has reached `x_clear`,
    else accelerate at `a_max` (to `v_max`) for one more `step`; brake at `a_min` to rest."""

    def __init__(
        self,
        p: float,
        v: float,
        a: float,
        t_hold: float,
        x_clear: float,
        step: float,
        v_max: float = EGO_V_MAX,
        a_min: float = EGO_A_MIN,
        a_max: float = EGO_A_MAX,
    ) -> None:
        ps, vs = [p], [v]

        def go(acc: float, n: int) -> None:
            for _ in range(n):
                q, u = advance(ps[-1], vs[-1], acc, DT, v_max)
                ps.append(q)
                vs.append(u)

        go(a, round(t_hold / DT))
        n_step = round(step / DT)
        self.tie = math.inf  # the closest call of a braking check [m]
        while True:
            miss = ps[-1] - x_clear
            if math.isfinite(miss):
                self.tie = min(self.tie, abs(miss))
            if miss >= 0.0 or not math.isfinite(x_clear):
                break
            go(a_max, n_step)
        self.k_brake = len(ps) - 1
        while vs[-1] > 0.0:
            go(a_min, 1)
        self.p, self.v = np.array(ps), np.array(vs)
        self.t = np.arange(len(ps)) * DT

    @property
    def brake(self) -> tuple[float, float, float]:
        k = self.k_brake
        return k * DT, float(self.p[k]), float(self.v[k])

    @property
    def rest(self) -> float:
        return float(self.p[-1])

    def position(self, tau: float) -> float:
        """At any `tau` (between grid points: the next grid point's, an upper bound)."""
        k = min(math.ceil(tau / DT - 1e-9), len(self.p) - 1)
        return float(self.p[max(k, 0)])

    def position_low(self, tau: float) -> float:
        """At any `tau` (between grid points: the previous grid point's, a lower bound)."""
        k = min(math.floor(tau / DT + 1e-9), len(self.p) - 1)
        return float(self.p[max(k, 0)])


def motion(p: float, v: float, a: float, t_hold: float, x_clear: float, step: float) -> Motion:
    one = lambda x: np.array([float(x)])  # noqa: E731
    return Motion(one(p), one(v), one(a), t_hold, x_clear, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX, step)


speeds = st.one_of(st.just(0.0), st.just(EGO_V_MAX), st.floats(0.0, EGO_V_MAX))
accels = st.one_of(
    st.sampled_from([0.0, EGO_A_MIN, EGO_A_MAX, 1e-7, -1e-7]), st.floats(EGO_A_MIN, EGO_A_MAX)
)
holds = st.one_of(st.sampled_from([0.0, 0.2]), st.integers(0, 500).map(lambda k: k * DT))
steps = st.sampled_from([0.1, 0.2, 0.25, 0.5])
clears = st.one_of(st.just(-math.inf), st.floats(-20.0, 80.0))


@settings(max_examples=150, deadline=None)
@given(p=st.floats(-50.0, 50.0), v=speeds, a=accels, t_hold=holds, dx=clears, step=steps)
def test_motion_matches_its_stepped_definition(
    p: float, v: float, a: float, t_hold: float, dx: float, step: float
) -> None:
    x_clear = p + dx
    ref = RefMotion(p, v, a, t_hold, x_clear, step)
    assume(ref.tie > 1e-6)  # a braking check this close to `x_clear` may go either way
    m = motion(p, v, a, t_hold, x_clear, step)
    t_b, p_b, v_b = (float(x[0]) for x in m.brake_start())
    rt, rp, rv = ref.brake
    assert math.isclose(t_b, rt, abs_tol=1e-9)
    assert math.isclose(p_b, rp, abs_tol=1e-6)
    assert math.isclose(v_b, rv, abs_tol=1e-7)
    assert math.isclose(float(m.rest()[0]), ref.rest, abs_tol=1e-6)
    # The whole trace, and past its end (at rest).
    tau = np.append(ref.t, ref.t[-1] + np.array([0.5, 10.0]))
    ps, vs, acc = (np.asarray(x).reshape(-1) for x in m.state_at(tau))
    want_p = np.append(ref.p, [ref.rest, ref.rest])
    want_v = np.append(ref.v, [0.0, 0.0])
    assert np.max(np.abs(ps - want_p)) < 1e-6
    assert np.max(np.abs(vs - want_v)) < 1e-6
    assert np.allclose(m.position_at(tau).reshape(-1), ps)
    # The acceleration where the stepped motion's is the same on both sides of a grid point.
    eff = np.diff(ref.v) / DT
    # (Not where the speed is within rounding of zero: a stop inside the step is ambiguous.)
    same = np.abs(eff[1:] - eff[:-1]) < 1e-6
    clear = (ref.v[1:-1] > 1e-4) | ((eff[1:] == 0.0) & (eff[:-1] == 0.0))
    inner = np.flatnonzero(same & clear) + 1
    assert np.allclose(acc[inner], eff[inner], atol=1e-5)
    # Never backwards, speed within the limits.
    assert np.all(np.diff(ps) >= -1e-12)
    assert np.all((vs >= -1e-12) & (vs <= EGO_V_MAX + 1e-12))


@settings(max_examples=40, deadline=None)
@given(
    p=st.lists(st.floats(-50.0, 50.0), min_size=2, max_size=6),
    v=st.lists(speeds, min_size=6, max_size=6),
    a=st.lists(accels, min_size=6, max_size=6),
    t_hold=holds,
    dx=clears,
    step=steps,
)
def test_motion_rows_are_independent(
    p: list[float], v: list[float], a: list[float], t_hold: float, dx: float, step: float
) -> None:
    """Vectorised over states, each row is the scalar motion of its own state."""
    n = len(p)
    pa, va, aa = np.array(p), np.array(v[:n]), np.array(a[:n])
    x_clear = dx
    m = Motion(pa, va, aa, t_hold, x_clear, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX, step)
    tau = np.linspace(0.0, 12.0, 97)
    rows = m.state_at(tau[:, None])
    for i in range(n):
        one = motion(p[i], v[i], a[i], t_hold, x_clear, step)
        assert np.allclose(one.rest(), m.rest()[i])
        for x, y in zip(one.state_at(tau[:, None]), rows, strict=True):
            assert np.allclose(np.asarray(x)[:, 0], np.asarray(y)[:, i])


# Arrival ---------------------------------------------------------------------------------------


def ref_arrival(d: float, v: float, v_max: float, a_max: float, extent: float) -> float:
    """The first grid time at which a vehicle accelerating at `a_max` up to `max(v_max, v)`
    has its front at the zone (the true time lies in the step before it)."""
    if d < -extent:
        return math.inf
    cap, k = max(v_max, v), 0
    while d > 0.0:
        run, v = advance(0.0, v, a_max, DT, cap)
        d -= run
        k += 1
    return k * DT


@settings(max_examples=120, deadline=None)
@given(
    d=st.one_of(st.floats(-20.0, 200.0), st.sampled_from([0.0, -11.5, -11.6])),
    v=st.one_of(st.floats(0.0, 25.0), st.sampled_from([0.0, 14.0])),
    v_max=st.sampled_from([5.0, 14.0, 20.0]),
    a_max=st.sampled_from([0.5, 3.0, 6.0]),
)
def test_arrival_time_matches_the_stepped_vehicle(
    d: float, v: float, v_max: float, a_max: float
) -> None:
    extent = 7.0 + 4.5
    got = float(arrival_time(d, v, v_max, a_max, extent))
    want = ref_arrival(d, v, v_max, a_max, extent)
    if math.isinf(want):
        assert math.isinf(got)
    else:
        assert want - DT - 1e-9 <= got <= want + 1e-9
    # Vectorised over `d`, each the scalar one.
    ds = np.array([d, d + 1.0, -extent - 1.0, 0.0])
    many = arrival_time(ds, v, v_max, a_max, extent)
    assert np.allclose(many, [float(arrival_time(x, v, v_max, a_max, extent)) for x in ds])


@settings(max_examples=60, deadline=None)
@given(
    d=st.floats(0.0, 120.0),
    v=st.floats(0.0, 14.0),
    commands=st.lists(
        st.tuples(st.floats(0.05, 3.0), st.floats(ENV_A_MIN, ENV_A_MAX)), min_size=1, max_size=6
    ),
)
def test_no_vehicle_within_the_limits_arrives_before_arrival_time(
    d: float, v: float, commands: list[tuple[float, float]]
) -> None:
    """Any acceleration profile within `[a_min, a_max]` at speeds up to `v_max` reaches the zone
    no earlier than `arrival_time` (it is the earliest)."""
    v_max = 14.0
    first = float(arrival_time(d, v, v_max, ENV_A_MAX, 11.5))
    t, dd, u = 0.0, d, v
    for dur, acc in commands:
        for _ in range(round(dur / DT)):
            if dd <= 0.0:
                break
            run, u = advance(0.0, u, acc, DT, v_max)
            dd -= run
            t += DT
    if dd <= 0.0:  # it arrived within the step ending at `t`
        assert t >= first - 1e-9


# The tracker -----------------------------------------------------------------------------------

SUB = 0.01  # [s] the random worlds' command and observation grid


@st.composite
def worlds(draw: st.DrawFn) -> dict[str, Any]:
    """A crossing, a view that drops and rises along the ego's path, an ego moving forward,
    observations at irregular intervals and vehicles within the limits (stopping, waiting,
    up to `v_max`, some appearing from far away)."""
    v_max = draw(st.sampled_from([5.0, 10.0, 14.0, 20.0]))
    n_pts = draw(st.integers(1, 6))
    xs = sorted(set(draw(st.lists(st.floats(0.0, 120.0), min_size=n_pts, max_size=n_pts))))
    seen = draw(
        st.lists(st.one_of(st.just(0.0), st.floats(0.0, 150.0)), min_size=len(xs), max_size=len(xs))
    )
    width = draw(st.sampled_from([0.0, 3.5, 7.0]))
    n_obs = draw(st.integers(2, 25))
    gaps = draw(st.lists(st.integers(1, 100), min_size=n_obs, max_size=n_obs))  # in SUB
    moves = draw(st.lists(st.floats(0.0, 15.0), min_size=n_obs, max_size=n_obs))
    # each observation's time stamp off by up to TIME_SLACK either way
    jitter = st.one_of(st.sampled_from([-1.0, 0.0, 1.0]), st.floats(-1.0, 1.0))
    stamps = [TIME_SLACK * x for x in draw(st.lists(jitter, min_size=n_obs, max_size=n_obs))]
    vehicles = []
    for i in range(draw(st.integers(0, 4))):
        d0 = draw(st.one_of(st.floats(-15.0, 60.0), st.floats(60.0, 400.0)))
        v0 = draw(st.one_of(st.just(0.0), st.just(v_max), st.floats(0.0, v_max)))
        cmds = draw(
            st.lists(
                st.tuples(
                    st.integers(0, 300),
                    st.one_of(
                        st.sampled_from([0.0, ENV_A_MIN, ENV_A_MAX]),
                        st.floats(ENV_A_MIN, ENV_A_MAX),
                    ),
                ),
                min_size=1,
                max_size=5,
            )
        )
        length = draw(st.sampled_from([0.0, 4.5, 12.0]))
        vehicles.append({"id": f"c{i}", "d": d0, "v": v0, "length": length, "cmds": sorted(cmds)})
    return {
        "v_max": v_max,
        "view": tuple(zip(xs, seen, strict=True)),
        "width": width,
        "gaps": gaps,
        "moves": moves,
        "stamps": stamps,
        "vehicles": vehicles,
        "explicit_seen": draw(st.booleans()),
        "none_when_empty": draw(st.booleans()),
    }


def command(cmds: list[tuple[int, float]], k: int) -> float:
    a = 0.0
    for k_start, value in cmds:
        if k >= k_start:
            a = value
    return a


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world=worlds())
def test_tracker_contains_every_unseen_vehicle(world: dict[str, Any]) -> None:
    """After every update every vehicle not seen now and not past the zone has `d ≥ hidden`,
    and a world within the assumptions raises no warning — also with every time stamp off by
    up to `TIME_SLACK`."""
    view = CrossingView(world["view"])
    crossing = Crossing("x", 50.0, 53.5, world["width"], world["v_max"], view)
    tracker = CrossingTracker(crossing, ENV_A_MAX)
    state = {v["id"]: (v["d"], v["v"]) for v in world["vehicles"]}
    specs = {v["id"]: v for v in world["vehicles"]}
    k, p_ego = 0, 0.0
    for gap, move, off in zip(world["gaps"], world["moves"], world["stamps"], strict=True):
        seen = float(view.seen(p_ego))
        shown = [
            CrossingVehicle(vid, d, u, specs[vid]["length"])
            for vid, (d, u) in state.items()
            if d <= seen
        ]
        obs: CrossingObs | None = CrossingObs(
            "x", tuple(shown), seen if world["explicit_seen"] else None
        )
        if not shown and world["none_when_empty"]:
            obs = None
        belief = tracker.update(k * SUB + off, p_ego, obs)
        assert belief.warnings == ()
        assert belief.v_max == world["v_max"]
        held = {b.id: b for b in belief.tracked}
        for vid, (d, u) in state.items():
            if d > seen and d >= -(crossing.width + specs[vid]["length"]):
                if vid in held:  # seen before: within its own bounds
                    b = held[vid]
                    assert b.d_min - 1e-9 <= d <= b.d_max + 1e-9, (vid, d, b)
                    assert u <= b.v_max + 1e-9, (vid, u, b)
                else:
                    assert d >= belief.hidden - 1e-9, (vid, d, belief.hidden)
        assert {v.id for v in belief.vehicles} == {
            v.id for v in shown if v.d >= -(crossing.width + v.length)
        }
        # The world moves on, exactly on its grid.
        for _ in range(gap):
            for vid, (d, u) in state.items():
                acc = command(specs[vid]["cmds"], k)
                run, u_new = advance(0.0, u, acc, SUB, world["v_max"])
                state[vid] = (d - run, u_new)
            k += 1
        p_ego += move * gap * SUB


@settings(max_examples=60, deadline=None)
@given(
    view=st.lists(st.floats(0.0, 150.0), min_size=1, max_size=5),
    cycles=st.integers(1, 12),
    t_p=st.sampled_from([0.1, 0.2, 0.5]),
    v_max=st.sampled_from([5.0, 14.0]),
)
def test_with_nothing_seen_the_tracker_holds_the_tree_prediction(
    view: list[float], cycles: int, t_p: float, v_max: float
) -> None:
    """The tree's hoped-for edge (`planner.crossing_checks.hidden_along`, chained over two
    levels as the tree chains them, nothing seen) is what the tracker holds when nothing is
    seen and it observes once every cycle, its allowance for stamps off by `TIME_SLACK`
    included."""
    table = CrossingView(tuple((10.0 * i, s) for i, s in enumerate(view)))
    crossing = Crossing("x", 50.0, 53.5, 7.0, v_max, table)
    tracker = CrossingTracker(crossing, ENV_A_MAX)
    h0 = tracker.update(0.0, 0.0, None).hidden
    t = t_p * np.arange(1, cycles + 1)
    p = 7.0 * t
    held = np.array(
        [tracker.update(float(tk), float(pk), None).hidden for tk, pk in zip(t, p, strict=True)]
    )
    cw = CrossingWorld(50.0, 53.5, 7.0, v_max, ENV_A_MAX, table, h0, *([np.zeros(0)] * 3))
    world = World(np.zeros(0), np.zeros(0), math.inf, crossings=(cw,))
    first = hidden_along(p[None, :1], t[:1], 0.0, np.array([[h0]]), world, t_p)[0]
    rest = hidden_along(p[None, 1:], t[1:], float(t[0]), first[:, -1:], world, t_p)[0]
    tree = np.concatenate([first[0], rest[0]])
    assert np.allclose(tree, held, rtol=1e-12, atol=1e-9)
    assert np.all(held >= table.seen(p) - POSITION_SLACK - 1e-12)
    # the allowance: each cycle the edge comes nearer by v_max (t_p + 2 TIME_SLACK)
    before = np.concatenate([[h0], held[:-1]])
    step = np.maximum(before - v_max * (t_p + 2 * TIME_SLACK), table.seen(p) - POSITION_SLACK)
    assert np.allclose(held, step, rtol=1e-12, atol=1e-9)


# Hope ------------------------------------------------------------------------------------------


def quartic_position(seg: Segments, i: int, t: np.ndarray) -> np.ndarray:
    """Row `i` of a segment at times `t`, from its coefficients: the quartic, then its end
    speed held."""
    p0, v0, a0 = (float(x[i]) for x in (seg.p0, seg.v0, seg.a0))
    c3, c4, tau1 = float(seg.c3[i]), float(seg.c4[i]), float(seg.tau1[i])
    s = np.minimum(t, tau1)
    v1 = v0 + a0 * tau1 + 3 * c3 * tau1**2 + 4 * c4 * tau1**3
    return p0 + v0 * s + 0.5 * a0 * s**2 + c3 * s**3 + c4 * s**4 + v1 * (t - s)


@settings(max_examples=120, deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.floats(30.0, 60.0),  # p0
            speeds,
            st.floats(EGO_A_MIN, EGO_A_MAX),
            st.floats(0.0, EGO_V_MAX),  # v_f
            st.floats(0.2, 6.0),  # t_f
        ),
        min_size=1,
        max_size=5,
    ),
    T=st.sampled_from([0.2, 1.2, 4.8]),
    start=st.sampled_from([0.0, 0.2, 1.4]),
    others=st.lists(
        st.tuples(st.floats(-20.0, 60.0), st.floats(0.0, 15.0), st.sampled_from([0.0, 4.5])),
        min_size=1,
        max_size=3,
    ),
    width=st.sampled_from([0.0, 7.0]),
)
def test_hope_conflict_matches_dense_sampling(
    rows: list[tuple[float, ...]],
    T: float,
    start: float,
    others: list[tuple[float, float, float]],
    width: float,
) -> None:
    p0, v0, a0, vf, tf = (np.array(c) for c in zip(*rows, strict=True))
    seg = quartic_actions(p0, v0, a0, vf, tf, T)
    ok = feasible(seg, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX)
    assume(ok.any())
    seg = seg.take(np.flatnonzero(ok))
    d, v, ln = (np.array(c, dtype=float) for c in zip(*others, strict=True))
    cw = CrossingWorld(60.0, 63.5, width, 14.0, 3.0, CrossingView(((0.0, 0.0),)), 1e3, d, v, ln)
    got = hope_conflict(seg.position_at, start, T, cw, EGO_LENGTH)
    if got.size == 0:  # no window met the segment's time: no row conflicts
        got = np.zeros(len(seg), dtype=bool)
    assert got.shape == (len(seg),)
    t = np.arange(round(T / DT) + 1) * DT
    for i in range(len(seg)):
        p = quartic_position(seg, i, t)
        assert np.all(np.diff(p) >= -1e-9)
        strict = loose = False
        for dj, vj, lj in zip(d, v, ln, strict=True):
            dd = dj - vj * (start + t)
            far = -(width + lj)
            # Exactly at the samples; then widened by what either moves in one step.
            ego_in = (p > cw.z_in) & (p < cw.z_out + EGO_LENGTH)
            veh_in = (dd >= far) & (dd <= 0.0)
            strict |= bool(np.any(ego_in & veh_in))
            e = EGO_V_MAX * DT + 1e-6
            u = vj * DT + 1e-6
            ego_near = (p > cw.z_in - e) & (p < cw.z_out + EGO_LENGTH + e)
            veh_near = (dd >= far - u) & (dd <= u)
            loose |= bool(np.any(ego_near & veh_near))
        if strict:
            assert got[i]
        if got[i]:
            assert loose


# Safety of a motion for one crossing -----------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    h=st.one_of(st.just(math.inf), st.floats(-2.0, 150.0)),
    others=st.lists(
        st.tuples(st.floats(-20.0, 100.0), st.floats(0.0, 16.0), st.sampled_from([0.0, 4.5])),
        max_size=3,
    ),
    tau=st.floats(0.0, 5.0),
    v_max=st.sampled_from([8.0, 14.0]),
)
def test_hoped_for_arrival_is_the_earliest_of_every_vehicle(
    h: float, others: list[tuple[float, float, float]], tau: float, v_max: float
) -> None:
    """`CrossingWorld.arrival`: the hidden edge at `v_max`, each seen vehicle from where its
    constant speed has brought it by `tau`, accelerating from there (stepped)."""
    d, v, ln = (
        (np.array(c, dtype=float) for c in zip(*others, strict=True))
        if others
        else [np.zeros(0)] * 3
    )
    cw = CrossingWorld(50.0, 53.5, 7.0, v_max, 3.0, CrossingView(((0.0, 0.0),)), h, d, v, ln)
    got = float(cw.arrival(np.array([tau]), np.array([h]))[0])
    firsts = [max(h, 0.0) / v_max]
    for dj, vj, lj in zip(d, v, ln, strict=True):
        firsts.append(ref_arrival(dj - vj * tau, vj, v_max, 3.0, 7.0 + lj))
    want = min(firsts)
    if math.isinf(want):
        assert math.isinf(got)
    else:
        assert want - DT - 1e-9 <= got <= want + 1e-9


# Closed loops ----------------------------------------------------------------------------------


# A vehicle seen and then hidden by a view that shrinks once kept no speed bound of its own
# (it was merged into the hidden edge at once): its earliest arrival jumped earlier than the
# previous cycle's first-level check allowed, and no fallback was safe at the next cycle. The
# tracker keeps such a vehicle's own reachable set now (`CrossingTracked`).


def shrinking_view_session() -> tuple[Planner, PlanningSession, CrossingView]:
    # The view up the crossing road drops from 30 m to 5 m one metre past p = 30 (something
    # parked at the corner hides the road once the ego is close).
    view = CrossingView(((0.0, 30.0), (30.0, 30.0), (31.0, 5.0)))
    crossing = Crossing("x", 40.0, 43.5, 7.0, 14.0, view)
    planner = Planner(
        PlannerConfig(v_des=12.0), RangeVisibility(150.0), smoothing=False, crossings=(crossing,)
    )
    return planner, PlanningSession(planner), view


@pytest.mark.parametrize("cycles", [1, 2, 3, 6])  # 6: braking is due at the level's end
@pytest.mark.parametrize("room", [0.5, -0.5])
def test_prepare_holds_a_clearing_action_s_braking_from_the_instant_it_begins(
    cycles: int, room: float
) -> None:
    """A clearing action at the second level (1.2 s) that brakes after `cycles` cycles, with a
    standing lead between where braking at once from there rests and where holding `a_max` one
    more cycle first would: prepare passes it, as the branch brakes from that instant (and the
    next cycle's tree can). With the lead nearer than braking at once rests (`room` < 0), it
    fails."""
    cfg = PlannerConfig()
    lim = cfg.ego_limits
    view = CrossingView(((0.0, 1e3),))  # nothing hidden up the road: the lead decides
    zeros = np.zeros(0)
    cw = CrossingWorld(50.0, 53.5, 7.0, 14.0, ENV_A_MAX, view, 1e3, zeros, zeros, zeros)
    x_clear = targets((cw,), 4.5)[1]
    v0, s = 8.0, cycles * cfg.t_p
    p0 = x_clear - (v0 * (s - 0.5 * cfg.t_p) + 0.5 * lim.a_max * (s - 0.5 * cfg.t_p) ** 2)
    seg, rows = clear_actions(
        np.array([p0]), np.array([v0]), x_clear, lim.a_max, lim.a_min, cfg.t_p, 1.2
    )
    assert rows.size == 1 and float(seg.tau1[0]) == pytest.approx(s)
    pb, vb = p0 + v0 * s + 0.5 * lim.a_max * s * s, v0 + lim.a_max * s
    now = pb + vb * vb / (-2.0 * lim.a_min)
    held = float(
        ego_stop_position(
            np.array([pb]), np.array([vb]), np.array([lim.a_max]), cfg.t_p, lim.v_max, lim.a_min
        )[0]
    )
    assert held > now + 1.0
    lead = now + room + cfg.min_gap + MARGIN  # the lead's rear
    world = World(np.array([lead]), np.array([0.0]), math.inf, crossings=(cw,))
    ok, _ = check_prepare_crossings(
        seg,
        0.2,
        np.array([-np.inf]),
        np.array([[1e3]]),
        world,
        cfg,
        RangeVisibility(500.0),
        extrema(seg),
    )
    assert bool(ok[0]) == (room > 0)


def test_a_vehicle_that_slips_out_of_a_shrinking_view_keeps_a_fallback_safe() -> None:
    planner, session, view = shrinking_view_session()
    waiting = CrossingVehicle("c1", 15.0, 0.0)  # seen, standing 15 m up the crossing road
    ego = EgoState(29.0, 11.4, 0.0, length=4.5)
    first = session.step(
        Observation(0.0, ego, fov_end=179.0, crossings=(CrossingObs("x", (waiting,), 30.0),))
    )
    assert first.status == "nominal"  # too close to stop before the zone: clearing was safe
    k = round(planner.config.t_p / planner.config.dt_out)
    p, v, a = (float(x[k]) for x in (first.trajectory.p, first.trajectory.v, first.trajectory.a))
    assert p > 31.0  # the view has shrunk; the waiting vehicle has not moved, now unseen
    nxt = Observation(
        planner.config.t_p,
        EgoState(p, v, a, length=4.5),
        fov_end=p + 150.0,
        crossings=(CrossingObs("x", (), float(view.seen(p))),),
    )
    second = session.step(nxt)
    assert "unsafe_state" not in {w.code for w in second.warnings}, second.reason


def test_a_shrinking_view_never_leads_into_a_zone_conflict() -> None:
    """The same corner in a closed loop: the waiting vehicle sets off at 2 s (within the
    limits); the ego, left with no safe fallback at 3 s, brakes into the zone and stands in
    it when the vehicle arrives."""
    scenario = {
        "name": "shrinking-corner",
        "duration": 6.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 10.0, "a": 0.0, "length": 4.5},
        "visibility": {"kind": "range", "r": 150.0},
        "planner": {"v_des": 12.0},
        "crossings": [
            {
                "id": "x",
                "zone": [40.0, 43.5],
                "width": 7.0,
                "v_max": 14.0,
                "visibility": {"kind": "table", "points": [[0.0, 30.0], [30.0, 30.0], [31.0, 5.0]]},
                "vehicles": [{"id": "c1", "d": 15.0, "v": 0.0, "accel": [[0.0, 0.0], [2.0, 3.0]]}],
            }
        ],
    }
    s = simulate(scenario_from_dict(scenario), "contingency", smoothing=False)["summary"]
    assert not s["zone_conflict"], s["zone_conflict_t"]


@st.composite
def junctions(draw: st.DrawFn) -> dict[str, Any]:
    """A random closed loop with one or two crossings whose views never shrink along the
    ego's path, crossing traffic timed against the ego's arrival, waiting or stopping in the
    zone, and sometimes a lead in the ego's lane; everything within the world's limits."""
    v_ego = draw(st.floats(4.0, 12.0))
    z = draw(st.floats(35.0, 70.0))
    crossings = []
    for i in range(draw(st.integers(1, 2))):
        zw = draw(st.floats(3.0, 8.0))
        v_max = draw(st.sampled_from([8.0, 14.0]))
        near, far = draw(st.floats(0.0, 25.0)), draw(st.floats(25.0, 120.0))
        p_open = z - draw(st.floats(2.0, 20.0))
        ramp = draw(st.floats(0.5, 8.0))
        points = [[0.0, near], [p_open - ramp, near], [p_open, far]]
        eta = z / v_ego
        vehicles = []
        for k in range(draw(st.integers(1, 2))):
            kind = draw(st.sampled_from(["timed", "waiting", "stop_in_zone"]))
            if kind == "timed":
                v = draw(st.floats(0.3, 1.0)) * v_max
                d = v * eta * draw(st.floats(0.6, 1.4))
                cmds = [[0.0, 0.0], [draw(st.floats(0.0, eta)), draw(st.floats(-8.0, 3.0))]]
            elif kind == "waiting":
                v, d = 0.0, draw(st.floats(1.0, 30.0))
                cmds = [[0.0, 0.0], [draw(st.floats(0.0, 1.5 * eta)), 3.0]]
            else:
                v, d = draw(st.floats(2.0, v_max)), draw(st.floats(5.0, 60.0))
                t_stop = (d + 2.0) / v
                cmds = [[0.0, 0.0], [t_stop, -8.0], [t_stop + draw(st.floats(1.0, 5.0)), 3.0]]
            vehicles.append({"id": f"v{i}{k}", "d": d, "v": v, "length": 4.5, "accel": cmds})
        crossings.append(
            {
                "id": f"x{i}",
                "zone": [z, z + zw],
                "width": draw(st.sampled_from([3.5, 7.0])),
                "v_max": v_max,
                "visibility": {"kind": "table", "points": points},
                "vehicles": vehicles,
            }
        )
        z += zw + draw(st.floats(0.0, 25.0))
    lane = []
    if draw(st.booleans()):
        cmds = [[0.0, 0.0], [draw(st.floats(0.0, 8.0)), draw(st.floats(-8.0, 3.0))]]
        lane.append(
            {
                "id": "lead",
                "p": draw(st.floats(30.0, 60.0)),
                "v": draw(st.floats(0.0, 12.0)),
                "accel": cmds,
            }
        )
    return {
        "name": "random-junction",
        "duration": 10.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": v_ego, "a": 0.0, "length": 4.5},
        "visibility": {"kind": "range", "r": draw(st.sampled_from([40.0, 150.0]))},
        "vehicles": lane,
        "planner": {"v_des": 12.0, "samples": 32},
        "crossings": crossings,
        "smoothing": draw(st.booleans()),
    }


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world=junctions())
def test_contingency_never_shares_a_zone_nor_collides(world: dict[str, Any]) -> None:
    """From a safe start, in a world within the planner's assumptions (views that never shrink),
    some fallback stays safe at every cycle and the closed loop has no zone conflict and no
    collision in the lane."""
    smoothing = world.pop("smoothing")
    trace = simulate(scenario_from_dict(world), "contingency", smoothing=smoothing)
    codes = [{w["code"] for w in c["warnings"]} for c in trace["cycles"]]
    assume("unsafe_state" not in codes[0])  # (not a start the planner could help)
    s = trace["summary"]
    assert not any("unsafe_state" in c for c in codes), [c["t"] for c in trace["cycles"]]
    assert not s["zone_conflict"], s["zone_conflict_t"]
    assert not s["collision"], s["collision_t"]
    assert s["warnings"] == []


def test_a_world_outside_the_assumptions_is_named() -> None:
    """What the containment test never sees: a vehicle faster than `v_max`, one nearer than
    anything could hide, one that moved more than it can."""
    view = CrossingView(((0.0, 20.0),))
    tracker = CrossingTracker(Crossing("x", 50.0, 53.5, 7.0, 10.0, view), ENV_A_MAX)
    tracker.update(0.0, 0.0, CrossingObs("x", (CrossingVehicle("a", 18.0, 5.0),)))
    belief = tracker.update(
        1.0,
        0.0,
        CrossingObs("x", (CrossingVehicle("a", 5.0, 12.0), CrossingVehicle("b", 3.0, 1.0))),
    )
    codes = [code for code, _ in belief.warnings]
    assert codes == ["speed_above_limit", "implausible_motion", "unexpected_participant"]
    assert belief.v_max == 12.0
