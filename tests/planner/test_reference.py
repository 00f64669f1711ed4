"""The vectorised tree against the slow scalar reference (`planner.reference`).

Both build the same tree from the same sampled targets; the reference decides every check
exactly, one candidate at a time. Where the reference reports a decision as numerically
ambiguous (a value within rounding of its threshold, an end velocity on a bin edge, a cost tie
between distinct motions) and the two disagree, the example is discarded: both answers are
right. Two parts of the fast tree are conservative by design, and the comparison allows for
exactly that much:
- hope samples the gap every `t_p / 2` and demands `max|a| Δt² / 8` more (what the gap can dip
  between samples): exact hope gaps within that margin count as ambiguous;
- first-level safety checks the first segment on a `dt_out` grid (`p(t_{i+1}) ≤ x_low(t_i)`),
  conservative by up to what the ego covers in one `dt_out`: seen participants start at least
  1 m ahead, and `test_fast_first_level_check_is_sound` covers the rest.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from planner import reference as ref
from planner.checks import (
    World,
    check_hope,
    check_prepare,
    lead_bound,
    peak_state,
    planning_instants,
    stop_bound,
)
from planner.config import ENV_DEFAULT, Limits, PlannerConfig
from planner.crossing_checks import check_first_level
from planner.reach import ego_stop_position
from planner.segments import (
    Segments,
    brake_actions,
    extrema,
    feasible,
    quartic_actions,
    quartic_coefficients,
)
from planner.tree import CONTINGENCY, HOPE_ONLY, build_tree
from planner.visibility import CrestVisibility, RangeVisibility, TableVisibility

CREST = CrestVisibility()
# The paper's others brake harder than the ego (closed-form breakpoint gaps in planner.reach);
# gentler ones take the general piecewise-quadratic path and allow mid-trace contacts.
ACCELS = st.floats(-5.0, 3.0)  # tiny non-zero ones included: no floating-point warnings
ENVS = st.sampled_from([ENV_DEFAULT, Limits(20.0, -5.0, 3.0), Limits(20.0, -3.0, 3.0)])


def fast_end_states(result) -> list[tuple[float, float, float]]:
    return [tuple(float(x[0]) for x in seg.end_state()) for seg in result.branch.segments]


def disagreement(fast, slow) -> str:
    """Empty when the fast tree and the reference agree, else what differs."""
    fs = [s.to_dict() for s in fast.levels]
    rs = [s.to_dict() for s in slow.levels]
    if fs != rs:
        return f"level stats differ:\n fast {fs}\n ref  {rs}"
    if (fast.branch is None) != (slow.branch is None):
        return "one found a branch, the other did not"
    if fast.branch is None:
        return ""
    fe, re_ = fast_end_states(fast), slow.branch.end_states
    if not np.allclose(fe, re_, rtol=0.0, atol=1e-9):
        return f"chosen branch differs:\n fast {fe}\n ref  {re_}"
    if not math.isclose(fast.branch.cost, slow.branch.cost, rel_tol=1e-9, abs_tol=1e-9):
        return f"chosen cost differs: fast {fast.branch.cost!r}, ref {slow.branch.cost!r}"
    return ""


def hope_margin(cfg: PlannerConfig) -> float:
    """How much more than `min_gap` the fast hope check asks of its samples (at most)."""
    lim = cfg.ego_limits
    return max(-lim.a_min, lim.a_max) * (cfg.t_p / 2) ** 2 / 8 + 1e-9


def compare(p0, v0, a0, world, cfg, vis, checks, discard_ambiguous: bool = True) -> None:
    """Assert agreement; inside hypothesis, discard disagreements the reference calls ambiguous."""
    fast = build_tree(p0, v0, a0, world, cfg, vis, checks)
    slow = ref.reference_tree(
        p0, v0, a0, world, cfg, vis, checks, bands={"hope gap": hope_margin(cfg)}
    )
    diff = disagreement(fast, slow)
    if diff and slow.ambiguities and discard_ambiguous:
        event("discarded: the reference reports a numerically ambiguous decision")
        assume(False)
    assert not diff, f"{diff}\n ambiguities: {slow.ambiguities[:5]}"


TABLE = TableVisibility(((0.0, 40.0), (30.0, 45.0), (50.0, 60.0), (70.0, 80.0)))
# A view that shrinks and reaches farther ahead in places (neither monotone nor of a range that
# never grows), and one that shrinks but never reaches farther ahead (slopes ≤ 1): of a
# stretch, its end leaves the least room ahead, though its farthest view need not be the end's.
FALLING = TableVisibility(((0.0, 40.0), (20.0, 70.0), (40.0, 55.0), (60.0, 90.0)))
NARROWING = TableVisibility(((0.0, 50.0), (20.0, 40.0), (40.0, 60.0), (60.0, 70.0)))


@st.composite
def tree_cases(draw):
    t_p, dt_out = draw(st.sampled_from([(0.2, 0.02), (0.1, 0.02), (0.3, 0.05)]))
    cfg = PlannerConfig(
        samples=draw(st.integers(8, 16)),
        bins=draw(st.integers(4, 8)),
        levels=draw(st.integers(2, 3)),
        env_limits=draw(ENVS),
        horizon=draw(st.sampled_from([5.0, 3.0])),
        t_p=t_p,
        dt_out=dt_out,
        qp_dt=t_p,
        min_gap=draw(st.sampled_from([0.0, 0.5])),
        v_des=draw(st.sampled_from([15.0, 8.0])),
        lambda_v=draw(st.sampled_from([1.0, 0.2])),
    )
    lim = cfg.ego_limits
    p0 = draw(st.floats(0.0, 60.0))
    v0 = draw(st.floats(0.0, lim.v_max))
    a0 = draw(st.floats(lim.a_min, lim.a_max))
    n_seen = draw(st.integers(0, 2))
    x = [p0 + cfg.min_gap + draw(st.floats(1.0, 40.0)) for _ in range(n_seen)]
    u = [draw(st.floats(0.0, cfg.env_limits.v_max)) for _ in range(n_seen)]
    vis = draw(st.sampled_from([CREST, RangeVisibility(30.0), TABLE, FALLING, NARROWING]))
    # Tracked participants (seen before, hidden now) beyond the view, some braking to rest;
    # with them the view may have shrunk: the untracked set starts farther out.
    n_tracked = draw(st.integers(0, 2))
    h0 = float(vis.fov_end(p0)) + draw(
        st.floats(0.0, 10.0) if n_tracked == 0 else st.sampled_from([0.0, 40.0])
    )
    tx = [float(vis.fov_end(p0)) + draw(st.floats(0.0, 20.0)) for _ in range(n_tracked)]
    tv = [draw(st.floats(0.0, cfg.env_limits.v_max)) for _ in range(n_tracked)]
    checks = draw(st.sampled_from([CONTINGENCY, HOPE_ONLY]))
    world = World(np.array(x), np.array(u), h0, np.array(tx), np.array(tv))
    return p0, v0, a0, world, cfg, vis, checks


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(tree_cases())
def test_fast_tree_equals_scalar_reference(case) -> None:
    compare(*case)


@pytest.mark.parametrize("checks", [CONTINGENCY, HOPE_ONLY], ids=["contingency", "hope_only"])
@pytest.mark.parametrize("p0", [0.0, 20.0, 35.0, 45.0])
def test_fast_tree_equals_reference_approaching_the_crest(p0: float, checks) -> None:
    cfg = PlannerConfig.paper(samples=16, bins=8, levels=3)
    world = World(np.array([]), np.array([]), float(CREST.fov_end(p0)))
    compare(p0, 14.0, 0.0, world, cfg, CREST, checks, discard_ambiguous=False)


@pytest.mark.parametrize("checks", [CONTINGENCY, HOPE_ONLY], ids=["contingency", "hope_only"])
def test_fast_tree_equals_reference_behind_a_revealed_stationary_vehicle(checks) -> None:
    cfg = PlannerConfig.paper(samples=16, bins=8, levels=3)
    world = World(np.array([62.0]), np.array([0.0]), 62.0)
    compare(38.0, 11.0, -1.0, world, cfg, CREST, checks, discard_ambiguous=False)


def test_contingency_reference_prunes_more_than_hope_only_near_the_crest() -> None:
    """The reference is not vacuous: prepare removes candidates hope alone keeps."""
    cfg = PlannerConfig.paper(samples=16, bins=8, levels=3)
    world = World(np.array([]), np.array([]), float(CREST.fov_end(30.0)))
    cont = ref.reference_tree(30.0, 14.0, 0.0, world, cfg, CREST, CONTINGENCY)
    hope = ref.reference_tree(30.0, 14.0, 0.0, world, cfg, CREST, HOPE_ONLY)
    assert sum(s.prepared for s in cont.levels) < sum(s.prepared for s in hope.levels)
    assert cont.branch is not None and hope.branch is not None
    assert cont.branch.end_states[-1][0] < hope.branch.end_states[-1][0]


def test_reference_reports_no_branch_when_everything_fails() -> None:
    """A stationary vehicle 1 m ahead of an ego at 14 m/s: first-level safety fails for all."""
    cfg = PlannerConfig.paper(samples=8, bins=4, levels=2)
    world = World(np.array([1.0]), np.array([0.0]), 1.0)
    fast = build_tree(0.0, 14.0, 0.0, world, cfg, CREST, CONTINGENCY)
    slow = ref.reference_tree(0.0, 14.0, 0.0, world, cfg, CREST, CONTINGENCY)
    assert slow.branch is None and fast.branch is None
    assert [s.to_dict() for s in fast.levels] == [s.to_dict() for s in slow.levels]
    assert slow.levels[0].prepared == 0


# The reference's own building blocks -----------------------------------------------------------


@pytest.mark.parametrize("degree", range(10))
def test_reference_quadrature_is_exact_up_to_degree_nine(degree: int) -> None:
    got = ref.integrate(lambda t: t**degree, 0.3, 2.1)
    exact = (2.1 ** (degree + 1) - 0.3 ** (degree + 1)) / (degree + 1)
    assert got == pytest.approx(exact, rel=1e-13)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=6), st.floats(0.0, 5.0))
def test_reference_poly_min_never_above_dense_samples(coeffs: list[float], length: float) -> None:
    s = np.linspace(0.0, length, 2001)
    dense = np.polynomial.polynomial.polyval(s, coeffs).min()
    exact = ref.poly_min(coeffs, 0.0, length)
    assert exact <= dense + 1e-9
    # Between samples a polynomial cannot dip by more than max|c''| h² / 8.
    h = length / 2000
    curv = np.abs(
        np.polynomial.polynomial.polyval(
            s, np.polynomial.polynomial.polyder(coeffs, 2) if len(coeffs) > 2 else [0.0]
        )
    ).max()
    assert exact >= dense - curv * h * h / 8 - 1e-9


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 15.0), st.floats(-5.0, 3.0), st.floats(0.0, 15.0), st.floats(0.2, 5.0))
def test_quartic_coefficients_equal_the_direct_2x2_solve(v0, a0, v_f, t_f) -> None:
    c3, c4 = quartic_coefficients(np.array(v0), np.array(a0), np.array(v_f), np.array(t_f))
    r3, r4 = ref.quartic_c3_c4(v0, a0, v_f, t_f)
    assert float(c3) == pytest.approx(r3, rel=1e-12, abs=1e-12)
    assert float(c4) == pytest.approx(r4, rel=1e-12, abs=1e-12)


# Known disagreements ---------------------------------------------------------------------------


def _dip_case() -> tuple[Segments, float, World, PlannerConfig]:
    """A quartic from 12 to 9 m/s behind a lead at 10 m/s, placed so that the exact gap dips
    1.1 mm below zero between two of the hope check's samples (every t_p / 2)."""
    cfg = PlannerConfig.paper()
    start, T = cfg.level_starts[1], cfg.level_durations[1]
    seg = quartic_actions(
        np.array([0.0]), np.array([12.0]), np.array([0.0]), np.array([9.0]), np.array([1.2]), T
    )
    u = 10.0
    tl = np.linspace(0.0, T, 13)
    gaps = u * (start + tl) - seg.state_at(np.broadcast_to(tl, (1, tl.size)))[0][0]
    r = ref.quartic_segment(0.0, 12.0, 0.0, 9.0, 1.2, T)
    exact = ref.min_gap([ref.Piece(0.0, math.inf, (u * start, u))], r.trace(), 0.0, T)
    x = -(exact + gaps.min()) / 2  # exact minimum -δ, every sample +δ
    return seg, start, World(np.array([x]), np.array([u]), math.inf), cfg


def test_hope_dip_case_is_a_real_contact() -> None:
    seg, start, world, _ = _dip_case()
    t = np.linspace(0.0, seg.T, 120001)
    p = seg.state_at(np.broadcast_to(t, (1, t.size)))[0][0]
    gap = world.x[0] + world.u[0] * (start + t) - p
    assert gap.min() < -1e-3
    assert gap[::10000].min() > 1e-3  # every t_p / 2 sample is clear


def test_hope_check_rejects_contact_between_samples() -> None:
    seg, start, world, cfg = _dip_case()
    assert not check_hope(seg, start, world, cfg)[0]


@settings(max_examples=150, deadline=None)
@given(
    st.floats(0.0, 15.0),
    ACCELS,
    st.floats(0.0, 15.0),
    st.floats(0.2, 5.0),
    st.integers(0, 4),
    st.floats(-2.0, 40.0),
    st.floats(0.0, 20.0),
)
def test_fast_hope_check_is_sound_and_at_most_its_margin_conservative(
    v0, a0, v_f, t_f, level, gap, u
) -> None:
    """Accepted by the fast hope check: clear of the prediction exactly. Rejected: the exact
    gap falls short of `min_gap` plus the check's margin."""
    cfg = PlannerConfig(min_gap=0.5)
    start, T = cfg.level_starts[level], cfg.level_durations[level]
    r = ref.quartic_segment(0.0, v0, a0, v_f, t_f, T)
    assume(ref.feasible(r, cfg, ref.Recorder()))
    seg = quartic_actions(
        np.array([0.0]), np.array([v0]), np.array([a0]), np.array([v_f]), np.array([t_f]), T
    )
    world = World(np.array([gap]), np.array([u]), math.inf)
    exact = ref.min_gap([ref.Piece(0.0, math.inf, (gap + u * start, u))], r.trace(), 0.0, T)
    fast = bool(check_hope(seg, start, world, cfg)[0])
    if fast:
        assert exact >= cfg.min_gap - 1e-9
    else:
        assert exact < cfg.min_gap + hope_margin(cfg)


# The fast first-level check against the exact one -------------------------------------------


@settings(max_examples=80, deadline=None)
@given(
    st.floats(0.0, 15.0),
    ACCELS,
    st.floats(0.0, 15.0),
    st.floats(0.2, 5.0),
    st.floats(0.0, 30.0),
    st.floats(0.0, 20.0),
    ENVS,
)
def test_fast_first_level_check_is_sound(v0, a0, v_f, t_f, gap, u, env) -> None:
    """Whatever the fast first-level check accepts, the exact whole-trace check accepts."""
    cfg = PlannerConfig.paper(env_limits=env)
    T = cfg.level_durations[0]
    seg = quartic_actions(
        np.array([0.0]), np.array([v0]), np.array([a0]), np.array([v_f]), np.array([t_f]), T
    )
    r = ref.quartic_segment(0.0, v0, a0, v_f, t_f, T)
    world = World(np.array([gap]), np.array([u]), math.inf)
    rec = ref.Recorder()
    assume(ref.feasible(r, cfg, rec))
    exact = ref.first_level(r, world, cfg, rec)
    fast = bool(check_first_level(seg, world, cfg)[0])
    assume(not rec.ambiguities)
    assert exact or not fast


@settings(max_examples=150, deadline=None)
@given(
    st.floats(0.0, 15.0),
    ACCELS,
    st.floats(0.0, 15.0),
    st.floats(0.2, 5.0),
    st.floats(0.0, 30.0),
    st.floats(0.0, 20.0),
    st.floats(0.0, 40.0),
    ENVS,
)
def test_fast_first_level_check_equals_exact_away_from_its_grid(
    v0, a0, v_f, t_f, gap, u, h_ahead, env
) -> None:
    """Where the gap during the first segment exceeds what the ego covers in one `dt_out`,
    the fast check's grid cannot matter: it must decide exactly like the whole-trace check."""
    cfg = PlannerConfig.paper(env_limits=env)
    T = cfg.level_durations[0]
    seg = quartic_actions(
        np.array([0.0]), np.array([v0]), np.array([a0]), np.array([v_f]), np.array([t_f]), T
    )
    r = ref.quartic_segment(0.0, v0, a0, v_f, t_f, T)
    world = World(np.array([gap]), np.array([u]), h_ahead)
    rec = ref.Recorder()
    assume(ref.feasible(r, cfg, rec))
    lead = ref.brake_trace(0.0, gap, u, cfg.env_limits.a_min)
    assume(ref.min_gap(lead, r.trace(), 0.0, T) > cfg.ego_limits.v_max * cfg.dt_out + 1e-6)
    exact = ref.first_level(r, world, cfg, rec)
    assume(not rec.ambiguities)
    assert bool(check_first_level(seg, world, cfg)[0]) == exact


def test_first_level_check_catches_a_mid_trace_contact_with_ordered_stops() -> None:
    """Ego holds 14 m/s for the first 0.2 s, then brakes at -5 (rest at 22.4 m, t = 3 s);
    a lead 5 m ahead at 9 m/s brakes at only -2 (rest at 25.25 m). The stops are ordered, but
    the gap is 5.1 - 6t + 1.5t² after the first segment: -0.9 m at t = 2 s."""
    cfg = PlannerConfig.paper(env_limits=Limits(20.0, -2.0, 3.0))
    T = cfg.level_durations[0]
    seg = quartic_actions(
        np.array([0.0]), np.array([14.0]), np.array([0.0]), np.array([14.0]), np.array([T]), T
    )
    world = World(np.array([5.0]), np.array([9.0]), math.inf)
    ego_stop = 2.8 + 14.0**2 / 10.0
    assert ego_stop < 5.0 + 9.0**2 / 4.0  # a stop-instant comparison would pass
    r = ref.quartic_segment(0.0, 14.0, 0.0, 14.0, T, T)
    lead = ref.brake_trace(0.0, 5.0, 9.0, -2.0)
    ego = r.trace() + ref.brake_trace(T, 2.8, 14.0, -5.0)
    assert ref.min_gap(lead, ego, 0.0, math.inf) == pytest.approx(-0.9)
    assert not ref.first_level(r, world, cfg, ref.Recorder())
    assert not check_first_level(seg, world, cfg)[0]


@pytest.mark.parametrize(
    ("start", "T"), [(0.0, 0.2), (0.2, 1.2), (1.4, 1.2), (0.2, 0.5), (0.3, 1.0)]
)
def test_planning_instants_are_the_cycles_inside_the_segment_and_its_end(start, T) -> None:
    got = ref.instants(start, T, 0.2)
    assert got[-1] == pytest.approx(T)
    assert all(0.0 < t <= T + 1e-9 for t in got)
    assert all(abs((start + t) / 0.2 - round((start + t) / 0.2)) < 1e-9 for t in got[:-1])
    np.testing.assert_allclose(planning_instants(start, T, 0.2), got, atol=1e-12)


def test_prepare_fails_at_a_mid_segment_instant_although_the_end_is_prepared() -> None:
    """Over the crest at 14 m/s slowing to 11 m/s: 0.4 s into the second level the ego could
    no longer stop before the edge it has seen by then, though at the end it could."""
    cfg = PlannerConfig.paper()
    start, T = cfg.level_starts[1], cfg.level_durations[1]
    p0, v0, v_f = 26.5, 14.0, 11.0
    world = World(np.array([]), np.array([]), float(CREST.fov_end(p0)))
    seg = quartic_actions(
        np.array([p0]), np.array([v0]), np.array([0.0]), np.array([v_f]), np.array([1.2]), T
    )
    pe, ve, ae = seg.end_state()
    h_end = float(CREST.fov_end(pe[0]))
    lim = cfg.ego_limits
    assert ego_stop_position(pe, ve, ae, cfg.t_p, lim.v_max, lim.a_min)[0] < h_end - 0.5
    r = ref.quartic_segment(p0, v0, 0.0, v_f, 1.2, T)
    assert ref.feasible(r, cfg, ref.Recorder())
    ok, _ = ref.prepare(r, start, world.h0, world, cfg, CREST, ref.Recorder())
    assert not ok
    assert not check_prepare(seg, start, np.array([world.h0]), world, cfg, CREST)[0][0]


@pytest.mark.parametrize("checks", [CONTINGENCY, HOPE_ONLY], ids=["contingency", "hope_only"])
def test_fast_tree_equals_reference_when_a_brake_stops_exactly_at_a_level_end(checks) -> None:
    """15 m/s braking at -5 stops at t = 3 s, the end of a single 3 s level (to rounding)."""
    cfg = PlannerConfig.paper(
        samples=12, bins=6, levels=1, horizon=3.0, t_p=0.1, dt_out=0.02, qp_dt=0.1, v_des=5.0
    )
    world = World(np.array([]), np.array([]), float(CREST.fov_end(0.0)))
    compare(0.0, 14.999999999999998, 1.0, world, cfg, CREST, checks, discard_ambiguous=False)


# The fast prepare check (decided by bounds where it can) against the reference -------------


def _prepare_batch(rng, cfg, level, p0, v0, n=16):
    """Feasible sampled quartics from one parent state, and its brake action: the fast
    segments and the reference's."""
    lim = cfg.ego_limits
    T = cfg.level_durations[level]
    targets = [
        (a, v, t)
        for a, v, t in zip(
            rng.uniform(lim.a_min, lim.a_max, n),
            rng.uniform(0.0, lim.v_max, n),
            rng.uniform(0.2, 5.0, n),
            strict=True,
        )
        if ref.feasible(ref.quartic_segment(p0, v0, a, v, t, T), cfg, ref.Recorder())
    ]
    a0, v_f, t_f = (np.array([x[k] for x in targets]) for k in range(3))
    one = np.ones(len(targets))
    quart = quartic_actions(p0 * one, v0 * one, a0, v_f, t_f, T)
    brake = brake_actions(np.array([p0]), np.array([v0]), lim.a_min, T)
    segs = Segments(
        *(
            np.append(getattr(quart, k), getattr(brake, k))
            for k in ("p0", "v0", "a0", "c3", "c4", "tau1")
        ),
        T=T,
    )
    refs = [ref.quartic_segment(p0, v0, *x, T) for x in targets]
    return segs, [*refs, ref.brake_segment(p0, v0, lim.a_min, T)]


@pytest.mark.parametrize(
    "cfg",
    [PlannerConfig.paper(), PlannerConfig.paper(horizon=1.0, levels=5)],
    ids=["paper", "short-levels"],
)
@pytest.mark.parametrize(
    "vis",
    [CREST, RangeVisibility(20.0), TABLE, FALLING, NARROWING],
    ids=["crest", "range", "table", "falling-table", "narrowing-table"],
)
def test_fast_prepare_check_decides_like_the_reference(vis, cfg) -> None:
    """Batches of feasible segments from parent states (within the limits, as below the root)
    before, at and past the crest, at every speed, with nothing, a standing or moving
    participants ahead (one close and faster than the ego), tracked ones (hidden now, just
    beyond the view's end, with the untracked set far beyond: a view that shrank) and hidden
    bounds at and beyond the view: decided by bounds, by the segment's end or instant by
    instant, each gets the reference's verdict (unless the reference calls it ambiguous) and
    its view bound `g`, never beyond the one its planning instants give. (With short levels
    the last instant falls within rounding of the end.)"""
    rng = np.random.default_rng(7)
    verdicts = {True: 0, False: 0}
    for level, p0, v0, (seen, tracked), h_extra in itertools.product(
        range(1, cfg.levels),
        np.arange(0.0, 61.0, 10.0),
        (0.0, 8.0, 13.0, 15.0),
        (
            ([], []),
            ([(12.0, 0.0)], []),
            ([(6.0, 9.0), (30.0, 3.0)], []),
            ([(4.0, 14.0)], []),
            ([(25.0, 4.0)], [(1.0, 6.0), (4.0, 0.5)]),
        ),
        (0.0, 2.0),
    ):
        start = cfg.level_starts[level]
        segs, refs = _prepare_batch(rng, cfg, level, p0, v0)
        fov = float(vis.fov_end(p0))
        # With tracked participants the view has shrunk: the untracked set starts 40 m
        # beyond it, and the branch has seen up to the view's end (plus `h_extra`).
        world = World(
            np.array([p0 + cfg.min_gap + d for d, _ in seen]),
            np.array([u for _, u in seen]),
            fov + (40.0 if tracked else 0.0),
            np.array([fov + d for d, _ in tracked]),
            np.array([u for _, u in tracked]),
        )
        g_parent = np.full(len(segs), fov + h_extra)
        ok, g_end, _ = check_prepare(segs, start, g_parent, world, cfg, vis)
        local = planning_instants(start, segs.T, cfg.t_p)
        g_seen = np.maximum(np.max(vis.fov_end(segs.position_at(local)), axis=1), g_parent)
        assert np.all(g_end <= g_seen)
        for i, r in enumerate(refs):
            rec = ref.Recorder()
            want, g_want = ref.prepare(r, start, g_parent[i], world, cfg, vis, rec)
            assert g_end[i] == pytest.approx(g_want, abs=1e-9), (level, p0, v0, seen, i)
            if not rec.ambiguities:
                assert bool(ok[i]) == want, (level, p0, v0, seen, i)
                verdicts[want] += 1
    assert min(verdicts.values()) > 100  # both verdicts, often


@pytest.mark.parametrize(
    "vis",
    [
        RangeVisibility(6.0),
        TableVisibility(
            (
                (0.0, 14.0),
                (12.0, 14.5),
                (13.0, 30.0),
                (26.0, 31.0),
                (27.0, 57.0),
                (50.0, 58.0),
                (51.0, 80.0),
            )
        ),
    ],
    ids=["short-range", "occluder-plateaus"],
)
def test_fast_checks_decide_like_the_reference_against_tracked_participants(vis) -> None:
    """A vehicle seen before and hidden now behind a view that shrank (the untracked set lies
    40 m beyond the view), standing or slow where the candidates' fallbacks come to rest:
    prepare (by bounds or instant by instant) and first-level safety give the reference's
    verdicts, and the tracked vehicle decides many of them."""
    cfg = PlannerConfig.paper()
    lim = cfg.ego_limits
    rng = np.random.default_rng(11)
    binding = {"prepare": 0, "first level": 0}
    for level, p0, v0 in itertools.product(range(cfg.levels), (0.0, 20.0, 45.0), (5.0, 10.0, 14.0)):
        start = cfg.level_starts[level]
        segs, refs = _prepare_batch(rng, cfg, level, p0, v0)
        local = planning_instants(start, segs.T, cfg.t_p)
        p, v, a = segs.state_at(np.broadcast_to(local, (len(segs), local.size)))
        stops = ego_stop_position(p, v, a, cfg.t_p, lim.v_max, lim.a_min).max(axis=1)
        fov = float(vis.fov_end(p0))
        free = World(np.zeros(0), np.zeros(0), fov + 40.0)
        g0 = np.full(len(segs), -math.inf)
        ok_free = check_prepare(segs, start, g0, free, cfg, vis)[0]
        first_free = check_first_level(segs, free, cfg)
        for q, u in ((0.3, 0.0), (0.6, 0.0), (0.5, 3.0)):
            x = float(np.quantile(stops, q)) + cfg.min_gap
            if x <= fov:
                continue  # it would have been seen
            world = World(np.zeros(0), np.zeros(0), fov + 40.0, np.array([x]), np.array([u]))
            ok = check_prepare(segs, start, g0, world, cfg, vis)[0]
            first = check_first_level(segs, world, cfg) if level == 0 else None
            for i, r in enumerate(refs):
                rec = ref.Recorder()
                want = ref.prepare(r, start, -math.inf, world, cfg, vis, rec)[0]
                if not rec.ambiguities:
                    assert bool(ok[i]) == want, (level, p0, v0, q, u, i)
                    binding["prepare"] += bool(ok_free[i]) and not want
                if first is not None:
                    rec = ref.Recorder()
                    want = ref.first_level(r, world, cfg, rec)
                    if not rec.ambiguities:
                        assert bool(first[i]) == want, (p0, v0, q, u, i)
                        binding["first level"] += bool(first_free[i]) and not want
    assert binding["prepare"] > 50 and binding["first level"] > 5, binding


def _sampled_quartic(level, p0, v0, a0, v_f, t_f):
    """A quartic of the paper's configuration at `level` from `(p0, v0, a0)` to `(v_f, 0)` at
    `t_f` (an infeasible one skips the example): `(cfg, seg, extrema, 241 times over it)`."""
    cfg = PlannerConfig.paper()
    lim = cfg.ego_limits
    T = cfg.level_durations[level]
    seg = quartic_actions(
        np.array([p0]), np.array([v0]), np.array([a0]), np.array([v_f]), np.array([t_f]), T
    )
    assume(feasible(seg, lim.v_max, lim.a_min, lim.a_max)[0])
    return cfg, seg, extrema(seg), np.linspace(0.0, T, 241)


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 4),
    st.floats(0.0, 20.0),
    ACCELS,
    st.floats(0.0, 20.0),
    st.floats(0.2, 5.0),
    st.floats(0.0, 20.0),
)
def test_lead_bound_is_never_below_the_lead_along_the_segment(level, v0, a0, v_f, t_f, u) -> None:
    """The bound that lets the prepare check skip a candidate's instants against a seen
    participant moving at `u` is above `p(t) - u t` at every time of the segment (densely
    sampled), for the highest speed `peak_state` gives."""
    _, seg, (_, v_hi, _, a_hi), t = _sampled_quartic(level, 3.0, v0, a0, v_f, t_f)
    lead = seg.position_at(t)[0] - u * t
    v_top, _ = peak_state(seg, v_hi, a_hi)
    bound = lead_bound(seg, seg.end_state()[0], v_top, u)[0]
    assert bound >= lead.max() - 1e-9


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 4), st.floats(0.0, 20.0), ACCELS, st.floats(0.0, 20.0), st.floats(0.2, 5.0))
def test_stop_bound_is_never_below_a_stop_along_the_segment(level, v0, a0, v_f, t_f) -> None:
    """The bound that lets the prepare check skip a candidate's instants is above the
    fallback's stop position from every state of the segment (densely sampled)."""
    cfg, seg, (_, v_hi, _, a_hi), t = _sampled_quartic(level, 0.0, v0, a0, v_f, t_f)
    lim = cfg.ego_limits
    p, v, a = seg.state_at(t[None, :])
    stops = ego_stop_position(p, v, a, cfg.t_p, lim.v_max, lim.a_min)
    top = stop_bound(seg.end_state()[0], *peak_state(seg, v_hi, a_hi), cfg)[0]
    assert top >= stops.max() - 1e-9
