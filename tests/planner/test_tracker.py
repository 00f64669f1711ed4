"""The hidden-participant tracker never loses a participant it cannot see."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import ConfigError
from planner.tracker import MAX_INTERVALS, HiddenTracker
from planner.visibility import CrestVisibility, TableVisibility

INF = math.inf
TOL = 1e-9


def covered(tracker: HiddenTracker, x: float) -> bool:
    return any(iv.lo - TOL <= x <= iv.hi + TOL for iv in tracker.intervals)


def assert_window_cut_out(tracker: HiddenTracker, lo: float, hi: float) -> None:
    for iv in tracker.intervals:  # a closed [a, b] meets the open (lo, hi) iff a < hi, b > lo
        assert not (iv.lo < hi and iv.hi > lo and lo < hi), f"{iv} meets the visible ({lo}, {hi})"


def assert_lower(tracker: HiddenTracker) -> None:
    expected = min((iv.lo for iv in tracker.intervals), default=INF)
    assert tracker.lower == expected


@st.composite
def worlds(draw, table: bool = False):
    """Steps of (dt, visible window), hidden and seen vehicles, entries and late arrivals."""
    v_max = draw(st.floats(1.0, 20.0))
    n = draw(st.integers(1, 20))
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
    starts = draw(st.lists(st.floats(0.0, 150.0), max_size=6))
    entries = tuple(draw(st.lists(st.floats(0.0, 150.0), max_size=2)))
    # Late arrivals: (entry index, step in which they appear, fraction of that step gone).
    arrivals = []
    if entries and n:
        for _ in range(draw(st.integers(0, 3))):
            arrivals.append((draw(st.integers(0, len(entries) - 1)), draw(st.integers(1, n)),
                             draw(st.floats(0.0, 1.0))))
    n_vehicles = len(starts) + len(arrivals)
    speeds = [[draw(st.floats(0.0, 1.0)) * v_max for _ in dts] for _ in range(n_vehicles)]
    return v_max, dts, windows, starts, entries, arrivals, speeds


def replay(v_max, dts, windows, starts, entries, arrivals, speeds) -> None:
    tracker = HiddenTracker(v_max, [(0.0, INF)], entries, t=0.0)
    xs: list[float | None] = list(starts) + [None] * len(arrivals)
    t = 0.0
    for k, (dt, (lo, hi)) in enumerate(zip(dts, windows, strict=True)):
        t += dt
        for i in range(len(xs)):
            if xs[i] is not None:
                xs[i] += speeds[i][k] * dt
        for j, (e, step, frac) in enumerate(arrivals):
            if step == k:  # appears at the entry `frac` of the way into this step
                xs[len(starts) + j] = entries[e] + speeds[len(starts) + j][k] * dt * (1 - frac)
        # The visible region is [p, fov_end(p)] (visibility.py), both ends seen.
        seen = [x for x in xs if x is not None and lo <= x <= hi]
        tracker.update(t, (lo, hi), seen)
        for x in xs:
            if x is not None and not lo <= x <= hi:
                assert covered(tracker, x), f"lost a hidden vehicle at {x} (step {k})"
        assert_window_cut_out(tracker, lo, hi)
        assert_lower(tracker)


@settings(max_examples=150, deadline=None)
@given(worlds())
def test_tracker_never_loses_a_hidden_vehicle_under_arbitrary_windows(world) -> None:
    replay(*world)


@settings(max_examples=100, deadline=None)
@given(worlds(table=True))
def test_tracker_never_loses_a_hidden_vehicle_behind_a_non_monotone_table_view(world) -> None:
    replay(*world)


# Specific behaviour ------------------------------------------------------------------------


def test_visible_empty_region_stays_empty_when_the_view_shrinks() -> None:
    tracker = HiddenTracker(10.0, [(50.0, INF)], t=0.0)
    assert tracker.update(0.0, (0.0, 60.0)) == 60.0
    # The view shrinks to 40 m: (40, 60) was seen empty and nothing can reach it backwards.
    assert tracker.update(1.0, (0.0, 40.0)) == 60.0
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [(60.0, INF)]


def test_bounded_hidden_interval_grows_forward_by_v_max_dt() -> None:
    tracker = HiddenTracker(5.0, [(10.0, 20.0)], t=0.0)
    tracker.update(2.0, (100.0, 100.0))
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [(10.0, 30.0)]


def test_visible_part_of_a_hidden_interval_is_cut_out_keeping_its_ends() -> None:
    tracker = HiddenTracker(5.0, [(10.0, 40.0)], t=0.0)
    tracker.update(0.0, (20.0, 30.0))
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [(10.0, 20.0), (30.0, 40.0)]


def test_seen_vehicle_that_disappears_into_occlusion_stays_covered() -> None:
    tracker = HiddenTracker.beyond(10.0, 50.0, t=0.0)
    tracker.update(0.0, (0.0, 50.0), [45.0])
    assert tracker.lower == 50.0
    tracker.update(1.0, (0.0, 40.0))  # the vehicle at 45 m is no longer in view
    assert tracker.lower == 45.0
    assert covered(tracker, 45.0) and covered(tracker, 55.0)


def test_entry_feeds_the_hidden_set_while_occluded_only() -> None:
    tracker = HiddenTracker(10.0, [], entries=(30.0,), t=0.0)
    assert tracker.update(0.0, (0.0, 20.0)) == INF  # no time has passed: nobody entered
    assert tracker.update(1.0, (0.0, 20.0)) == 30.0
    assert [(iv.lo, iv.hi) for iv in tracker.intervals] == [(30.0, 40.0)]
    assert tracker.update(2.0, (0.0, 100.0)) == INF  # entry and its reach are in view


def test_single_lane_lower_bound_is_the_running_max_of_fov_end() -> None:
    """The paper's h(t) = max(h(t-), fov_end(p_ego(t))), also for a view that shrinks."""
    for vis in (CrestVisibility(),
                TableVisibility(((0.0, 50.0), (20.0, 40.0), (40.0, 70.0), (60.0, 65.0)))):
        ps = np.linspace(0.0, 80.0, 41)
        tracker = HiddenTracker(20.0, [(0.0, INF)], t=0.0)
        h = -INF
        for k, p in enumerate(ps):
            fov = float(vis.fov_end(p))
            h = max(h, fov)
            assert tracker.update(0.2 * k, (float(p), fov)) == pytest.approx(h)


def test_many_pieces_merge_into_a_superset() -> None:
    pieces = [(3.0 * k, 3.0 * k + 1.0) for k in range(3 * MAX_INTERVALS)]
    tracker = HiddenTracker(1.0, pieces)
    assert len(tracker.intervals) <= MAX_INTERVALS
    for lo, hi in pieces:
        assert covered(tracker, lo) and covered(tracker, hi)


def test_nothing_hidden_gives_an_infinite_lower_bound() -> None:
    assert HiddenTracker(10.0).lower == INF
    assert HiddenTracker.beyond(10.0, 42.0).lower == 42.0


def test_time_going_backwards_is_an_error_naming_t() -> None:
    tracker = HiddenTracker(10.0, t=1.0)
    with pytest.raises(ConfigError) as err:
        tracker.update(0.5, (0.0, 1.0))
    assert err.value.field == "t"


@pytest.mark.parametrize("v_max", [0.0, -1.0, INF, math.nan])
def test_invalid_speed_limit_is_an_error_naming_the_field(v_max: float) -> None:
    with pytest.raises(ConfigError) as err:
        HiddenTracker(v_max)
    assert err.value.field == "env_limits.v_max"
