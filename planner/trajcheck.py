"""Exact checks for piecewise-constant-jerk trajectories (the smoothed plans).

`tree.py` checks quartic `Segments`; a smoothed plan is a different shape — constant jerk
between knots, so `a` is piecewise linear, `v` piecewise quadratic and `p` piecewise cubic —
and gets the same conditions here, evaluated exactly:

- feasibility: `v ∈ [0, v_max]` (knots and, inside a piece, the vertex where `a` vanishes) and
  `a ∈ [a_min, a_max]` (linear between knots, so the knots suffice);
- hope: no contact with the seen participants' constant-velocity predictions, continuously
  (the extrema of `p(t) - x - u t` are where `v = u`: roots of a quadratic per piece), which is
  stronger than the tree's sampled check;
- prepare: at every planning instant of the tree's levels, the fallback (hold `a` for one
  cycle, brake at `a_min`) stays clear of the hoped-for world — seen participants braking from
  their predicted states, hidden ones at `h = max(h0, g)` with `g` the running max of
  `fov_end(p)` over those instants, tracked ones braking since now and raised to `g` — with the
  closed forms of `planner.reach`;
- first-level safety: the first level's part followed by braking now stays clear of every
  evolution from the current observation (the same sound `dt_out`-grid rule during the part as
  the tree, the braking trace exactly).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from planner.checks import World, planning_instants
from planner.config import Limits, PlannerConfig
from planner.crossing import hope_conflict
from planner.crossing_checks import first_level_safe, hidden_along, prepare_safe
from planner.reach import (
    fallback_clear_of_hidden,
    fallback_clear_of_seen,
)
from planner.visibility import Visibility

SNAP = 1e-9  # times this close to a knot are evaluated at the knot itself [s]


@dataclass(frozen=True, slots=True)
class JerkProfile:
    """Constant jerk `j[k]` on `[t[k], t[k+1]]`; knot states `p, v, a` (relative time `t`)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @classmethod
    def simulate(cls, t: np.ndarray, p0: float, v0: float, a0: float, j: np.ndarray) -> JerkProfile:
        """Integrate the jerks exactly from `(p0, v0, a0)` (one knot after the other)."""
        t = np.asarray(t, dtype=float)
        j = np.asarray(j, dtype=float)
        h = np.diff(t)
        n = h.size
        p = np.empty(n + 1)
        v = np.empty(n + 1)
        a = np.empty(n + 1)
        p[0], v[0], a[0] = p0, v0, a0
        pk, vk, ak = float(p0), float(v0), float(a0)
        for k, (hk, jk) in enumerate(zip(h.tolist(), j.tolist(), strict=True)):
            pk, vk, ak = (
                pk + hk * (vk + hk * (0.5 * ak + hk * jk / 6.0)),
                vk + hk * (ak + 0.5 * hk * jk),
                ak + hk * jk,
            )
            p[k + 1], v[k + 1], a[k + 1] = pk, vk, ak
        return cls(t, p, v, a, j)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def state_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(p, v, a)` at relative `times`, exact; times at a knot give the knot's state."""
        times = np.asarray(times, dtype=float)
        k = np.clip(np.searchsorted(self.t, times + SNAP, side="right") - 1, 0, self.t.size - 1)
        s = times - self.t[k]
        s = np.where(np.abs(s) <= SNAP, 0.0, s)
        jj = np.append(self.j, 0.0)[k]
        pk, vk, ak = self.p[k], self.v[k], self.a[k]
        p = pk + s * (vk + s * (0.5 * ak + s * jj / 6.0))
        v = vk + s * (ak + 0.5 * s * jj)
        a = ak + s * jj
        return p, v, a

    def jerk_integral(self) -> float:
        """`∫ j² dt` of the profile itself (no jumps: `a` is continuous)."""
        return float(np.sum(self.j**2 * np.diff(self.t)))


# Individual checks ------------------------------------------------------------------------------


def feasible(prof: JerkProfile, lim: Limits, tol: float = 1e-9) -> bool:
    """`v ∈ [0, v_max]` and `a ∈ [a_min, a_max]` over the whole profile (same `tol` as the tree)."""
    lo_v, hi_v = -tol, lim.v_max + tol
    if np.any(prof.a < lim.a_min - tol) or np.any(prof.a > lim.a_max + tol):
        return False
    if np.any(prof.v < lo_v) or np.any(prof.v > hi_v):
        return False
    a0, j = prof.a[:-1], prof.j
    h = np.diff(prof.t)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(j != 0.0, -a0 / j, -1.0)
    inside = (s > 0.0) & (s < h)
    if not inside.any():
        return True
    v_star = prof.v[:-1][inside] - 0.5 * a0[inside] ** 2 / j[inside]
    return bool(np.all((v_star >= lo_v) & (v_star <= hi_v)))


def _piece_roots(
    c0: np.ndarray, c1: np.ndarray, c2: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The roots of `c0 + c1 s + c2 s²` inside `(0, h)`; `-1` where there is none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(c2) > 1e-14
        disc = c1 * c1 - 4.0 * c2 * c0
        sq = np.sqrt(np.maximum(disc, 0.0))
        lin = np.where(c1 != 0.0, -c0 / c1, -1.0)
        r1 = np.where(quad, np.where(disc >= 0, (-c1 - sq) / (2.0 * c2), -1.0), lin)
        r2 = np.where(quad & (disc >= 0), (-c1 + sq) / (2.0 * c2), -1.0)
    r1 = np.where(np.isfinite(r1) & (r1 > 0) & (r1 < h), r1, -1.0)
    r2 = np.where(np.isfinite(r2) & (r2 > 0) & (r2 < h), r2, -1.0)
    return r1, r2


def hope_clear(prof: JerkProfile, x: float, u: float, gap: float) -> bool:
    """`p(t) ≤ x + u t - gap` for all `t` of the profile, exactly (the prediction of `x, u`)."""
    need = x - gap
    if np.any(prof.p > need + u * prof.t):
        return False
    h = np.diff(prof.t)
    pk, vk, ak, jk = prof.p[:-1], prof.v[:-1], prof.a[:-1], prof.j
    # d/ds (p(s) - u (t_k + s)) = (v_k - u) + a_k s + j_k s² / 2
    for r in _piece_roots(vk - u, ak, 0.5 * jk, h):
        ok = r > 0
        if not ok.any():
            continue
        s = r[ok]
        p = pk[ok] + s * (vk[ok] + s * (0.5 * ak[ok] + s * jk[ok] / 6.0))
        if np.any(p > need + u * (prof.t[:-1][ok] + s)):
            return False
    return True


def prepare_instants(cfg: PlannerConfig) -> np.ndarray:
    """Relative times of the tree's prepare checks: every planning instant of every level
    (read-only; computed once per layout of levels)."""
    return _instants(cfg.level_starts, cfg.level_durations, cfg.t_p)


@functools.lru_cache(maxsize=64)
def _instants(starts: tuple[float, ...], durations: tuple[float, ...], t_p: float) -> np.ndarray:
    out = [
        start + planning_instants(start, dur, t_p)
        for start, dur in zip(starts, durations, strict=True)
    ]
    times = np.unique(np.round(np.concatenate(out), 12))
    times.setflags(write=False)
    return times


def view_bounds(p_inst: np.ndarray, vis: Visibility) -> np.ndarray:
    """The running max of `fov_end(p)` over the planning instants: how far the ego will have
    seen by each (nothing, in the hoped-for world)."""
    return np.maximum.accumulate(np.asarray(vis.fov_end(p_inst), dtype=float))


def prepare_failure(prof: JerkProfile, world: World, cfg: PlannerConfig, vis: Visibility) -> str:
    """`""` if prepare holds at every planning instant, else what failed and when."""
    lim, env = cfg.ego_limits, cfg.env_limits
    ti = prepare_instants(cfg)
    p, v, a = prof.state_at(ti)
    g = view_bounds(p, vis)
    ok = fallback_clear_of_hidden(
        p, v, a, cfg.t_p, np.maximum(g, world.h0), lim.v_max, lim.a_min, cfg.min_gap
    )
    if not ok.all():
        return f"prepare (hidden) fails at t = {ti[np.argmin(ok)]:.2f} s"
    x_tr, v_tr = world.tracked_at(ti, env.a_min)
    lows = [
        (x + u * ti, np.full_like(ti, u), "seen")
        for x, u in zip(world.x.tolist(), world.u.tolist(), strict=True)
    ]
    lows += [(np.maximum(x, g), u, "tracked") for x, u in zip(x_tr, v_tr, strict=True)]
    for x, u, kind in lows:
        ok = fallback_clear_of_seen(
            p, v, a, cfg.t_p, x, u, lim.v_max, lim.a_min, env.a_min, cfg.min_gap
        )
        if not ok.all():
            return f"prepare ({kind}) fails at t = {ti[np.argmin(ok)]:.2f} s"
    return ""


def first_level_failure(prof: JerkProfile, world: World, cfg: PlannerConfig) -> str:
    """`""` if the first level's part + braking now is clear of every evolution from now (the
    tree's own check, `planner.checks.first_level_clear`)."""
    T = cfg.level_durations[0]
    p, v, a = prof.state_at(np.array([T]))
    ok = first_level_safe(T, lambda tl: prof.state_at(tl)[0][None, :], (p, v, a), world, cfg)
    return "" if bool(ok[0]) else "first level fails"


def crossing_hope_failure(prof: JerkProfile, world: World) -> str:
    """`""` if the profile shares no zone with a seen crossing vehicle at constant speed."""
    for cw in world.crossings:
        hit = hope_conflict(
            lambda tl: prof.state_at(tl)[0][None, :], 0.0, prof.duration, cw, world.ego_length
        )
        if hit.size and bool(hit[0]):
            return "hope (crossing) fails"
    return ""


def crossing_prepare_failure(
    prof: JerkProfile, world: World, cfg: PlannerConfig, vis: Visibility
) -> str:
    """`""` if at every planning instant some fallback is safe against the hoped-for world,
    crossings included (the tree's own `prepare_safe`, the edges advanced along the profile)."""
    ti = prepare_instants(cfg)
    p, v, a = (x[None, :] for x in prof.state_at(ti))
    g = view_bounds(p[0], vis)[None, :]
    hc = hidden_along(p, ti, 0.0, np.array([[cw.h0 for cw in world.crossings]]), world, cfg.t_p)
    ok = prepare_safe(p, v, a, ti, g, hc, world, cfg)[0]
    if not ok.all():
        return f"prepare (crossing) fails at t = {ti[np.argmin(ok)]:.2f} s"
    return ""


def verify(
    prof: JerkProfile,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    *,
    prepare: bool,
    first_level: bool,
) -> str:
    """Run the checks a planner variant applies; `""` if all pass, else the first failure."""
    if not math.isclose(prof.duration, cfg.horizon, abs_tol=1e-9):
        return "profile does not cover the horizon"
    if not (np.all(np.isfinite(prof.p)) and np.all(np.isfinite(prof.j))):
        return "non-finite trajectory"
    if not feasible(prof, cfg.ego_limits):
        return "feasibility fails"
    for x, u in zip(world.x.tolist(), world.u.tolist(), strict=True):
        if not hope_clear(prof, x, u, cfg.min_gap):
            return "hope fails"
    why = crossing_hope_failure(prof, world)
    if first_level and not why:
        why = first_level_failure(prof, world, cfg)
    if prepare and not why:
        if world.crossings:
            return crossing_prepare_failure(prof, world, cfg, vis)
        return prepare_failure(prof, world, cfg, vis)
    return why
