"""Reachable bounds and the exact fallback check, in closed form.

Others are ahead of the ego, so only the *lower* bound of their reachable positions matters:
- a seen participant observed at `(x, u)` is lowest when it brakes at `a_min` of the
  environment to standstill (piecewise quadratic in time);
- a hidden participant is lowest standing still at the lower end of the hidden set.

The ego's fallback holds its acceleration for `t_hold` (one planning cycle: the next plan's
first segment; zero for braking *now*), velocity kept in `[0, v_max]`, then brakes at its
`a_min` to standstill. Both are piecewise constant-acceleration profiles, so their gap is a
piecewise quadratic whose minimum over all time is found exactly: at the breakpoints and at
the vertices inside each piece.
"""

from __future__ import annotations

import numpy as np

INF = np.inf

# The planner's own checks keep this much extra room [m], so that they are never weaker than an
# independent re-computation of the same bound in another order of floating-point operations.
MARGIN = 1e-6


def _profile_state(
    p: np.ndarray, v: np.ndarray, phases: list[tuple[np.ndarray, np.ndarray]], tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State at time `tau` of a profile starting at `(p, v)` through `(duration, accel)` phases.

    After the last phase the participant rests. `tau` broadcasts against the state arrays.
    Returns `(p, v, a)` where `a` is the acceleration of the phase that starts at `tau` (the
    right limit), zero at rest.
    """
    start = np.zeros_like(p)
    pos, vel = p + 0.0 * tau, v + 0.0 * tau
    acc = np.zeros_like(pos)
    for dur, a in phases:
        s = np.clip(tau - start, 0.0, dur)
        pos = pos + vel * s + 0.5 * a * s * s
        vel = vel + a * s
        acc = np.where((tau >= start) & (tau < start + dur), a, acc)
        start = start + dur
    return pos, np.maximum(vel, 0.0), acc


def hold_time(v: np.ndarray, a: np.ndarray, t_hold: float, v_max: float) -> np.ndarray:
    """How long the held acceleration `a` lasts before the speed reaches 0 or `v_max` (at most
    `t_hold`); afterwards the speed stays at that bound. Free of floating-point warnings, also
    for tiny accelerations."""
    # A speed already at (or a rounding error past) its bound has no room: it stays there.
    room = np.maximum(np.where(a < 0, v, v_max - v), 0.0)
    rate = np.abs(a)
    # Below this rate the bound lies more than 1e9 s away: never within a hold.
    moving = rate * 1e9 > room
    t = np.divide(room, rate, out=np.full(np.broadcast(room, rate).shape, np.inf), where=moving)
    return np.clip(t, 0.0, t_hold)


def ego_fallback_phases(
    v: np.ndarray, a: np.ndarray, t_hold: float, v_max: float, a_min: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Phases of the ego fallback: hold `a` for `t_hold` (clipped at 0 and `v_max`), brake."""
    t_a = hold_time(v, a, t_hold, v_max)
    v_h = np.clip(v + a * t_a, 0.0, v_max)
    zero = np.zeros_like(v)
    return [
        (t_a, a + zero),
        (t_hold - t_a, zero),
        (v_h / -a_min, zero + a_min),
    ]


def other_brake_phases(u: np.ndarray, a_min_env: float) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(u / -a_min_env, np.zeros_like(u) + a_min_env)]


def ego_stop_position(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, t_hold: float, v_max: float, a_min: float
) -> np.ndarray:
    """Where the ego fallback comes to rest (closed form)."""
    if t_hold == 0.0:
        return p + v * v / (-2.0 * a_min)
    t_a = hold_time(v, a, t_hold, v_max)
    v_h = np.clip(v + a * t_a, 0.0, v_max)
    return p + t_a * (v + 0.5 * a * t_a) + v_h * (t_hold - t_a + v_h / (-2.0 * a_min))


def other_rest(x: np.ndarray, u: np.ndarray, a_min_env: float) -> np.ndarray:
    """Where a participant observed at `(x, u)` comes to rest braking at `a_min_env`."""
    return x + u * u / (-2.0 * a_min_env)


def other_lower(x: np.ndarray, u: np.ndarray, tau: np.ndarray, a_min_env: float) -> np.ndarray:
    """Lowest reachable rear position at `tau` after observing `(x, u)` (brake to rest)."""
    s = np.minimum(tau, u / -a_min_env)
    return x + u * s + 0.5 * a_min_env * s * s


def min_gap_profiles(
    ego: tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]],
    other: tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]],
) -> np.ndarray:
    """Exact `min over τ ≥ 0` of `x_other(τ) - p_ego(τ)` for two phase profiles."""
    pe, ve, ph_e = ego
    po, vo, ph_o = other
    shape = np.broadcast_shapes(pe.shape, po.shape)
    breaks = [np.zeros(shape)]
    for phases in (ph_e, ph_o):
        acc = np.zeros(shape)
        for dur, _ in phases:
            acc = acc + dur
            breaks.append(acc)
    bt = np.sort(np.stack(np.broadcast_arrays(*breaks), axis=-1), axis=-1)
    bt = np.where(np.isfinite(bt), bt, 0.0)
    ex = lambda z: np.asarray(z)[..., None]  # noqa: E731
    ph_e_x = [(ex(d), ex(a)) for d, a in ph_e]
    ph_o_x = [(ex(d), ex(a)) for d, a in ph_o]
    pe_t, ve_t, ae_t = _profile_state(ex(pe), ex(ve), ph_e_x, bt)
    po_t, vo_t, ao_t = _profile_state(ex(po), ex(vo), ph_o_x, bt)
    d0 = po_t - pe_t
    best = d0.min(axis=-1)
    d1 = (vo_t - ve_t)[..., :-1]
    d2 = (ao_t - ae_t)[..., :-1]
    length = np.diff(bt, axis=-1)
    s_star = np.divide(-d1, d2, out=np.full(d2.shape, -1.0), where=d2 > 1e-12)
    inside = (s_star > 0) & (s_star < length)
    s_star = np.where(inside, s_star, 0.0)
    vertex = d0[..., :-1] + d1 * s_star + 0.5 * d2 * s_star * s_star
    vertex = np.where(inside, vertex, INF)
    return np.minimum(best, vertex.min(axis=-1))


def fallback_gap_min(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_hold: float,
    x: np.ndarray,
    u: np.ndarray,
    v_max: float,
    a_min: float,
    a_min_env: float,
) -> np.ndarray:
    """`min over τ ≥ 0` of the gap between a participant braking from `(x, u)` and the ego
    fallback, valid when the environment brakes at least as hard as the ego can
    (`a_min_env ≤ a_min`, the paper's setting).

    Then the gap is concave wherever the other still moves (its deceleration is the larger) and
    non-increasing where it rests and the ego still moves, so its minimum lies at a breakpoint:
    start, end of the hold, standstill of either. Those are evaluated in closed form.
    """
    t_a = hold_time(v, a, t_hold, v_max)
    p_a = p + t_a * (v + 0.5 * a * t_a)
    v_h = np.clip(v + a * t_a, 0.0, v_max)
    p_h = p_a + v_h * (t_hold - t_a)
    t_b = v_h / -a_min
    p_s = p_h + 0.5 * v_h * t_b
    t_s = t_hold + t_b
    t_o = u / -a_min_env

    def low(tau: np.ndarray) -> np.ndarray:
        s = np.minimum(tau, t_o)
        return x + s * (u + 0.5 * a_min_env * s)

    d = np.minimum(x - p, low(t_a) - p_a)
    d = np.minimum(d, low(np.asarray(t_hold)) - p_h)
    d = np.minimum(d, low(t_s) - p_s)
    # Ego position when the other comes to rest.
    s1 = np.minimum(t_o, t_a)
    s2 = np.clip(t_o - t_hold, 0.0, t_b)
    pe_o = np.where(
        t_o <= t_a,
        p + s1 * (v + 0.5 * a * s1),
        np.where(t_o <= t_hold, p_a + v_h * (t_o - t_a), p_h + s2 * (v_h + 0.5 * a_min * s2)),
    )
    x_s = x + 0.5 * u * t_o
    return np.minimum(d, x_s - pe_o)


def fallback_clear_of_seen(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_hold: float,
    x: np.ndarray,
    u: np.ndarray,
    v_max: float,
    a_min: float,
    a_min_env: float,
    gap: float,
) -> np.ndarray:
    """Ego fallback from `(p, v, a)` stays behind a participant braking from `(x, u)`.

    Arrays broadcast; the whole trace is checked, not only the stop instant. Cases the ego's
    standstill settles at once (resting behind the other's present position: clear; beyond its
    standstill position: not clear) skip the full computation.
    """
    need = gap + MARGIN
    p_stop = ego_stop_position(p, v, a, t_hold, v_max, a_min)
    shape = np.broadcast_shapes(p_stop.shape, np.shape(x), np.shape(u))
    p_stop, x_b, u_b = (np.broadcast_to(z, shape) for z in (p_stop, x, u))
    clear = p_stop <= x_b - need
    open_ = ~clear & (p_stop <= other_rest(x_b, u_b, a_min_env) - need)
    if not open_.any():
        return clear
    pb, vb, ab = (np.broadcast_to(z, shape)[open_] for z in (p, v, a))
    if a_min_env <= a_min and np.all(ab >= a_min_env):
        gmin = fallback_gap_min(pb, vb, ab, t_hold, x_b[open_], u_b[open_], v_max, a_min, a_min_env)
    else:
        ego = (pb, vb, ego_fallback_phases(vb, ab, t_hold, v_max, a_min))
        gmin = min_gap_profiles(
            ego, (x_b[open_], u_b[open_], other_brake_phases(u_b[open_], a_min_env))
        )
    clear = np.array(clear, dtype=bool, ndmin=1)
    clear[np.atleast_1d(open_)] = gmin >= need
    return clear.reshape(shape)


def fallback_clear_of_hidden(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_hold: float,
    h: np.ndarray,
    v_max: float,
    a_min: float,
    gap: float,
) -> np.ndarray:
    """Ego fallback comes to rest at least `gap` behind the hidden lower bound `h`."""
    return ego_stop_position(p, v, a, t_hold, v_max, a_min) <= h - gap - MARGIN
