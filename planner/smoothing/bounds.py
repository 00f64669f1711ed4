"""The smoothing QP's row bounds, from the tree's reachability (PLANNER.md §7).

All bounds are deviations from the reference (`planner.smoothing.model`). They are the true
limits, `QP_MARGIN` inside, with two exceptions: where the branch's jerk leaves
`[j_min, j_max]` (an acceleration jump) that piece's jerk bound is *widened* to the
reference's jerk — not clipped — and the vertex row of the first piece is widened to the
ego state that fixes it. Where the margin alone would exclude the reference (it meets a true
bound: cruising at `v_max`, braking at `a_min`), the bound is the reference's own value.

Prepare. At each planning instant the fallback's rest position is `S = q + w² / (2 |a_min|)`
with `q = p + v t_p + a t_p²/2` (where the ego is after holding its acceleration for one
cycle) and `w = v + a t_p` (its speed then). For each constraint family — hidden participants
at `max(h0, g)` with `g` the running max of `fov_end` over the instants, as in the check; each
seen participant at its predicted state; each tracked one braking since now, raised to `g` as
in the check (the exact closed-form gap, with the rest position as the moving part) — the
exact checks leave a slack `s` at the reference. A bound at `g` moves with the ego: where the
instant itself attains the max, `fov_end` is linearised with slope `σ` at the reference (a
lower bound where it is convex); where an earlier instant does (a view that shrinks), it is
held at the reference's `g`. The matrix is fixed, so the slack is split between rows with
constant coefficients: `δq ≤ (1-α) s` (both `δq` and `δq - δp` where `0 < σ < 1`) and
`δw ≤ r` with `c r + r²/(2|a_min|) = α s`, `c = w/|a_min|`. Where the bound moves with the ego
at `σ = 1` the position cancels, and one row `δw ≤ r` with a floor on `δa` carries it (no
second, nearly parallel row). Because `S` is exactly quadratic in `w`, a point meeting these
rows meets `δS ≤ s`, the fallback check itself, with three exceptions, where the rows are a
heuristic and the re-verification (`planner.smoothing.verify`) decides: where the fallback
stops within the cycle (`w < 0`); where `fov_end` is not convex at the reference; and where
`g` is held while the point lags behind the reference at the instant that attains it.

Hope and the first level. The hope predictions bound `p` at every knot; first-level safety
bounds `p` and `v` at the end of the first level (braking now) and `p` during it; rows
`v_k + (h/2) a_k ∈ [0, v_max]` keep the speed within its limits between knots.
"""

from __future__ import annotations

import math

import numpy as np

from planner.checks import World
from planner.reach import (
    MARGIN,
    ego_fallback_phases,
    ego_stop_position,
    min_gap_profiles,
    other_brake_phases,
    other_lower,
)
from planner.smoothing.model import QPModel
from planner.trajcheck import JerkProfile, view_bounds
from planner.visibility import Visibility

QP_MARGIN = 1e-6  # extra room the QP keeps from every bound it can (m, m/s, m/s²)
C_FLOOR = 0.5  # [s] lower bound on `c` when splitting a slack (lets a resting ego start)
DA_FLOOR = 2.0  # [m/s²] most the acceleration may drop below the reference at a bound instant


def _room(s: np.ndarray) -> np.ndarray:
    """A slack `s` of the reference less `QP_MARGIN`, but not below zero where the reference
    meets the bound itself (`0 ≤ s < QP_MARGIN`): there the bound is the reference's own value,
    so that the reference stays a feasible point."""
    return np.where(s >= 0.0, np.maximum(s - QP_MARGIN, 0.0), s - QP_MARGIN)


def _split(
    s: np.ndarray, c: np.ndarray, t_p: float, a_brake: float
) -> tuple[np.ndarray, np.ndarray]:
    """Budgets `(b, r)` for the `δq` and `δw` rows from a slack `s` (see the module doc)."""
    s = _room(s)
    ce = np.maximum(c, C_FLOOR)
    alpha = ce / (ce + t_p)
    # A negative slack (the reference fails the check) asks the QP to gain it back, linearly.
    r = np.where(
        s >= 0,
        a_brake * (np.sqrt(c * c + 2.0 * alpha * np.maximum(s, 0.0) / a_brake) - c),
        alpha * s / ce,
    )
    return (1.0 - alpha) * s, r


def _family(
    s: np.ndarray, sig: np.ndarray, c: np.ndarray, t_p: float, a_brake: float
) -> tuple[np.ndarray, ...]:
    """The rows' budgets `(b1, b3, r, da_lo)` of one constraint family with slack `s` at the
    reference, whose bound moves with the ego's position at slope `sig` per instant (see the
    module doc): `δq ≤ b1`; `δq - δp ≤ b3` where `0 < σ < 1` (with the first, `δq - σ δp`
    is bounded); `δw ≤ r`; and where `σ = 1` a floor `δa ≥ da_lo` (else `-inf`)."""
    b, r = _split(s, c, t_p, a_brake)
    inf = np.full_like(b, np.inf)
    b1 = np.where(sig < 1.0, b, inf)
    b3 = np.where((sig > 0.0) & (sig < 1.0), b, inf)
    # Where the bound moves with the ego (σ = 1) the position cancels:
    # δ(S - h) = (t_p + c) δw - (t_p²/2) δa + δw²/(2|a_min|). One row on δw and a floor on
    # δa (spending at most a quarter of the slack) bound it; no second, nearly parallel row.
    s_pos = _room(s)
    da_floor = np.clip(0.25 * s_pos / (0.5 * t_p * t_p), 0.0, DA_FLOOR)
    rest = s_pos - 0.5 * t_p * t_p * da_floor
    ct = t_p + c
    r_move = np.where(
        rest >= 0,
        a_brake * (np.sqrt(ct * ct + 2.0 * np.maximum(rest, 0.0) / a_brake) - ct),
        rest / ct,
    )
    moving = sig >= 1.0
    return b1, b3, np.where(moving, r_move, r), np.where(moving, -da_floor, -np.inf)


class QPBounds:
    """The row bounds of one model, for the checks its planner variant applies."""

    def __init__(self, model: QPModel, *, prepare: bool, first_level: bool) -> None:
        self.cfg = model.cfg
        self.m, self.n, self.sl = model.m, model.n, model.sl
        self.t, self.h, self.k1, self.inst = model.t, model.h, model.k1, model.inst
        self.prepare = prepare
        self.first_level = first_level
        # Rows whose bound is the true one less exactly QP_MARGIN: widened to the reference's
        # own value where it meets the true bound.
        self._margin_hi = np.zeros(self.m, dtype=bool)
        self._margin_lo = np.zeros(self.m, dtype=bool)
        for kind in ("v", "a", "vm", "p"):
            self._margin_hi[self.sl[kind]] = True
        for kind in ("v", "a", "vm"):
            self._margin_lo[self.sl[kind]] = True
        self._margin_lo[self.sl["vm"].start] = False
        self._margin_hi[self.sl["vm"].start] = False  # the first piece's: widened to the ego
        if first_level:  # the first level's end: its own budget
            for kind in ("v", "p"):
                self._margin_hi[self.sl[kind].start + self.k1 - 1] = False

    def __call__(
        self, ref: JerkProfile, world: World, vis: Visibility
    ) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds `(lo, hi)`, as deviations from the reference.

        The bounds keep `QP_MARGIN` from the true ones, except where the margin alone would
        exclude the reference (it meets the true bound, e.g. cruising at `v_max` or braking at
        `a_min`): there the bound is the reference's own value, so that the reference stays a
        feasible point (a served speed a rounding error below zero is served as zero,
        `Trajectory.from_samples`). The limit rows are widened
        here; the budgets of the first level's end and of prepare,
        where the margin enters non-linearly, in `_room`.
        """
        lo, hi = self._margined_bounds(ref, world, vis)
        # Rows whose bound is the true one less exactly QP_MARGIN (limits of v, a, the vertex
        # rows and the hope positions); the first level's end and the prepare budgets keep
        # the reference feasible through `_room`.
        meets = QP_MARGIN + 1e-12  # the reference meets the true bound (up to rounding)
        hi = np.where(self._margin_hi & (hi >= -meets), np.maximum(hi, 0.0), hi)
        lo = np.where(self._margin_lo & (lo <= meets), np.minimum(lo, 0.0), lo)
        return lo, hi

    def _margined_bounds(
        self, ref: JerkProfile, world: World, vis: Visibility
    ) -> tuple[np.ndarray, np.ndarray]:
        """The row bounds, `QP_MARGIN` inside the true ones (the budgets through `_room`)."""
        cfg, lim, env = self.cfg, self.cfg.ego_limits, self.cfg.env_limits
        tp, gap, brake = cfg.t_p, cfg.min_gap, -lim.a_min
        lo = np.full(self.m, -np.inf)
        hi = np.full(self.m, np.inf)
        lo[self.sl["dyn"]] = hi[self.sl["dyn"]] = 0.0
        lo[self.sl["init"]] = hi[self.sl["init"]] = 0.0
        p, v, a, j = ref.p[1:], ref.v[1:], ref.a[1:], ref.j
        eps = QP_MARGIN
        v_hi = np.full(self.n, lim.v_max - eps)
        p_hi = np.full(self.n, np.inf)
        tk = self.t[1:]
        for x, uu in zip(world.x.tolist(), world.u.tolist(), strict=True):
            p_hi = np.minimum(p_hi, x + uu * tk - gap - MARGIN - eps)
        for cw in world.crossings:  # hope: where the reference waits before a zone, it stays
            for t_a, t_b in zip(*(w.tolist() for w in cw.windows()), strict=True):
                inside = (tk >= t_a) & (tk <= t_b) & (p <= cw.z_in - MARGIN)
                p_hi = np.where(inside, np.minimum(p_hi, cw.z_in - MARGIN - eps), p_hi)
        k1 = self.k1
        if self.first_level:
            T0 = self.t[k1]
            xs, us = world.braking_from_now()
            for x, uu in zip(xs.tolist(), us.tolist(), strict=True):
                during = tk <= T0 + 1e-9
                low = other_lower(
                    np.asarray(x), np.asarray(uu), np.maximum(tk - cfg.dt_out, 0.0), env.a_min
                )
                p_hi = np.where(during, np.minimum(p_hi, low - gap - MARGIN - eps), p_hi)
            pe, ve = ref.p[k1], ref.v[k1]
            rest = pe + ve * ve / (2 * brake)
            slack = world.h0 - gap - MARGIN - rest
            for cw in world.crossings:  # where braking then rests before a zone, it stays so
                if rest <= cw.stop_line(gap):
                    slack = min(slack, cw.stop_line(gap) - rest)
            for x, uu in zip(xs.tolist(), us.tolist(), strict=True):
                s_ = min(T0, uu / -env.a_min)
                x_t = x + uu * s_ + 0.5 * env.a_min * s_ * s_
                u_t = max(uu + env.a_min * T0, 0.0)
                ego_ph = ego_fallback_phases(
                    np.asarray(ve), np.asarray(ref.a[k1]), 0.0, lim.v_max, lim.a_min
                )
                gmin = min_gap_profiles(
                    (np.asarray(pe), np.asarray(ve), ego_ph),
                    (
                        np.asarray(x_t),
                        np.asarray(u_t),
                        other_brake_phases(np.asarray(u_t), env.a_min),
                    ),
                )
                slack = min(slack, float(gmin) - gap - MARGIN)
            c0 = max(ve, 0.0) / brake
            ce = max(c0, C_FLOOR)
            alpha = ce / (ce + tp)
            s0 = float(_room(np.asarray(slack)))
            r0 = (
                brake * (math.sqrt(c0 * c0 + 2.0 * alpha * s0 / brake) - c0)
                if s0 >= 0
                else alpha * s0 / ce
            )
            p_hi[k1 - 1] = min(p_hi[k1 - 1], pe + (1.0 - alpha) * s0)
            v_hi[k1 - 1] = min(v_hi[k1 - 1], ve + r0)
        hi[self.sl["v"]] = v_hi - v
        lo[self.sl["v"]] = eps - v
        hi[self.sl["a"]] = lim.a_max - eps - a
        lo[self.sl["a"]] = lim.a_min + eps - a
        # The jerk bound is widened to the reference's jerk where that exceeds it (an
        # acceleration jump of the branch spread over one piece), not clipped.
        hi[self.sl["j"]] = np.maximum(cfg.j_max - j, 0.0)
        lo[self.sl["j"]] = np.minimum(cfg.j_min - j, 0.0)
        hi[self.sl["p"]] = p_hi - p
        # Inside a piece, v has its vertex where a changes sign, and then it lies within
        # v_k + (h/2) a_k of the knot: bounding that keeps v in [0, v_max] between knots.
        # The first piece's row is fixed by the ego state: widened to it.
        vm = ref.v[:-1] + 0.5 * self.h * ref.a[:-1]
        u_vm, l_vm = lim.v_max - eps - vm, eps - vm
        u_vm[0], l_vm[0] = max(u_vm[0], 0.0), min(l_vm[0], 0.0)
        hi[self.sl["vm"]], lo[self.sl["vm"]] = u_vm, l_vm
        if self.prepare:
            b1, b3, r, w, da_lo = self._prepare_budgets(ref, world, vis)
            hi[self.sl["q"]] = b1
            hi[self.sl["q_rel"]] = b3
            hi[self.sl["w"]] = r
            lo[self.sl["w"]] = np.minimum(-(2.0 * np.maximum(w, 0.0) + r), r)
            rows_a = np.arange(self.sl["a"].start, self.sl["a"].stop)[self.inst - 1]
            lo[rows_a] = np.maximum(lo[rows_a], da_lo)
        return lo, hi

    def _prepare_budgets(
        self, ref: JerkProfile, world: World, vis: Visibility
    ) -> tuple[np.ndarray, ...]:
        """Per planning instant: bounds of the `δq`, `δq - δp`, `δw` rows, the reference's
        `w`, and a floor for `δa` (see the module doc)."""
        cfg, lim, env = self.cfg, self.cfg.ego_limits, self.cfg.env_limits
        tp, gap, brake = cfg.t_p, cfg.min_gap, -lim.a_min
        k = self.inst
        p, v, a = ref.p[k], ref.v[k], ref.a[k]
        w = v + a * tp
        c = np.maximum(w, 0.0) / brake
        stop = ego_stop_position(p, v, a, tp, lim.v_max, lim.a_min)
        fov = np.asarray(vis.fov_end(p), dtype=float)
        d = 1e-3
        sigma = np.clip((fov - np.asarray(vis.fov_end(p - d), dtype=float)) / d, 0.0, 1.0)
        # The check's bound is the running max `g` of fov_end over the instants. Where an
        # earlier instant attains it (a view that shrinks) it is held at the reference's value,
        # σ = 0: a point that lags behind the reference there is refused by the verification.
        g = view_bounds(p, vis)
        earlier = g > fov
        fov = np.where(earlier, g, fov)
        sigma = np.where(earlier, 0.0, sigma)
        s_h0 = world.h0 - gap - MARGIN - stop
        s_fov = fov - gap - MARGIN - stop
        use_fov = s_fov > s_h0
        b1, b3, r, da_lo = _family(
            np.where(use_fov, s_fov, s_h0), np.where(use_fov, sigma, 0.0), c, tp, brake
        )
        ti = self.t[k]
        # Seen participants at their predicted states (fixed: σ = 0); tracked ones braking
        # since now, raised to `g` as in the check — where raised, they move with `g` like the
        # hidden bound (σ where the instant attains its own max, held where an earlier does).
        lows = [
            (x + uu * ti, np.full_like(ti, uu), np.zeros_like(ti))
            for x, uu in zip(world.x.tolist(), world.u.tolist(), strict=True)
        ]
        x_tr, v_tr = world.tracked_at(ti, env.a_min)
        lows += [
            (np.maximum(x, g), u, np.where(g > x, sigma, 0.0))
            for x, u in zip(x_tr, v_tr, strict=True)
        ]
        ego_ph = ego_fallback_phases(v, a, tp, lim.v_max, lim.a_min)
        families = [
            (min_gap_profiles((p, v, ego_ph), (X, U, other_brake_phases(U, env.a_min))), sig)
            for X, U, sig in lows
        ]
        # Crossings: at an instant where the reference's stop rests before a zone, the stop
        # keeps resting there — a fixed bound at `z_in`, as the hidden one at `h0` (clearing
        # instead is left to the re-verification).
        for cw in world.crossings:
            before = stop <= cw.stop_line(gap)
            families.append((np.where(before, cw.z_in - stop, np.inf), np.zeros_like(ti)))
        for gmin, sig in families:
            f1, f3, fr, fda = _family(np.minimum(gmin, 1e9) - gap - MARGIN, sig, c, tp, brake)
            b1, b3, r = np.minimum(b1, f1), np.minimum(b3, f3), np.minimum(r, fr)
            da_lo = np.maximum(da_lo, fda)
        return b1, b3, r, w, da_lo
