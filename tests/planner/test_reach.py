"""Reachable lower bounds and the exact whole-trace fallback check (`planner.reach`)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner import reference as ref
from planner.reach import (
    MARGIN,
    ego_fallback_phases,
    ego_stop_position,
    fallback_clear_of_hidden,
    fallback_clear_of_seen,
    min_gap_profiles,
    other_brake_phases,
    other_lower,
)

EGO_V_MAX, EGO_A_MIN, EGO_A_MAX = 15.0, -5.0, 3.0
ENV_V_MAX, ENV_A_MIN, ENV_A_MAX = 20.0, -8.0, 3.0
T_P = 0.2


def arr(*xs: float) -> tuple[np.ndarray, ...]:
    return tuple(np.array([float(x)]) for x in xs)


def step(p: float, v: float, a: float, dt: float, v_max: float) -> tuple[float, float]:
    """Exact constant-acceleration step with the velocity held in `[0, v_max]`."""
    if a < 0 and v + a * dt < 0:
        s = v / -a
        return p + v * s + 0.5 * a * s * s, 0.0
    if a > 0 and v + a * dt > v_max:
        s = max((v_max - v) / a, 0.0)
        return p + v * s + 0.5 * a * s * s + v_max * (dt - s), v_max
    return p + v * dt + 0.5 * a * dt * dt, min(max(v + a * dt, 0.0), v_max)


def run(x: float, u: float, commands: list[tuple[float, float]], dt: float, n: int) -> np.ndarray:
    """Positions every `dt` of a participant following `(duration, accel)` commands."""
    out = [x]
    p, v = x, u
    queue = list(commands)
    dur, acc = queue.pop(0) if queue else (math.inf, 0.0)
    for _ in range(n):
        left = dt
        while left > 1e-15:
            h = min(left, dur)
            p, v = step(p, v, acc, h, ENV_V_MAX)
            left -= h
            dur -= h
            if dur <= 1e-15:
                dur, acc = queue.pop(0) if queue else (math.inf, 0.0)
        out.append(p)
    return np.array(out)


# Lower bound of a seen participant ---------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 100.0), st.floats(0.0, ENV_V_MAX), st.integers(0, 2**32 - 1))
def test_no_sampled_behaviour_goes_below_the_reachable_lower_bound(x, u, seed) -> None:
    rng = np.random.default_rng(seed)
    dt, n = 0.05, 120
    tau = np.arange(n + 1) * dt
    bound = other_lower(np.float64(x), np.float64(u), tau, ENV_A_MIN)
    for _ in range(25):
        k = int(rng.integers(1, 8))
        commands = list(
            zip(
                rng.uniform(0.05, 2.0, k).tolist(),
                rng.uniform(ENV_A_MIN, ENV_A_MAX, k).tolist(),
                strict=True,
            )
        )
        # Extreme commands too: full braking and full acceleration phases.
        commands = [(d, ENV_A_MIN if rng.random() < 0.3 else a) for d, a in commands]
        pos = run(x, u, commands, dt, n)
        assert np.all(pos >= bound - 1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 100.0), st.floats(0.0, ENV_V_MAX))
def test_the_lower_bound_is_attained_by_braking_to_standstill(x, u) -> None:
    dt, n = 0.05, 120
    tau = np.arange(n + 1) * dt
    pos = run(x, u, [(math.inf, ENV_A_MIN)], dt, n)
    bound = other_lower(np.float64(x), np.float64(u), tau, ENV_A_MIN)
    np.testing.assert_allclose(pos, bound, atol=1e-9)
    assert bound[-1] == pytest.approx(x + u * u / (-2 * ENV_A_MIN))


# The ego fallback ------------------------------------------------------------------------


def test_the_fastest_always_safe_speed_behind_a_15_m_sight_distance() -> None:
    """`0.2 v + v²/10 = 15` at v* ≈ 11.29 m/s: hold one cycle, brake at -5, stop 15 m on."""
    v_star = (-0.2 + math.sqrt(0.04 + 4 * 0.1 * 15.0)) / (2 * 0.1)
    assert v_star == pytest.approx(11.29, abs=5e-3)
    stop = ego_stop_position(*arr(0.0, v_star, 0.0), T_P, EGO_V_MAX, EGO_A_MIN)
    assert float(stop[0]) == pytest.approx(15.0, abs=1e-9)


@settings(max_examples=80, deadline=None)
@given(
    st.floats(-50.0, 50.0),
    st.floats(0.0, EGO_V_MAX),
    st.floats(EGO_A_MIN, EGO_A_MAX),
    st.sampled_from([0.0, 0.1, T_P, 1.0]),
)
def test_ego_stop_position_equals_a_stepped_fallback(p, v, a, t_hold) -> None:
    got = float(ego_stop_position(*arr(p, v, a), t_hold, EGO_V_MAX, EGO_A_MIN)[0])
    q, w = step(p, v, a, t_hold, EGO_V_MAX)
    q, w = step(q, w, EGO_A_MIN, w / -EGO_A_MIN + 1.0, EGO_V_MAX)
    assert got == pytest.approx(q, abs=1e-9)
    trace = ref.fallback_trace(p, v, a, t_hold, EGO_V_MAX, EGO_A_MIN)
    assert got == pytest.approx(trace[-1].c[0], abs=1e-9)


def test_hidden_check_needs_the_stop_behind_the_bound_by_the_gap() -> None:
    p, v, a = arr(0.0, 10.0, 0.0)
    stop = float(ego_stop_position(p, v, a, T_P, EGO_V_MAX, EGO_A_MIN)[0])
    assert stop == pytest.approx(2.0 + 10.0)
    for gap in (0.0, 2.5):
        h = np.array([stop + gap + 2 * MARGIN])
        assert fallback_clear_of_hidden(p, v, a, T_P, h, EGO_V_MAX, EGO_A_MIN, gap)[0]
        h = np.array([stop + gap])
        assert not fallback_clear_of_hidden(p, v, a, T_P, h, EGO_V_MAX, EGO_A_MIN, gap)[0]


# Whole trace versus the stop instant -------------------------------------------------------


def test_whole_trace_check_catches_a_mid_trace_contact_the_stop_instant_misses() -> None:
    """Ego at 14 m/s brakes at -5 now; a slower lead 3.5 m ahead at 9 m/s brakes at -2.

    Both stop in order (ego at 19.6 m, lead at 23.75 m), but the ego passes through the lead
    around t = 1.7 s. (With the paper's limits the others brake harder than the ego, the gap
    is concave while both move and its minimum sits at a phase end, so such a contact needs
    a lead that brakes more gently than the ego.)
    """
    p, v, a, x, u = arr(0.0, 14.0, 0.0, 3.5, 9.0)
    a_env = -2.0
    ego_stop = float(ego_stop_position(p, v, a, 0.0, EGO_V_MAX, EGO_A_MIN)[0])
    lead_stop = 3.5 + 81.0 / 4.0
    assert ego_stop == pytest.approx(19.6)
    assert ego_stop < lead_stop - 1.0  # the stop-instant check passes
    t = np.linspace(0.0, 5.0, 50001)
    ego = np.where(t < 2.8, 14.0 * t - 2.5 * t * t, 19.6)
    lead = np.where(t < 4.5, 3.5 + 9.0 * t - t * t, lead_stop)
    assert (lead - ego).min() < -0.5  # but the traces cross
    assert not fallback_clear_of_seen(p, v, a, 0.0, x, u, EGO_V_MAX, EGO_A_MIN, a_env, 0.0)[0]
    gmin = min_gap_profiles(
        (p, v, ego_fallback_phases(v, a, 0.0, EGO_V_MAX, EGO_A_MIN)),
        (x, u, other_brake_phases(u, a_env)),
    )
    assert float(gmin[0]) == pytest.approx((lead - ego).min(), abs=1e-6)


profile_cases = st.tuples(
    st.floats(0.0, EGO_V_MAX),
    st.floats(EGO_A_MIN, EGO_A_MAX),
    st.sampled_from([0.0, T_P]),
    st.floats(-5.0, 40.0),
    st.floats(0.0, ENV_V_MAX),
    st.sampled_from([ENV_A_MIN, -5.0, -2.0]),
)


@settings(max_examples=120, deadline=None)
@given(profile_cases)
def test_min_gap_profiles_is_never_above_the_densely_sampled_minimum(case) -> None:
    v, a, t_hold, x, u, a_env = case
    ve, ae, xe, ue = arr(v, a, x, u)
    pe = np.zeros(1)
    exact = float(
        min_gap_profiles(
            (pe, ve, ego_fallback_phases(ve, ae, t_hold, EGO_V_MAX, EGO_A_MIN)),
            (xe, ue, other_brake_phases(ue, a_env)),
        )[0]
    )
    dt, n = 0.002, 7000
    ego = run_ego(v, a, t_hold, dt, n)
    lead = run(x, u, [(math.inf, a_env)], dt, n)
    sampled = (lead - ego).min()
    assert exact <= sampled + 1e-9
    # Between samples the gap cannot dip by more than (relative speed) · dt.
    assert exact >= sampled - (ENV_V_MAX + EGO_V_MAX) * dt
    # And the scalar reference, written independently, agrees to rounding.
    lead_trace = ref.brake_trace(0.0, x, u, a_env)
    ego_trace = ref.fallback_trace(0.0, v, a, t_hold, EGO_V_MAX, EGO_A_MIN)
    assert exact == pytest.approx(ref.min_gap(lead_trace, ego_trace, 0.0, math.inf), abs=1e-9)


def run_ego(v: float, a: float, t_hold: float, dt: float, n: int) -> np.ndarray:
    out, p, w, t = [0.0], 0.0, v, 0.0
    for _ in range(n):
        if t + dt <= t_hold + 1e-15:
            p, w = step(p, w, a, dt, EGO_V_MAX)
        elif t >= t_hold - 1e-15:
            p, w = step(p, w, EGO_A_MIN, dt, EGO_V_MAX)
        else:
            p, w = step(p, w, a, t_hold - t, EGO_V_MAX)
            p, w = step(p, w, EGO_A_MIN, t + dt - t_hold, EGO_V_MAX)
        t += dt
        out.append(p)
    return np.array(out)


@settings(max_examples=150, deadline=None)
@given(profile_cases, st.floats(0.0, 3.0))
def test_fallback_clear_of_seen_agrees_with_the_exact_reference(case, gap) -> None:
    """Both the paper's regime (others brake harder: closed-form breakpoints) and others."""
    v, a, t_hold, x, u, a_env = case
    lead = ref.brake_trace(0.0, x, u, a_env)
    ego = ref.fallback_trace(0.0, v, a, t_hold, EGO_V_MAX, EGO_A_MIN)
    exact = ref.min_gap(lead, ego, 0.0, math.inf)
    assume(abs(exact - gap - MARGIN) > 1e-9)
    got = fallback_clear_of_seen(
        *arr(0.0, v, a), t_hold, *arr(x, u), EGO_V_MAX, EGO_A_MIN, a_env, gap
    )
    assert bool(got[0]) == (exact >= gap + MARGIN)


@pytest.mark.parametrize(
    "v",
    [0.0, EGO_V_MAX, EGO_V_MAX + 1e-9, EGO_V_MAX + 1.0],
    ids=["rest", "top", "a-rounding-past-top", "past-top"],
)
@pytest.mark.parametrize("a", [1e-310, -1e-310, 2.2e-309])
def test_tiny_acceleration_raises_no_floating_point_warning(v: float, a: float) -> None:
    """Also at or past the speed limit (a root state may be), where the hold has no room."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = ego_stop_position(*arr(0.0, v, a), T_P, EGO_V_MAX, EGO_A_MIN)
    v_held = min(v, EGO_V_MAX)  # the hold covers between v_held and v per second
    brake = v_held**2 / (-2 * EGO_A_MIN)
    assert v_held * T_P + brake - 1e-6 <= got[0] <= v * T_P + brake + 1e-6
