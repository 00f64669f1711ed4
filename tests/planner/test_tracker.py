"""The tracker's belief contains every participant the ego does not see (planner.tracker)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import ENV_DEFAULT, Limits
from planner.errors import ConfigError
from planner.margins import POSITION_SLACK, TIME_SLACK
from planner.tracker import (
    MAX_INTERVALS,
    HiddenTracker,
    brake_lower,
    reach_upper,
)
from planner.visibility import CrestVisibility, TableVisibility

INF = math.inf
TOL = 1e-9
ENV = ENV_DEFAULT


def covered(tracker: HiddenTracker, x: float) -> bool:
    return any(iv.lo - TOL <= x <= iv.hi + TOL for iv in tracker.intervals)


def contains(
    tracker: HiddenTracker, vid: str, x: float, v: float, late: tuple[float, float] = (0.0, 0.0)
) -> bool:
    """`vid` at `(x, v)` lies in the belief: in the untracked set, or in its own reachable set
    (`late`: how far behind `p_min`, `v_min` a stamp error may put it)."""
    if covered(tracker, x):
        return True
    for b in tracker.belief().tracked:
        if b.id == vid:
            return b.p_min - late[0] - TOL <= x <= b.p_max + TOL and v >= b.v_min - late[1] - 1e-9
    return False


def step(x: float, v: float, a: float, dt: float, v_max: float) -> tuple[float, float]:
    """Exact constant-acceleration motion with the speed kept in `[0, v_max]`."""
    if a < 0 and v + a * dt < 0:
        s = v / -a
        return x + v * s + 0.5 * a * s * s, 0.0
    if a > 0 and v + a * dt > v_max:
        s = max((v_max - v) / a, 0.0)
        return x + v * s + 0.5 * a * s * s + v_max * (dt - s), v_max
    return x + v * dt + 0.5 * a * dt * dt, min(max(v + a * dt, 0.0), v_max)


@st.composite
def worlds(draw, table: bool = False, jitter: bool = False):
    """Limits, steps of (dt, visible window), vehicles with their accelerations per step
    (braking, accelerating, stopping, within the limits), entries and late arrivals; views
    that drop and rise (arbitrary windows, or a non-monotone table view from a moving ego)."""
    env = Limits(
        v_max=draw(st.floats(1.0, 25.0)),
        a_min=draw(st.floats(-10.0, -0.5)),
        a_max=draw(st.floats(0.5, 5.0)),
    )
    n = draw(st.integers(1, 25))
    dts = [0.0] + [draw(st.floats(0.01, 1.0)) for _ in range(n)]
    if table:
        ps = sorted(set(draw(st.lists(st.floats(-20.0, 200.0), min_size=1, max_size=6))))
        vis = TableVisibility(tuple((p, p + draw(st.floats(0.0, 60.0))) for p in ps))
        p_ego, windows = 0.0, []
        for dt in dts:
            p_ego += dt * draw(st.floats(0.0, 15.0))
            windows.append((p_ego, float(vis.fov_end(p_ego))))
    else:
        windows = []
        for _ in dts:
            lo = draw(st.floats(-10.0, 120.0))
            windows.append((lo, lo + draw(st.floats(0.0, 80.0))))
    starts = draw(st.lists(st.tuples(st.floats(0.0, 150.0), st.floats(0.0, 1.0)), max_size=6))
    entries = tuple(draw(st.lists(st.floats(0.0, 150.0), max_size=2)))
    # Late arrivals: (entry index, step in which they appear, fraction of that step gone).
    arrivals = []
    if entries and n:
        for _ in range(draw(st.integers(0, 3))):
            arrivals.append(
                (
                    draw(st.integers(0, len(entries) - 1)),
                    draw(st.integers(1, n)),
                    draw(st.floats(0.0, 1.0)),
                )
            )
    accel = st.one_of(
        st.just(env.a_min), st.just(env.a_max), st.just(0.0), st.floats(env.a_min, env.a_max)
    )
    accels = [[draw(accel) for _ in dts] for _ in range(len(starts) + len(arrivals))]
    stamps = [draw(st.floats(-TIME_SLACK, TIME_SLACK)) if jitter else 0.0 for _ in dts]
    return env, dts, windows, starts, entries, arrivals, accels, stamps


def replay(env, dts, windows, starts, entries, arrivals, accels, stamps) -> None:
    tracker = HiddenTracker(env, [(0.0, INF)], entries, t=stamps[0])
    state: list[tuple[float, float] | None] = [(x, f * env.v_max) for x, f in starts]
    state += [None] * len(arrivals)
    t = 0.0
    for k, (dt, (lo, hi)) in enumerate(zip(dts, windows, strict=True)):
        t += dt
        for i, s in enumerate(state):
            if s is not None:
                state[i] = step(*s, accels[i][k], dt, env.v_max)
        for j, (e, when, frac) in enumerate(arrivals):
            if when == k:  # appears at the entry `frac` of the way into this step
                state[len(starts) + j] = step(
                    entries[e], 0.0, accels[len(starts) + j][k], dt * (1 - frac), env.v_max
                )
        # The visible region is [p, fov_end(p)] (visibility.py), both ends seen.
        seen = [
            (f"v{i}", s[0], s[1]) for i, s in enumerate(state) if s is not None and lo <= s[0] <= hi
        ]
        belief = tracker.update(t + stamps[k], (lo, hi), seen)
        assert belief.warnings == (), belief.warnings  # every vehicle obeys the limits
        late = (
            (2.0 * TIME_SLACK * env.v_max, -2.0 * TIME_SLACK * env.a_min)
            if any(stamps)
            else (0.0, 0.0)
        )
        for i, s in enumerate(state):
            if s is not None and not lo <= s[0] <= hi:
                assert contains(tracker, f"v{i}", *s, late), (
                    f"lost v{i} at {s} (step {k}): {tracker.to_dict()}"
                )
        for iv in tracker.intervals:  # the visible region is cut out, but for the slack
            assert not (
                lo < iv.lo < hi - POSITION_SLACK
                or lo < iv.hi < hi - POSITION_SLACK
                or iv.lo <= lo < hi - POSITION_SLACK <= iv.hi
            ), (iv, lo, hi)
        assert tracker.lower == min((iv.lo for iv in tracker.intervals), default=INF)
        assert belief.nearest <= tracker.lower


SETTINGS = settings(max_examples=250, deadline=None, derandomize=True)


@SETTINGS
@given(worlds())
def test_belief_contains_every_unseen_vehicle_under_arbitrary_windows(world) -> None:
    replay(*world)


@SETTINGS
@given(worlds(table=True))
def test_belief_contains_every_unseen_vehicle_behind_a_view_that_drops_and_rises(world) -> None:
    replay(*world)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(worlds(table=True, jitter=True))
def test_belief_contains_every_unseen_vehicle_with_time_stamps_off_by_the_slack(world) -> None:
    """A stamp off by up to TIME_SLACK: the upper bounds and the untracked set still contain
    every vehicle; the lower bounds within `v_max · 2 TIME_SLACK` and `|a_min| · 2 TIME_SLACK`
    (the stated margin)."""
    replay(*world)


# A vehicle that leaves the view ----------------------------------------------------------------


def test_a_vehicle_lost_by_a_rounding_error_at_the_view_edge_stays_in_the_belief() -> None:
    """Issue case 1: a lead at v_max reaches the occluder's plateau exactly (10 + 20 · 0.2 is
    14.000000000000004): its reachable set is kept, from its braking bound to v_max's reach."""
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 60.0), [("lead", 10.0, 20.0)], ahead_of=0.0)
    belief = tracker.update(0.2, (2.4, 14.0), [], ahead_of=2.4)
    (lead,) = belief.tracked
    assert lead.id == "lead" and lead.t_seen == 0.0
    assert lead.p_min == pytest.approx(14.0 - POSITION_SLACK)  # raised to the view's end
    assert lead.v_min == pytest.approx(20.0 - 8.0 * 0.2)
    assert lead.p_max >= 10.0 + 20.0 * 0.2 + POSITION_SLACK
    assert belief.lower == pytest.approx(60.0 - POSITION_SLACK)
    assert belief.nearest == lead.p_min


def test_a_tracked_vehicle_brakes_on_from_its_raised_bound_to_a_standstill() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 60.0), [("lead", 10.0, 20.0)], ahead_of=0.0)
    tracker.update(0.2, (2.4, 14.0), [], ahead_of=2.4)
    for k in range(2, 30):  # the view stays behind it: it may have stopped anywhere beyond
        belief = tracker.update(0.2 * k, (2.4, 14.0), [], ahead_of=2.4)
    x, v = 14.0 - POSITION_SLACK, 20.0 - 8.0 * 0.2
    assert belief.tracked[0].p_min == pytest.approx(x + v * v / 16.0)
    assert belief.tracked[0].v_min == 0.0


def test_a_vehicle_still_seen_is_not_also_a_phantom_where_it_was() -> None:
    """Issue case 2: a lead driving away past a view plateau; while it is seen nothing stands
    where it was, so the hidden bound stays where the view reached before it shrank."""
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 100.0), [("lead", 40.0, 15.0)], ahead_of=0.0)
    belief = tracker.update(0.2, (2.0, 45.0), [("lead", 43.0, 15.0)], ahead_of=2.0)
    assert belief.tracked == () and belief.nearest == pytest.approx(100.0 - POSITION_SLACK)
    belief = tracker.update(0.4, (4.0, 45.0), [], ahead_of=4.0)  # now it is past the plateau
    (lead,) = belief.tracked
    x, v = brake_lower(43.0, 15.0, 0.2, ENV.a_min)
    assert lead.p_min == pytest.approx(max(x, 45.0 - POSITION_SLACK)) and lead.v_min == v


def test_a_tracked_vehicle_leaves_the_belief_when_the_view_shows_everywhere_it_could_be() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 30.0), [("car", 20.0, 5.0)], ahead_of=0.0)
    assert tracker.update(0.2, (0.0, 20.5), [], ahead_of=0.0).tracked  # hidden behind 20.5
    up = reach_upper(20.0, 5.0, 0.4 + 2 * TIME_SLACK, ENV.a_max, ENV.v_max)[0]
    # The view opens to just short of its farthest reach: it may still be there.
    assert tracker.update(0.4, (0.0, up), [], ahead_of=0.0).tracked
    # The view passes it: it is nowhere in the lane (it has left).
    up = reach_upper(20.0, 5.0, 0.6 + 2 * TIME_SLACK, ENV.a_max, ENV.v_max)[0]
    belief = tracker.update(0.6, (0.0, up + 2 * POSITION_SLACK + 0.01), [], ahead_of=0.0)
    assert belief.tracked == ()


def test_a_tracked_vehicle_at_the_untracked_sets_end_joins_it() -> None:
    """Standing at the untracked set's lower end is the worse case: the tracked participant's
    reachable set becomes part of that set, and no list of vanished vehicles grows forever."""
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 30.0), [("car", 29.0, 10.0)], ahead_of=0.0)
    belief = tracker.update(0.2, (0.0, 30.0), [], ahead_of=0.0)
    assert belief.tracked == ()
    assert covered(tracker, brake_lower(29.0, 10.0, 0.2, ENV.a_min)[0])
    assert tracker.lower == pytest.approx(30.0 - POSITION_SLACK)


def test_a_seen_vehicle_reappears_and_is_seen_only() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 30.0), [("car", 20.0, 5.0)], ahead_of=0.0)
    tracker.update(0.2, (0.0, 20.5), [], ahead_of=0.0)
    belief = tracker.update(0.4, (0.0, 40.0), [("car", 22.0, 5.0)], ahead_of=0.0)
    assert belief.tracked == () and belief.warnings == ()


# What the assumptions do not explain is said ----------------------------------------------


def test_a_speed_above_the_limit_widens_the_assumptions_and_is_reported() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    belief = tracker.update(0.0, (0.0, 60.0), [("fast", 30.0, 25.0)], ahead_of=0.0)
    assert [w.code for w in belief.warnings] == ["speed_above_limit"]
    assert "vehicle fast: its speed" in belief.warnings[0].message
    assert tracker.v_max == 25.0
    belief = tracker.update(0.2, (1.0, 31.0), [], ahead_of=1.0)  # it went on at 25 m/s
    assert belief.tracked[0].p_max >= 30.0 + 25.0 * 0.2


def test_a_speed_seen_after_a_vehicle_vanished_widens_its_reach_too() -> None:
    """Two vehicles of one faster world (40 m/s): A vanishes at 20 m/s, then B, seen, shows
    that 20 m/s is exceeded. A keeps being contained as it accelerates alike: its reach grows
    with the widened speed limit, not the one it vanished with."""
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)

    def state(x0: float, t: float) -> tuple[float, float]:
        return x0 + 20.0 * t + 1.5 * t * t, 20.0 + 3.0 * t

    for k in range(17):
        t = round(0.2 * k, 10)
        (xa, va), (xb, vb) = state(60.0, t), state(30.0, t)
        fov = 200.0 if k == 0 else xa - (0.5 if k == 16 else 1.0)  # B in view, A just not
        seen = [(vid, x, v) for vid, x, v in (("A", xa, va), ("B", xb, vb)) if x <= fov]
        belief = tracker.update(t, (8.0 * t, fov), seen, ahead_of=8.0 * t)
        assert "implausible_motion" not in [w.code for w in belief.warnings]
        if k:
            assert contains(tracker, "A", xa, va), (t, tracker.to_dict())


def test_a_vehicle_that_brakes_harder_than_the_limits_is_reported() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 60.0), [("lead", 30.0, 20.0)], ahead_of=0.0)
    x, v = brake_lower(30.0, 20.0, 0.2, -12.0)  # -12 m/s² where the limit is -8
    belief = tracker.update(0.2, (1.0, 60.0), [("lead", x, v)], ahead_of=1.0)
    assert [w.code for w in belief.warnings] == ["implausible_motion"]


def test_a_vehicle_appearing_where_nothing_could_hide_is_reported() -> None:
    tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
    tracker.update(0.0, (0.0, 60.0), [], ahead_of=0.0)
    belief = tracker.update(0.2, (1.0, 60.0), [("ghost", 30.0, 5.0)], ahead_of=1.0)
    assert [w.code for w in belief.warnings] == ["unexpected_participant"]


# The untracked set ---------------------------------------------------------------------------


def test_visible_empty_region_stays_empty_when_the_view_shrinks() -> None:
    tracker = HiddenTracker(ENV, [(50.0, INF)], t=0.0)
    assert tracker.update(0.0, (0.0, 60.0)).lower == 60.0 - POSITION_SLACK
    # The view shrinks to 40 m: (40, 60) was seen empty and nothing can reach it backwards.
    assert tracker.update(1.0, (0.0, 40.0)).lower == 60.0 - POSITION_SLACK
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [(60.0 - POSITION_SLACK, INF)]


def test_bounded_hidden_interval_grows_forward_by_v_max_dt() -> None:
    tracker = HiddenTracker(Limits(v_max=5.0), [(10.0, 20.0)], t=0.0)
    tracker.update(2.0, (100.0, 100.0))
    (iv,) = tracker.intervals
    assert iv.lo == 10.0
    assert iv.hi == pytest.approx(20.0 + 5.0 * (2.0 + 2 * TIME_SLACK) + POSITION_SLACK)


def test_visible_part_of_a_hidden_interval_is_cut_out_keeping_its_ends() -> None:
    tracker = HiddenTracker(Limits(v_max=5.0), [(10.0, 40.0)], t=0.0)
    tracker.update(0.0, (20.0, 30.0))
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [
        (10.0, 20.0),
        (30.0 - POSITION_SLACK, 40.0),
    ]


def test_entry_feeds_the_hidden_set_while_occluded_only() -> None:
    tracker = HiddenTracker(Limits(v_max=10.0), [], entries=(30.0,), t=0.0)
    assert tracker.update(0.0, (0.0, 20.0)).lower == INF  # no time has passed: nobody entered
    assert tracker.update(1.0, (0.0, 20.0)).lower == 30.0
    (iv,) = tracker.intervals
    assert iv.hi == pytest.approx(40.0, abs=0.1)
    assert tracker.update(2.0, (0.0, 100.0)).lower == INF  # entry and its reach are in view


def test_single_lane_lower_bound_is_the_running_max_of_fov_end() -> None:
    """The paper's h(t) = max(h(t-), fov_end(p_ego(t))), also for a view that shrinks."""
    for vis in (
        CrestVisibility(),
        TableVisibility(((0.0, 50.0), (20.0, 40.0), (40.0, 70.0), (60.0, 65.0))),
    ):
        ps = np.linspace(0.0, 80.0, 41)
        tracker = HiddenTracker(ENV, [(0.0, INF)], t=0.0)
        h = -INF
        for k, p in enumerate(ps):
            fov = float(vis.fov_end(p))
            h = max(h, fov)
            lower = tracker.update(0.2 * k, (float(p), fov), ahead_of=float(p)).lower
            assert lower == pytest.approx(max(h - POSITION_SLACK, p))  # never behind the ego


def test_many_pieces_merge_into_a_superset() -> None:
    pieces = [(3.0 * k, 3.0 * k + 1.0) for k in range(3 * MAX_INTERVALS)]
    tracker = HiddenTracker(Limits(v_max=1.0), pieces)
    assert len(tracker.intervals) <= MAX_INTERVALS
    for lo, hi in pieces:
        assert covered(tracker, lo) and covered(tracker, hi)


def test_nothing_hidden_gives_an_infinite_lower_bound() -> None:
    assert HiddenTracker(ENV).lower == INF
    assert HiddenTracker.beyond(ENV, 42.0).lower == 42.0


def test_time_going_backwards_is_an_error_naming_t() -> None:
    tracker = HiddenTracker(ENV, t=1.0)
    with pytest.raises(ConfigError) as err:
        tracker.update(0.5, (0.0, 1.0))
    assert err.value.field == "t"


def test_limits_that_are_not_limits_are_an_error_naming_the_field() -> None:
    with pytest.raises(ConfigError) as err:
        HiddenTracker(20.0)  # type: ignore[arg-type]
    assert err.value.field == "env_limits"
