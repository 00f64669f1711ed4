"""Quartic segments, the brake action, exact feasibility and the closed-form cost."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.planners import Trajectory
from planner.segments import (
    Segments,
    brake_actions,
    cost,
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
