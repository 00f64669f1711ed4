"""Which fallback is safe (`planner.conflict`) against a dense simulation of the motion and
brute-force worst cases: crossing traffic that may occupy the zone from its earliest arrival on,
lane participants braking as hard as they can."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from planner.config import Limits, PlannerConfig
from planner.conflict import crossings_clear, lane_clear
from planner.crossing import CrossingView, CrossingWorld, Motion
from tests.planner.test_crossing import (
    DT,
    EGO_A_MAX,
    EGO_A_MIN,
    EGO_LENGTH,
    EGO_V_MAX,
    RefMotion,
    accels,
    advance,
    speeds,
)

STEP = 0.2


def cfg_with(env_a_min: float) -> PlannerConfig:
    return PlannerConfig(env_limits=Limits(v_max=20.0, a_min=env_a_min, a_max=3.0))


def one(x: float) -> np.ndarray:
    return np.array([float(x)])


def ref_lowest(x: float, u: float, a_min: float, n: int) -> np.ndarray:
    """A lane participant braking at `a_min` from `(x, u)`, on the grid, `n` samples."""
    out = [x]
    for _ in range(n - 1):
        x, u = advance(x, u, a_min, DT, math.inf)
        out.append(x)
    return np.array(out)


@settings(max_examples=150, deadline=None)
@given(
    v=speeds,
    a=accels,
    t_hold=st.sampled_from([0.0, 0.2]),
    dx=st.one_of(st.just(-math.inf), st.floats(-5.0, 60.0)),
    others=st.lists(
        st.tuples(st.one_of(st.floats(0.0, 3.0), st.floats(0.0, 40.0)), st.floats(0.0, 20.0)),
        max_size=2,
    ),
    dh=st.one_of(st.just(math.inf), st.floats(0.0, 150.0)),
    env_a_min=st.sampled_from([-8.0, -5.0, -3.0]),
)
# A lead whose rear is at the ego's front, driving away: the gap at the start counts.
@example(v=10.0, a=0.0, t_hold=0.0, dx=5.0, others=[(0.0, 20.0)], dh=math.inf, env_a_min=-8.0)
# A hold braking harder than the lead may: the gap dips inside the hold.
@example(
    v=10.13, a=-5.0, t_hold=0.2, dx=0.575, others=[(2.0039, 9.916)], dh=math.inf, env_a_min=-3.0
)
def test_lane_clear_matches_the_whole_motion(
    v: float,
    a: float,
    t_hold: float,
    dx: float,
    others: list[tuple[float, float]],
    dh: float,
    env_a_min: float,
) -> None:
    """A fallback passes the lane checks iff its whole motion, from its start, keeps `min_gap`
    behind every lane participant braking from its state at the start and rests `min_gap`
    behind the hidden bound."""
    cfg = cfg_with(env_a_min)
    gap = cfg.min_gap
    ref = RefMotion(0.0, v, a, t_hold, dx, STEP)
    assume(ref.tie > 1e-6)
    m = Motion(one(0.0), one(v), one(a), t_hold, dx, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX, STEP)
    bases = [(one(x), one(u)) for x, u in others]
    H = one(dh)
    got = bool(lane_clear(m, bases, H, cfg)[0])
    n = len(ref.p)
    worst = min(
        [math.inf, *(float(np.min(ref_lowest(x, u, env_a_min, n) - ref.p)) for x, u in others)]
    )
    rest_room = dh - ref.rest
    if got:
        assert worst >= gap - 1e-6, worst
        assert rest_room >= gap - 1e-6
    if worst >= gap + 1e-4 and rest_room >= gap + 1e-4:
        assert got


@settings(max_examples=150, deadline=None)
@given(
    v=speeds,
    a=accels,
    t_hold=st.sampled_from([0.0, 0.2]),
    target=st.sampled_from([None, 0, 1]),
    zones=st.lists(st.tuples(st.floats(-10.0, 80.0), st.floats(0.5, 10.0)), min_size=1, max_size=2),
    arrivals=st.lists(
        st.one_of(st.just(0.0), st.just(math.inf), st.floats(0.0, 12.0)), min_size=2, max_size=2
    ),
    offset=st.sampled_from([0.0, 0.2, 1.0]),
)
def test_crossings_clear_matches_the_worst_arrivals(
    v: float,
    a: float,
    t_hold: float,
    target: int | None,
    zones: list[tuple[float, float]],
    arrivals: list[float],
    offset: float,
) -> None:
    """A motion is safe for a crossing whose traffic may be in the zone at any time from its
    earliest arrival on iff it is never in the zone then: it rests `min_gap` before it, or its
    rear has left it by then. With an `offset`, the motion starts after a first part (here: `a`
    held for `offset`) and arrivals inside that part see the ego where the part has it."""
    gap = 2.0
    cws = [
        CrossingWorld(
            z, z + w, 7.0, 14.0, 3.0, CrossingView(((0.0, 0.0),)), 0.0, *([np.zeros(0)] * 3)
        )
        for z, w in sorted(zones, key=lambda zw: zw[0] + zw[1])
    ]
    k = None if target is None else min(target, len(cws) - 1)
    x_clear = -math.inf if k is None else cws[k].z_out + EGO_LENGTH + 1e-6
    arr = [np.asarray(t) for t in arrivals[: len(cws)]]
    if offset:
        assume(t_hold == 0.0)  # the first part is the hold; the fallback starts at its end
    # The reference: one motion from the root, the first part included.
    ref = RefMotion(0.0, v, a, offset or t_hold, x_clear, STEP)
    assume(ref.tie > 1e-6)
    if offset:
        start = RefMotion(0.0, v, a, offset, -math.inf, STEP)
        k0 = round(offset / DT)
        p1, v1 = float(start.p[k0]), float(start.v[k0])
        m = Motion(one(p1), one(v1), one(0.0), 0.0, x_clear, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX, STEP)

        def before(t: float) -> np.ndarray:
            return one(start.position(t))

        got = bool(crossings_clear(m, arr, cws, EGO_LENGTH, gap, offset, before)[0])
    else:
        m = Motion(one(0.0), one(v), one(a), t_hold, x_clear, EGO_V_MAX, EGO_A_MIN, EGO_A_MAX, STEP)
        got = bool(crossings_clear(m, arr, cws, EGO_LENGTH, gap)[0])
    unsafe = False  # some sample at or after an arrival in the zone
    roomy = True  # every sample from a step before an arrival on clear of the zone by a margin
    for cw, t in zip(cws, arrivals, strict=False):
        if math.isinf(t):
            t = 1e9  # never: the planner asks where the motion rests
        k_after = min(math.ceil(t / DT - 1e-9), len(ref.p) - 1)
        k_before = max(min(math.floor(t / DT + 1e-9) - 1, len(ref.p) - 1), 0)
        late, early = ref.p[k_after:], ref.p[k_before:]
        unsafe |= bool(np.any((late > cw.z_in) & (late < cw.z_out + EGO_LENGTH)))
        e = EGO_V_MAX * DT + 1e-4
        roomy &= not np.any((early > cw.z_in - gap - e) & (early < cw.z_out + EGO_LENGTH + e))
    if got:
        assert not unsafe
    if roomy:
        assert got


def test_first_level_checks_the_first_segment_whichever_fallback_follows() -> None:
    from planner.checks import World
    from planner.crossing_checks import first_level_safe
    from planner.segments import brake_actions

    # The lead may brake at -2 m/s² only; the ego brakes at -5 from 11.5 m/s, 4.1 cm behind a
    # lead at 11 m/s: it closes 0.5² / (2 · 3) = 4.17 cm before the speeds match — contact.
    cfg = PlannerConfig(min_gap=0.0, env_limits=Limits(v_max=20.0, a_min=-2.0, a_max=3.0))
    passed = CrossingWorld(
        -20.0, -16.0, 7.0, 14.0, 3.0, CrossingView(((0.0, 100.0),)), 100.0, *([np.zeros(0)] * 3)
    )  # any crossing offers a clearing fallback; this one lies behind: it brakes at once
    world = World(np.array([0.041]), np.array([11.0]), math.inf, crossings=(passed,))
    seg = brake_actions(np.array([0.0]), np.array([11.5]), EGO_A_MIN, 0.2)

    def positions(tl: np.ndarray) -> np.ndarray:
        return seg.state_at(np.broadcast_to(tl, (1, tl.size)))[0]

    t = np.arange(201) * DT
    assert np.min(0.041 + 11.0 * t - t * t - positions(t)[0]) < 0.0  # the segment collides
    assert not first_level_safe(0.2, positions, seg.end_state(), world, cfg)[0]
