"""Which fallback motion is safe, with crossings on the path (PLANNER.md §8).

From a state the ego has `1 + K` fallbacks (`planner.crossing.Motion`): stop, or clear
through the `k`-th crossing (in the order of their zones). A fallback is safe when it passes
the ego-lane checks — behind every lane participant braking from its state at the motion's
start (`bases`) and resting behind the lane's hidden bound `H` — and is safe for every crossing
(`crossings_clear`). The tree's prepare and first-level checks, the smoothed
plan's re-verification and the plan served when no branch survives all ask this module.

The lane check of the stop fallback is the exact closed form of `planner.reach` (whole trace).
That of a clearing fallback is exact too. From where it begins to brake it is the stop's check
from that state. Before, the gap to a participant braking from the motion's start changes at
the rate `u_low - v`, which falls while the participant brakes at least as hard as the ego
(the ego holds `a ≥ env a_min` or accelerates) and is at most 0 once the participant rests: the
gap is least at the start or where braking begins, both checked. Only a hold braking harder than
participants do (`a < env a_min`) may dip in between; that hold is checked exactly
(`planner.reach`, the held part alone: after it that profile stands and the gap only grows).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from planner.config import PlannerConfig
from planner.crossing import CrossingWorld, Motion
from planner.reach import (
    MARGIN,
    ego_fallback_phases,
    fallback_clear_of_hidden,
    fallback_clear_of_seen,
    min_gap_profiles,
    other_brake_phases,
    other_lower,
)

Bases = Sequence[tuple[np.ndarray, np.ndarray]]


def fallback_motion(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_hold: float,
    way: int,
    crossings: Sequence[CrossingWorld],
    ego_length: float,
    cfg: PlannerConfig,
) -> Motion:
    """Fallback `way`: 0 the stop, k clearing through the k-th crossing (nearest zone first)."""
    lim = cfg.ego_limits
    x = targets(crossings, ego_length)[way]
    return Motion(p, v, a, t_hold, x, lim.v_max, lim.a_min, lim.a_max, cfg.t_p)


def targets(crossings: Sequence[CrossingWorld], ego_length: float) -> list[float]:
    """Where each fallback's front must have reached before it brakes: nowhere (the stop), then
    the rear past each zone (one clearing fallback per crossing, in the order given)."""
    return [-np.inf, *(cw.exit(ego_length) for cw in crossings)]


def lane_clear(motion: Motion, bases: Bases, H: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """The ego-lane checks of one fallback (see the module doc)."""
    lim, env = cfg.ego_limits, cfg.env_limits
    if not np.isfinite(motion.x_clear):
        m = motion
        ok = fallback_clear_of_hidden(m.p, m.v, m.a, m.t_hold, H, lim.v_max, lim.a_min, cfg.min_gap)
        for x, u in bases:
            ok = ok & fallback_clear_of_seen(
                m.p, m.v, m.a, m.t_hold, x, u, lim.v_max, lim.a_min, env.a_min, cfg.min_gap
            )
        return ok
    t_b, p_b, v_b = motion.brake_start()
    zero = np.zeros_like(p_b)
    ok = fallback_clear_of_hidden(p_b, v_b, zero, 0.0, H, lim.v_max, lim.a_min, cfg.min_gap)
    for x, u in bases:
        ok = ok & _clear_before_braking(motion, x, u, cfg)
        x_b = other_lower(x, u, t_b, env.a_min)
        u_b = np.maximum(u + env.a_min * t_b, 0.0)
        ok = ok & fallback_clear_of_seen(
            p_b, v_b, zero, 0.0, x_b, u_b, lim.v_max, lim.a_min, env.a_min, cfg.min_gap
        )
    return ok


def _clear_before_braking(
    m: Motion, x: np.ndarray, u: np.ndarray, cfg: PlannerConfig
) -> np.ndarray:
    """Until a clearing fallback brakes, it keeps `min_gap` behind a participant braking from
    `(x, u)` (see the module doc): at its start, and over a hold that brakes harder than the
    participant, exactly."""
    lim, env = cfg.ego_limits, cfg.env_limits
    need = cfg.min_gap + MARGIN
    shape = np.broadcast_shapes(*(np.shape(z) for z in (m.p, m.v, m.a, x, u)))
    p, v, a, xb, ub = (np.broadcast_to(z, shape) for z in (m.p, m.v, m.a, x, u))
    ok = np.array(xb - p >= need, dtype=bool, ndmin=1)
    soft = ok & np.atleast_1d(a < env.a_min)
    if m.t_hold > 0.0 and soft.any():
        ps, vs, as_, xs, us = (np.atleast_1d(z)[soft] for z in (p, v, a, xb, ub))
        held = ego_fallback_phases(vs, as_, m.t_hold, lim.v_max, lim.a_min)[:2]
        ok[soft] = (
            min_gap_profiles((ps, vs, held), (xs, us, other_brake_phases(us, env.a_min))) >= need
        )
    return ok.reshape(shape)


def crossings_clear(
    motion: Motion,
    arrivals: Sequence[np.ndarray],
    crossings: Sequence[CrossingWorld],
    ego_length: float,
    gap: float,
    offset: float = 0.0,
    before: Callable[[float], np.ndarray] | None = None,
) -> np.ndarray:
    """Whether `motion` is safe for every crossing: it rests `gap` before the zone, or its rear
    has left the zone by the earliest arrival there. Arrivals are relative to a time `offset`
    before the motion starts (the first level's segment); an arrival inside that segment takes
    the ego's position there from `before(t)`."""
    ok = np.ones(np.shape(motion.p), dtype=bool)
    rest = motion.rest()
    for cw, arr in zip(crossings, arrivals, strict=True):
        # Only where the motion does not rest before the zone: is it out by the arrival?
        ask = ok & (rest > cw.stop_line(gap))
        if not ask.any():
            continue
        tau = np.asarray(arr, dtype=float) - offset
        if before is not None and np.ndim(tau) == 0 and tau < 0.0:
            pos = before(float(arr))
        else:
            at = np.where(np.isfinite(tau), np.maximum(tau, 0.0), 1e9)
            pos = motion.position_at(at)
        ok = ok & (~ask | (pos >= cw.exit(ego_length)))
    return ok


def safe_fallbacks(
    p: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    t_hold: float,
    bases: Bases,
    H: np.ndarray,
    arrivals: Sequence[np.ndarray],
    crossings: Sequence[CrossingWorld],
    ego_length: float,
    cfg: PlannerConfig,
    *,
    stop_lane: np.ndarray | None = None,
    lane_before: np.ndarray | None = None,
    offset: float = 0.0,
    before: Callable[[float], np.ndarray] | None = None,
    stop_only: bool = False,
) -> np.ndarray:
    """Per state, the index of the first safe fallback (0: stop, k: clear through the k-th
    crossing; with `stop_only`, the stop alone is tried), or -1 where none is. `stop_lane`, if
    given, is the stop's lane check computed already (the first level's, over its segment);
    `lane_before` what the motion before the fallbacks must pass of the lane besides (the
    first level's segment, for the clearing fallbacks, whose own check starts where they
    start). Each fallback is tried only on the states none before it made safe."""
    shape = np.broadcast_shapes(*(np.shape(z) for z in (p, v, a, H)))
    flat = lambda z: np.broadcast_to(z, shape).ravel()  # noqa: E731
    P, V, A, Hf = flat(p), flat(v), flat(a), flat(H)
    Bf = [(flat(x), flat(u)) for x, u in bases]
    Af = [arr if np.ndim(arr) == 0 else flat(arr) for arr in arrivals]
    out = np.full(P.size, -1, dtype=np.int64)
    for i in range(1 if stop_only else 1 + len(crossings)):
        idx = np.flatnonzero(out < 0)
        if not idx.size:
            break
        m = fallback_motion(P[idx], V[idx], A[idx], t_hold, i, crossings, ego_length, cfg)
        if i == 0 and stop_lane is not None:
            lane = flat(stop_lane)[idx]
        else:
            lane = lane_clear(m, [(xb[idx], ub[idx]) for xb, ub in Bf], Hf[idx], cfg)
            if lane_before is not None:
                lane = lane & flat(lane_before)[idx]
        sub = [arr if np.ndim(arr) == 0 else arr[idx] for arr in Af]
        near = None if before is None else (lambda t, b=before, k=idx: b(t).ravel()[k])
        ok = lane & crossings_clear(m, sub, crossings, ego_length, cfg.min_gap, offset, near)
        out[idx[ok]] = i
    return out.reshape(shape)
