"""Quartic segments, the brake and clearing actions, exact feasibility and the closed-form
cost."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.crossing import Motion
from planner.planners import Trajectory
from planner.segments import (
    Segments,
    brake_actions,
    clear_actions,
    cost,
    extrema,
    feasible,
    quartic_actions,
    quartic_coefficients,
    sample_targets,
)

V_MAX, A_MIN, A_MAX = 15.0, -5.0, 3.0


def one(x: float) -> np.ndarray:
    return np.array([float(x)])


def quartic(v0: float, a0: float, v_f: float, t_f: float, T: float, p0: float = 0.0) -> Segments:
    return quartic_actions(one(p0), one(v0), one(a0), one(v_f), one(t_f), T)


def states(seg: Segments, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p, v, a = seg.state_at(np.broadcast_to(t, (1, t.size)))
    return p[0], v[0], a[0]


def uncut_poly(seg: Segments):
    """The quartic itself, ignoring `tau1` (numpy polynomial, lowest order first)."""
    return np.polynomial.Polynomial([seg.p0[0], seg.v0[0], 0.5 * seg.a0[0], seg.c3[0], seg.c4[0]])


quartic_args = st.tuples(
    st.floats(-50.0, 50.0),
    st.floats(0.0, 15.0),
    st.floats(-5.0, 3.0),
    st.floats(0.0, 15.0),
    st.floats(0.2, 5.0),
)


# Boundary conditions -------------------------------------------------------------------------


@settings(max_examples=80, deadline=None)
@given(quartic_args)
def test_quartic_starts_at_the_parent_state_and_meets_v_f_with_zero_acceleration(args) -> None:
    p0, v0, a0, v_f, t_f = args
    seg = quartic(v0, a0, v_f, t_f, T=t_f + 1.0, p0=p0)
    p, v, a = states(seg, np.array([0.0, t_f]))
    assert (p[0], v[0], a[0]) == pytest.approx((p0, v0, a0), abs=1e-12)
    assert v[1] == pytest.approx(v_f, abs=1e-9)
    assert a[1] == pytest.approx(0.0, abs=1e-9)
    # The quartic's own derivative agrees with the state's velocity and acceleration.
    poly = uncut_poly(seg)
    assert poly.deriv()(t_f) == pytest.approx(v_f, abs=1e-9)
    assert poly.deriv(2)(t_f) == pytest.approx(0.0, abs=1e-9)


def test_quartic_coefficients_of_a_rest_to_rest_speed_change() -> None:
    """From (v0, 0) to (v_f, 0): c3 = Δv / t_f², c4 = -Δv / (2 t_f³) (hand-derived)."""
    c3, c4 = quartic_coefficients(one(10.0), one(0.0), one(4.0), one(2.0))
    assert float(c3[0]) == pytest.approx(-6.0 / 4.0)
    assert float(c4[0]) == pytest.approx(6.0 / 16.0)


@settings(max_examples=60, deadline=None)
@given(quartic_args, st.floats(0.05, 0.95))
def test_quartic_longer_than_the_segment_is_cut_at_T(args, frac: float) -> None:
    p0, v0, a0, v_f, t_f = args
    T = frac * t_f
    seg = quartic(v0, a0, v_f, t_f, T=T, p0=p0)
    assert seg.tau1[0] == T
    poly = uncut_poly(seg)
    p, v, a = (float(x[0]) for x in seg.end_state())
    assert p == pytest.approx(poly(T), abs=1e-9)
    assert v == pytest.approx(poly.deriv()(T), abs=1e-9)
    assert a == pytest.approx(poly.deriv(2)(T), abs=1e-9)  # not zeroed: the next level goes on


@settings(max_examples=60, deadline=None)
@given(quartic_args, st.floats(0.1, 3.0))
def test_after_t_f_velocity_is_held_and_acceleration_is_zero(args, extra: float) -> None:
    p0, v0, a0, v_f, t_f = args
    seg = quartic(v0, a0, v_f, t_f, T=t_f + extra, p0=p0)
    p_f = uncut_poly(seg)(t_f)
    t = t_f + np.linspace(1e-6, extra, 7)
    p, v, a = states(seg, t)
    np.testing.assert_allclose(v, v_f, atol=1e-9)
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_allclose(p, p_f + v_f * (t - t_f), atol=1e-8)
    assert float(seg.end_state()[2][0]) == 0.0


# Feasibility --------------------------------------------------------------------------------


def dense_extrema(seg: Segments, n: int = 20001) -> tuple[float, float, float, float]:
    t = np.linspace(0.0, seg.T, n)
    _, v, a = states(seg, t)
    return v.min(), v.max(), a.min(), a.max()


@pytest.mark.parametrize(("t_f", "ok"), [(2.9, False), (3.1, True)])
def test_feasibility_catches_an_interior_acceleration_peak(t_f: float, ok: bool) -> None:
    """From rest acceleration to rest acceleration, a peaks at 1.5 Δv / t_f mid-way: 6 m/s
    in 2.9 s needs 3.10 m/s² (> a_max) although a = 0 at both ends."""
    seg = quartic(5.0, 0.0, 11.0, t_f, T=t_f)
    _, _, a = states(seg, np.array([0.0, t_f]))
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    assert dense_extrema(seg)[3] == pytest.approx(1.5 * 6.0 / t_f, rel=1e-6)
    assert bool(feasible(seg, V_MAX, A_MIN, A_MAX)[0]) is ok


def test_feasibility_catches_an_interior_velocity_overshoot_above_v_max() -> None:
    """Starting at 14.5 m/s with a = +3 and ending at 14.9 m/s: v overshoots 15 in between."""
    seg = quartic(14.5, 3.0, 14.9, 1.0, T=1.0)
    _, v, _ = states(seg, np.array([0.0, 1.0]))
    assert v.max() <= V_MAX
    _v_lo, v_hi, a_lo, a_hi = dense_extrema(seg)
    assert v_hi > V_MAX + 1e-3
    assert a_lo >= A_MIN and a_hi <= A_MAX  # only the velocity is out of bounds
    assert not feasible(seg, V_MAX, A_MIN, A_MAX)[0]
    assert feasible(seg, V_MAX + 1.0, A_MIN, A_MAX)[0]


def test_feasibility_catches_an_interior_velocity_undershoot_below_zero() -> None:
    """Starting at 0.5 m/s with a = -3 and ending at 0.2 m/s: v goes negative in between."""
    seg = quartic(0.5, -3.0, 0.2, 1.0, T=1.0)
    _, v, _ = states(seg, np.array([0.0, 1.0]))
    assert v.min() >= 0.0
    v_lo, _, a_lo, a_hi = dense_extrema(seg)
    assert v_lo < -1e-3
    assert a_lo >= A_MIN and a_hi <= A_MAX
    assert not feasible(seg, V_MAX, A_MIN, A_MAX)[0]


@settings(max_examples=150, deadline=None)
@given(quartic_args, st.floats(0.2, 5.0))
def test_feasibility_agrees_with_dense_sampling_away_from_the_limits(args, T: float) -> None:
    _, v0, a0, v_f, t_f = args
    seg = quartic(v0, a0, v_f, t_f, T=T)
    v_lo, v_hi, a_lo, a_hi = dense_extrema(seg)
    margin = min(v_lo, V_MAX - v_hi, a_lo - A_MIN, A_MAX - a_hi)
    ok = bool(feasible(seg, V_MAX, A_MIN, A_MAX)[0])
    if margin > 1e-3:
        assert ok
    elif margin < -1e-9:  # dense samples never overstate a violation
        assert not ok


# The brake action ---------------------------------------------------------------------------


def test_brake_action_stops_at_a_min_then_rests() -> None:
    seg = brake_actions(one(100.0), one(10.0), A_MIN, 3.0)
    assert seg.tau1[0] == pytest.approx(2.0)
    p, v, a = states(seg, np.array([0.0, 1.0, 2.0, 2.5, 3.0]))
    np.testing.assert_allclose(p, [100.0, 107.5, 110.0, 110.0, 110.0], atol=1e-12)
    np.testing.assert_allclose(v, [10.0, 5.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(a, [A_MIN, A_MIN, A_MIN, 0.0, 0.0])
    assert feasible(seg, V_MAX, A_MIN, A_MAX)[0]
    assert float(seg.end_state()[2][0]) == 0.0


def test_brake_action_shorter_than_the_stop_ends_still_braking() -> None:
    seg = brake_actions(one(0.0), one(10.0), A_MIN, 1.2)
    p, v, a = (float(x[0]) for x in seg.end_state())
    assert (p, v, a) == pytest.approx((10.0 * 1.2 - 2.5 * 1.44, 4.0, A_MIN))


# Cost ---------------------------------------------------------------------------------------


def simpson(y: np.ndarray, t: np.ndarray) -> float:
    h = t[1] - t[0]
    return float(h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum()))


def numeric_cost(seg: Segments, v_des: float, lam: float, n: int = 4000) -> float:
    """`∫ j² + λ (v - v_des)² dt` by composite Simpson on each smooth piece (no jumps)."""
    tau, T = float(seg.tau1[0]), seg.T
    poly = uncut_poly(seg)
    total = 0.0
    if tau > 1e-12:
        t = np.linspace(0.0, tau, n + 1)
        total += simpson(poly.deriv(3)(t) ** 2 + lam * (poly.deriv()(t) - v_des) ** 2, t)
    if T - tau > 1e-12:
        t = np.linspace(tau, T, n + 1)
        total += simpson(lam * (poly.deriv()(tau) - v_des) ** 2 + 0.0 * t, t)
    return total


@settings(max_examples=60, deadline=None)
@given(quartic_args, st.floats(0.2, 5.0), st.floats(0.0, 15.0), st.floats(0.0, 3.0))
def test_cost_closed_form_equals_numerical_integration(args, T, v_des, lam) -> None:
    _, v0, a0, v_f, t_f = args
    seg = quartic(v0, a0, v_f, t_f, T=T)
    closed = float(cost(seg, v_des, lam, one(a0), 0.02)[0])  # a_prev = a0: no jump
    numeric = numeric_cost(seg, v_des, lam)
    # Ending before T the quartic has a = 0 already: no jump out of it either.
    assert closed == pytest.approx(numeric, rel=1e-7, abs=1e-7)


def test_brake_jumps_cost_delta_a_squared_over_dt_out() -> None:
    """Into braking from a = +1 (Δa = -6) and out of it at standstill (Δa = +5)."""
    dt = 0.02
    seg = brake_actions(one(0.0), one(10.0), A_MIN, 3.0)
    got = float(cost(seg, 15.0, 1.0, one(1.0), dt)[0])
    smooth = numeric_cost(seg, 15.0, 1.0)
    assert got - smooth == pytest.approx((36.0 + 25.0) / dt, rel=1e-9)


def test_brake_still_moving_at_the_segment_end_pays_only_the_jump_in() -> None:
    dt = 0.02
    seg = brake_actions(one(0.0), one(10.0), A_MIN, 1.0)
    got = float(cost(seg, 15.0, 1.0, one(A_MIN), dt)[0])
    assert got == pytest.approx(numeric_cost(seg, 15.0, 1.0), rel=1e-9)
    got = float(cost(seg, 15.0, 1.0, one(0.0), dt)[0])
    assert got - numeric_cost(seg, 15.0, 1.0) == pytest.approx(25.0 / dt, rel=1e-9)


def test_brake_from_standstill_pays_for_the_jump_to_zero_acceleration() -> None:
    """At rest with a = +1, the brake action holds still (a = 0): Δa = -1 is not free."""
    dt = 0.02
    seg = brake_actions(one(0.0), one(0.0), A_MIN, 1.0)
    _, _, a = states(seg, np.array([0.5, 1.0]))
    np.testing.assert_array_equal(a, 0.0)
    got = float(cost(seg, 15.0, 1.0, one(1.0), dt)[0])
    assert got == pytest.approx(15.0**2 * 1.0 + 1.0 / dt, rel=1e-12)


def test_jump_cost_is_the_jerk_integral_of_the_served_samples() -> None:
    """`Δa² / dt_out` is what the served trajectory's jerk integral charges for a step in a."""
    dt = 0.02
    t = np.arange(11) * dt
    a = np.where(t < 0.1 - 1e-9, 1.0, A_MIN)  # one step of Δa = -6
    traj = Trajectory.from_samples(dt, t, np.zeros_like(t), np.zeros_like(t), a)
    assert traj.jerk_cost() == pytest.approx(36.0 / dt)


# The clearing action: a second phase that brakes to rest -----------------------------------

STEP, LEVEL = 0.2, 1.2


def clear(p0: float, v0: float, x: float) -> tuple[Segments, np.ndarray]:
    return clear_actions(one(p0), one(v0), x, A_MAX, A_MIN, STEP, LEVEL)


clear_args = st.tuples(st.floats(-20.0, 20.0), st.floats(0.0, 14.0), st.floats(0.01, 14.0))


@settings(max_examples=80, deadline=None)
@given(clear_args)
def test_clear_action_is_the_clearing_fallback_after_its_hold(args) -> None:
    """Where the action exists (braking begins inside the level), it is the fallback that
    clears `x` with nothing held, state for state; where it does not, braking would begin at
    the level's start or after its end."""
    p0, v0, ahead = args
    x = p0 + ahead
    seg, rows = clear(p0, v0, x)
    m = Motion(one(p0), one(v0), one(0.0), 0.0, x, 1e3, A_MIN, A_MAX, STEP)
    t_b = float(m.brake_start()[0][0])
    assert rows.size == (0.0 < t_b < LEVEL + 1e-9)  # braking due at the end: it accelerates
    if not rows.size:
        return
    assert float(seg.tau1[0]) == pytest.approx(t_b, abs=1e-12)
    t = np.linspace(0.0, LEVEL, 241)
    t_rest = t_b + float(m.brake_start()[2][0]) / -A_MIN
    t = t[(np.abs(t - t_b) > 1e-6) & (np.abs(t - t_rest) > 1e-6)]  # a jumps at both
    p, v, a = states(seg, t)
    mp, mv, ma = m.state_at(t[None, :])
    np.testing.assert_allclose(p, mp[0], atol=1e-9)
    np.testing.assert_allclose(v, mv[0], atol=1e-9)
    np.testing.assert_allclose(a, ma[0], atol=1e-12)
    assert p[-1] <= m.rest()[0] + 1e-9


@settings(max_examples=80, deadline=None)
@given(clear_args, st.one_of(st.just(0.0), st.floats(0.01, 20.0)))
def test_second_phase_matches_its_stepped_motion_and_its_extrema(args, extra: float) -> None:
    """State, end state and extrema of a segment that accelerates, then brakes at `a2` to
    rest within the segment or not, against 0.1 ms steps of its own definition."""
    p0, v0, _ = args
    tau = 0.05 + extra / 40.0  # 0.05 … 0.55 s of accelerating
    T = tau + extra / 8.0  # … then braking, maybe to rest
    seg = Segments(one(p0), one(v0), one(A_MAX), one(0.0), one(0.0), one(tau), T, one(A_MIN))
    dt = 1e-4
    t = np.arange(round(T / dt) + 1) * dt
    acc = np.where(t < tau, A_MAX, A_MIN)
    vel = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(acc[:-1] * dt)]), 0.0)
    # exact per step: constant acceleration within each, clipped at rest
    pos = p0 + np.concatenate([[0.0], np.cumsum((vel[:-1] + vel[1:]) / 2.0 * dt)])
    p, v, _ = states(seg, t)
    np.testing.assert_allclose(v, vel, atol=2e-3)
    np.testing.assert_allclose(p, pos, atol=2e-3)
    pe, ve, ae = seg.end_state()
    p_T, v_T, _ = states(seg, np.array([T]))
    assert (pe[0], ve[0]) == pytest.approx((p_T[0], v_T[0]), abs=1e-12)
    if extra == 0.0:  # no second phase within the segment
        assert ae[0] == A_MAX
    else:
        assert ae[0] == (A_MIN if v0 + A_MAX * tau + A_MIN * (T - tau) > 1e-9 else 0.0)
    v_lo, v_hi, a_lo, a_hi = extrema(seg)
    assert v_hi[0] == pytest.approx(v0 + A_MAX * tau, abs=1e-12)
    # (the accelerating phase's least speed is its start, the parent's end: not included)
    assert v_lo[0] == pytest.approx(vel[t >= tau - dt / 2].min(), abs=2e-3)
    assert a_lo[0] == (A_MIN if tau + 1e-12 < T else A_MAX) and a_hi[0] == A_MAX


def test_clear_action_past_v_max_is_infeasible() -> None:
    """The fallback would cruise at `v_max`; the action cannot, so it is refused."""
    seg, rows = clear(0.0, 14.0, 14.0)
    assert rows.size == 1
    assert not feasible(seg, V_MAX, A_MIN, A_MAX)[0]
    assert feasible(seg, 30.0, A_MIN, A_MAX)[0]


@settings(max_examples=60, deadline=None)
@given(clear_args, st.floats(0.0, 15.0), st.floats(-5.0, 3.0))
def test_clear_action_cost_is_its_speed_error_and_three_jumps(args, v_des, a_prev) -> None:
    """No jerk within its phases; the jumps into accelerating, into braking and out of it
    at standstill (if reached within the level) cost `Δa² / dt_out` each."""
    p0, v0, ahead = args
    seg, rows = clear(p0, v0, p0 + ahead)
    if not rows.size:
        return
    dt, lam = 0.02, 0.7
    t = np.linspace(0.0, LEVEL, 24001)
    _, v, _ = states(seg, t)
    smooth = simpson(lam * (v - v_des) ** 2, t)
    tau = float(seg.tau1[0])
    v_b = v0 + A_MAX * tau
    jumps = (A_MAX - a_prev) ** 2
    if tau < LEVEL - 1e-9:  # (braking due at the level's end falls to the next level)
        jumps += (A_MIN - A_MAX) ** 2
    if tau + v_b / -A_MIN < LEVEL:
        jumps += A_MIN**2
    got = float(cost(seg, v_des, lam, one(a_prev), dt)[0])
    assert got == pytest.approx(smooth + jumps / dt, rel=1e-6)


def test_rows_of_a_mixed_batch_are_as_each_row_alone() -> None:
    """Quartics, brake actions and clearing actions braking at different times, interleaved in
    one batch (the second phase is worked out on its own rows): every row's states (at times of
    its own and at shared ones), end state, extrema and cost are those of the row alone."""
    rng = np.random.default_rng(7)
    p0, v0 = rng.uniform(0.0, 20.0, 6), rng.uniform(2.0, 12.0, 6)
    parts = [
        quartic_actions(
            p0, v0, rng.uniform(-2.0, 2.0, 6), rng.uniform(0, 15, 6), rng.uniform(0.2, 3, 6), LEVEL
        ),
        clear_actions(p0, v0, 25.0, A_MAX, A_MIN, STEP, LEVEL)[0],
        brake_actions(p0, v0, A_MIN, LEVEL),
        clear_actions(p0, v0, 32.0, A_MAX, A_MIN, STEP, LEVEL)[0],
        # slow and close: at rest before the level ends
        clear_actions(
            20.5 - rng.uniform(0.1, 0.5, 6),
            rng.uniform(0.2, 1.5, 6),
            20.5,
            A_MAX,
            A_MIN,
            STEP,
            LEVEL,
        )[0],
    ]
    batch = Segments.concat(parts, LEVEL)
    alone = [part.take(np.array([i])) for part in parts for i in range(len(part))]
    assert batch.a2 is not None and len(batch) == len(alone)
    assert len({float(t) for t in batch.tau1[batch.a2 < 0]}) > 2  # braking at different times
    stops = batch.tau1 + batch.v1 / -A_MIN
    assert np.any((batch.a2 < 0) & (stops < LEVEL - 0.2))  # and some at rest within the level
    own = np.linspace(0.0, LEVEL, 7)[None, :] + rng.uniform(0.0, 0.15, (len(batch), 7))
    shared = np.linspace(0.0, LEVEL, 25)
    a_prev = rng.uniform(-5.0, 3.0, len(batch))
    got = (batch.state_at(own), batch.position_at(shared), batch.end_state(), extrema(batch))
    cost_batch = cost(batch, 12.0, 0.7, a_prev, 0.02)
    # a second phase's end state is `state_at`'s at T, to the bit
    second = np.flatnonzero(batch.a2)
    at_T = batch.state_at(np.full(len(batch), LEVEL))
    for x_end, x_at in zip(got[2], at_T, strict=True):
        np.testing.assert_array_equal(x_end[second], x_at[second])
    for i, row in enumerate(alone):
        mine = [x[0] for x in row.state_at(own[i : i + 1])]
        np.testing.assert_allclose([x[i] for x in got[0]], mine, atol=1e-12)
        np.testing.assert_allclose(got[1][i], row.position_at(shared)[0], atol=1e-12)
        np.testing.assert_allclose([x[i] for x in got[2]], np.ravel(row.end_state()), atol=1e-12)
        np.testing.assert_allclose([x[i] for x in got[3]], np.ravel(extrema(row)), atol=1e-12)
        assert cost_batch[i] == pytest.approx(cost(row, 12.0, 0.7, a_prev[i : i + 1], 0.02)[0])


def test_a_second_phase_from_standstill_or_from_the_start() -> None:
    """Edge rows: one already at rest where its second phase would begin is a row without one
    (states and cost); one whose first phase has no length brakes from the start, as the brake
    action does (states and cost, its jump into braking included)."""
    T = LEVEL
    z = one(0.0)
    stopped = Segments(one(1.0), one(5.0), one(A_MIN), z, z, one(1.0), T, one(A_MIN))
    plain = brake_actions(one(1.0), one(5.0), A_MIN, T)  # at rest at 1.0 s, then standing
    t = np.linspace(0.0, T, 61)
    for x, y in zip(states(stopped, t), states(plain, t), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-12)
    assert cost(stopped, 12.0, 1.0, one(1.0), 0.02) == pytest.approx(
        cost(plain, 12.0, 1.0, one(1.0), 0.02)
    )
    at_once = Segments(one(1.0), one(5.0), one(0.0), z, z, z, T, one(A_MIN))
    brake = brake_actions(one(1.0), one(5.0), A_MIN, T)
    t = t[np.abs(t - 1.0) > 1e-6]  # (each reaches rest at 1.0 s: its left limit there)
    for x, y in zip(states(at_once, t), states(brake, t), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-12)
    assert cost(at_once, 12.0, 1.0, one(2.0), 0.02) == pytest.approx(
        cost(brake, 12.0, 1.0, one(2.0), 0.02)
    )


# Sampling ------------------------------------------------------------------------------------


@pytest.mark.parametrize("v0", [0.0, 5.0, 10.0, 14.0])
def test_firm_speed_change_samples_from_rest_acceleration_are_feasible(v0: float) -> None:
    """The sampler's firm half must contain feasible firm changes of speed (PLANNER.md §4)."""
    q, n_firm = 128, 32
    v_f, t_f = sample_targets(one(v0), one(0.0), q, 15.0, V_MAX, A_MIN, A_MAX, 0.2, 5.0)
    v_f, t_f = v_f[0, :n_firm], t_f[0, :n_firm]
    a_ref = np.where(v_f >= v0, A_MAX, -A_MIN)
    unclipped = (t_f > 0.2) & (t_f < 5.0) & (v_f != v0)
    assert unclipped.sum() >= 10
    seg = quartic_actions(np.zeros(n_firm), np.full(n_firm, v0), np.zeros(n_firm), v_f, t_f, 5.0)
    ok = feasible(seg, V_MAX, A_MIN, A_MAX)
    # Peak acceleration of these quartics is 1.5 |Δv| / t_f; firm means close to the limit.
    peak = 1.5 * np.abs(v_f - v0) / t_f
    assert np.all(ok[unclipped]), f"peaks at {np.round(peak[unclipped] / a_ref[unclipped], 3)}"
