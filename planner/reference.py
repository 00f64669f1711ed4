"""A slow, scalar reference of the hope/prepare tree, to test the vectorised tree against.

Everything here is plain Python over one candidate at a time, written from the definitions in
the planner's specification rather than from the fast code:

- quartic coefficients: the 2×2 boundary system `v(t_f) = v_f`, `a(t_f) = 0` solved by
  Cramer's rule;
- every trajectory (a segment, a fallback, another participant's reachable lower bound or its
  hoped-for constant-velocity motion) is a list of polynomial pieces in time; a gap between
  two of them is minimised exactly on each common piece, at the ends and at the real roots of
  its derivative (found by recursive bisection between the roots of the next derivative);
- feasibility takes the exact extrema of `v` and `a` the same way;
- the cost is integrated numerically (five-point Gauss–Legendre per smooth piece, exact for
  the degree-6 integrand up to rounding) and jumps in acceleration cost `Δa² / dt_out`;
- hope is checked exactly (not sampled) against constant-velocity predictions;
- prepare is checked at every planning instant inside the segment, from the state there, with
  the hidden bound `h = max(h0, g)`, `g` the running max of `fov_end(p)` over the branch's
  instants, and tracked participants braking from their state now but never below `g`;
- first-level safety checks the whole trace (first segment, then braking) exactly, against
  seen and tracked participants braking from their state now and hidden ones standing;
- pruning keeps the cheapest valid candidate per bin of end velocity over the range reached.

Decisions whose deciding number lies within `AMBIGUITY` of its threshold, cost near-ties
inside a pruning bin and end velocities on a bin edge are recorded in
`ReferenceResult.ambiguities`: there the two implementations may legitimately disagree by
rounding. The only part shared with the fast path is the target sampler (`sample_targets`,
a definition rather than a computation) and the data containers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from planner.checks import World
from planner.config import PlannerConfig
from planner.reach import MARGIN
from planner.segments import sample_targets
from planner.tree import Checks, LevelStats
from planner.visibility import Visibility

# Limit tolerance of the feasibility check [m/s, m/s²] (the specification's, shared).
FEAS_TOL = 1e-9
# A decision this close to its threshold is reported as ambiguous (rounding may flip it).
AMBIGUITY = 1e-10
# Relative cost difference below which two distinct candidates count as a tie.
COST_TIE = 1e-9
# Below this width [m/s] the velocity range of a level is a single bin (the rule's).
BIN_WIDTH_MIN = 1e-12
# A phase shorter than this [s] is no phase: a brake from (numerically) zero speed holds still.
MOVING_T = 1e-12

# Five-point Gauss–Legendre rule on [-1, 1]: exact for polynomials of degree ≤ 9.
_GL_X = (
    0.0,
    -math.sqrt(5.0 - 2.0 * math.sqrt(10.0 / 7.0)) / 3.0,
    math.sqrt(5.0 - 2.0 * math.sqrt(10.0 / 7.0)) / 3.0,
    -math.sqrt(5.0 + 2.0 * math.sqrt(10.0 / 7.0)) / 3.0,
    math.sqrt(5.0 + 2.0 * math.sqrt(10.0 / 7.0)) / 3.0,
)
_GL_W = (
    128.0 / 225.0,
    (322.0 + 13.0 * math.sqrt(70.0)) / 900.0,
    (322.0 + 13.0 * math.sqrt(70.0)) / 900.0,
    (322.0 - 13.0 * math.sqrt(70.0)) / 900.0,
    (322.0 - 13.0 * math.sqrt(70.0)) / 900.0,
)


# Scalar polynomials: coefficient lists, lowest order first ------------------------------------


def poly_eval(c: list[float], s: float) -> float:
    out = 0.0
    for coef in reversed(c):
        out = out * s + coef
    return out


def poly_deriv(c: list[float]) -> list[float]:
    return [k * c[k] for k in range(1, len(c))]


def _trim(c: list[float]) -> list[float]:
    c = list(c)
    while len(c) > 1 and c[-1] == 0.0:
        c.pop()
    return c


def poly_roots(c: list[float], lo: float, hi: float) -> list[float]:
    """Real roots of `c` in `[lo, hi]` (finite interval), by bisection on monotone pieces."""
    c = _trim(c)
    if len(c) <= 1:
        return []
    if len(c) == 2:
        r = -c[0] / c[1]
        return [r] if lo <= r <= hi else []
    knots = [lo, *poly_roots(poly_deriv(c), lo, hi), hi]
    roots: list[float] = []
    for a, b in itertools.pairwise(knots):
        fa, fb = poly_eval(c, a), poly_eval(c, b)
        if fa == 0.0:
            roots.append(a)
            continue
        if fb == 0.0 or (fa < 0.0) == (fb < 0.0):
            continue
        for _ in range(200):
            mid = 0.5 * (a + b)
            if mid in (a, b):
                break
            fm = poly_eval(c, mid)
            if (fm < 0.0) == (fa < 0.0):
                a, fa = mid, fm
            else:
                b = mid
        roots.append(0.5 * (a + b))
    if poly_eval(c, hi) == 0.0:
        roots.append(hi)
    return roots


def poly_min(c: list[float], lo: float, hi: float) -> float:
    """Exact minimum of a polynomial over `[lo, hi]`: ends and interior stationary points."""
    points = [lo, hi, *poly_roots(poly_deriv(c), lo, hi)]
    return min(poly_eval(c, s) for s in points)


def poly_max(c: list[float], lo: float, hi: float) -> float:
    return -poly_min([-x for x in c], lo, hi)


def poly_shift(c: list[float], d: float) -> list[float]:
    """Coefficients of `s ↦ c(s + d)` (Taylor expansion at `d`)."""
    out = []
    for k in range(len(c)):
        out.append(sum(c[j] * math.comb(j, k) * d ** (j - k) for j in range(k, len(c))))
    return out


def integrate(f: Callable[[float], float], lo: float, hi: float) -> float:
    """`∫ f` over `[lo, hi]` by the five-point Gauss–Legendre rule."""
    if hi <= lo:
        return 0.0
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return half * sum(w * f(mid + half * x) for x, w in zip(_GL_X, _GL_W, strict=True))


# Traces: piecewise polynomial positions over time ---------------------------------------------


@dataclass(frozen=True, slots=True)
class Piece:
    """Position `x(t) = Σ c_k (t - t0)^k` for `t ∈ [t0, t1]` (`t1` may be inf)."""

    t0: float
    t1: float
    c: tuple[float, ...]


def brake_trace(t0: float, p: float, v: float, a_brake: float) -> list[Piece]:
    """Brake at `a_brake < 0` from `(p, v)` at `t0` to standstill, then rest forever."""
    v = max(v, 0.0)
    t_stop = v / -a_brake
    p_stop = p + v * t_stop + 0.5 * a_brake * t_stop * t_stop
    return [Piece(t0, t0 + t_stop, (p, v, 0.5 * a_brake)), Piece(t0 + t_stop, math.inf, (p_stop,))]


def fallback_trace(
    p: float, v: float, a: float, t_hold: float, v_max: float, a_min: float
) -> list[Piece]:
    """Hold `a` for `t_hold` (velocity held in `[0, v_max]`), then brake at `a_min` to rest."""
    v = min(max(v, 0.0), v_max)
    if a < 0.0:
        t_a = min(t_hold, v / -a)
    elif a > 0.0:
        t_a = min(t_hold, max((v_max - v) / a, 0.0))
    else:
        t_a = t_hold
    p1 = p + v * t_a + 0.5 * a * t_a * t_a
    v1 = min(max(v + a * t_a, 0.0), v_max)
    p2 = p1 + v1 * (t_hold - t_a)
    return [
        Piece(0.0, t_a, (p, v, 0.5 * a)),
        Piece(t_a, t_hold, (p1, v1)),
        *brake_trace(t_hold, p2, v1, a_min),
    ]


def trace_at(trace: list[Piece], t: float) -> float:
    for piece in trace:
        if piece.t0 <= t <= piece.t1:
            return poly_eval(list(piece.c), t - piece.t0)
    raise ValueError(f"time {t} outside the trace")


def _piece_at(trace: list[Piece], t: float) -> Piece:
    for piece in trace:
        if piece.t0 <= t <= piece.t1 and piece.t1 > piece.t0:
            return piece
    raise ValueError(f"time {t} outside the trace")


def poly_min_from(c: list[float], lo: float) -> float:
    """Exact minimum over `[lo, inf)` (`-inf` when the polynomial falls without bound)."""
    c = _trim(poly_shift(c, lo))
    if len(c) == 1:
        return c[0]
    if c[-1] < 0.0:
        return -math.inf
    # Cauchy's bound: every real root of the derivative lies below it.
    d = _trim(poly_deriv(c))
    bound = 1.0 + max((abs(x / d[-1]) for x in d[:-1]), default=0.0)
    return poly_min(c, 0.0, bound)


def min_gap(lead: list[Piece], ego: list[Piece], t_lo: float, t_hi: float) -> float:
    """Exact `min over t ∈ [t_lo, t_hi]` of `lead(t) - ego(t)` (`t_hi` may be inf)."""
    knots = {t_lo}
    for piece in (*lead, *ego):
        for t in (piece.t0, piece.t1):
            if t_lo < t < t_hi:
                knots.add(t)
    bounds = [*sorted(knots), t_hi]
    best = trace_at(lead, t_lo) - trace_at(ego, t_lo)
    for lo, hi in itertools.pairwise(bounds):
        if hi <= lo:
            continue
        probe = lo + 1.0 if math.isinf(hi) else 0.5 * (lo + hi)
        pl, pe = _piece_at(lead, probe), _piece_at(ego, probe)
        cl = poly_shift(list(pl.c), lo - pl.t0)
        ce = poly_shift(list(pe.c), lo - pe.t0)
        n = max(len(cl), len(ce))
        diff = [(cl[k] if k < len(cl) else 0.0) - (ce[k] if k < len(ce) else 0.0) for k in range(n)]
        best = min(
            best, poly_min_from(diff, 0.0) if math.isinf(hi) else poly_min(diff, 0.0, hi - lo)
        )
    return best


# Segments -------------------------------------------------------------------------------------


def quartic_c3_c4(v0: float, a0: float, v_f: float, t_f: float) -> tuple[float, float]:
    """Solve `[[3 t², 4 t³], [6 t, 12 t²]] (c3, c4) = (v_f - v0 - a0 t, -a0)` at `t = t_f`."""
    m11, m12 = 3.0 * t_f**2, 4.0 * t_f**3
    m21, m22 = 6.0 * t_f, 12.0 * t_f**2
    r1, r2 = v_f - v0 - a0 * t_f, -a0
    det = m11 * m22 - m12 * m21
    return (r1 * m22 - m12 * r2) / det, (m11 * r2 - m21 * r1) / det


@dataclass(frozen=True, slots=True)
class RefSegment:
    """`p0 + v0 t + a0 t²/2 + c3 t³ + c4 t⁴` for `t ≤ tau1`, then constant velocity to `T`."""

    kind: str  # "quartic" or "brake"
    p0: float
    v0: float
    a0: float
    c3: float
    c4: float
    tau1: float
    T: float
    v_f: float = math.nan
    t_f: float = math.nan

    @property
    def pos_poly(self) -> list[float]:
        return [self.p0, self.v0, 0.5 * self.a0, self.c3, self.c4]

    @property
    def vel_poly(self) -> list[float]:
        return poly_deriv(self.pos_poly)

    @property
    def acc_poly(self) -> list[float]:
        return poly_deriv(self.vel_poly)

    def state(self, t: float) -> tuple[float, float, float]:
        """`(p, v, a)` at local time `t`; `a` is the left limit (the phase ending at `t`)."""
        s = min(t, self.tau1)
        p = poly_eval(self.pos_poly, s)
        v = poly_eval(self.vel_poly, s)
        a = poly_eval(self.acc_poly, s) if t <= self.tau1 else 0.0
        return p + v * (t - s), v, a

    def end(self) -> tuple[float, float, float]:
        """The state handed to the next level. A phase ending within `MOVING_T` of `T` counts
        as lasting to `T`: its acceleration is handed on (and so is the jump out of it)."""
        p, v, a = self.state(self.T)
        if self.tau1 >= self.T - MOVING_T:
            a = poly_eval(self.acc_poly, self.tau1)
        return p, v, a

    def trace(self, t0: float = 0.0) -> list[Piece]:
        p1, v1, _ = self.state(self.tau1)
        return [
            Piece(t0, t0 + self.tau1, tuple(self.pos_poly)),
            Piece(t0 + self.tau1, t0 + self.T, (p1, v1)),
        ]


def quartic_segment(
    p0: float, v0: float, a0: float, v_f: float, t_f: float, T: float
) -> RefSegment:
    c3, c4 = quartic_c3_c4(v0, a0, v_f, t_f)
    return RefSegment("quartic", p0, v0, a0, c3, c4, min(t_f, T), T, v_f, t_f)


def brake_segment(p0: float, v0: float, a_min: float, T: float) -> RefSegment:
    return RefSegment("brake", p0, v0, a_min, 0.0, 0.0, min(v0 / -a_min, T), T)


# Checks and cost ------------------------------------------------------------------------------


class Recorder:
    """Compares numbers with thresholds and notes the ones that are too close to call.

    `bands` widens the band of chosen decisions (by their `what`) beyond `AMBIGUITY`: where
    a faster implementation decides conservatively within a known margin of the threshold.
    """

    def __init__(self, bands: Mapping[str, float] | None = None) -> None:
        self.ambiguities: list[str] = []
        self.bands = dict(bands or {})

    def at_least(self, value: float, bound: float, what: str) -> bool:
        band = max(AMBIGUITY, self.bands.get(what, 0.0))
        if -AMBIGUITY < value - bound < band:
            self.ambiguities.append(f"{what}: {value!r} vs {bound!r}")
        return value >= bound


def feasible(seg: RefSegment, cfg: PlannerConfig, rec: Recorder) -> bool:
    lim = cfg.ego_limits
    lo, hi = 0.0, seg.tau1
    v_lo, v_hi = poly_min(seg.vel_poly, lo, hi), poly_max(seg.vel_poly, lo, hi)
    a_lo, a_hi = poly_min(seg.acc_poly, lo, hi), poly_max(seg.acc_poly, lo, hi)
    # After tau1 the velocity is held (a = 0): inside the limits already checked.
    checks = [
        rec.at_least(v_lo, -FEAS_TOL, "v ≥ 0"),
        rec.at_least(lim.v_max + FEAS_TOL, v_hi, "v ≤ v_max"),
        rec.at_least(a_lo, lim.a_min - FEAS_TOL, "a ≥ a_min"),
        rec.at_least(lim.a_max + FEAS_TOL, a_hi, "a ≤ a_max"),
    ]
    return all(checks)


def segment_cost(seg: RefSegment, a_prev: float, cfg: PlannerConfig) -> float:
    """`∫ j² + λ (v - v_des)² dt` by quadrature, plus `Δa² / dt_out` per acceleration jump."""
    jerk = poly_deriv(seg.acc_poly)
    vel = seg.vel_poly
    v_hold = poly_eval(vel, seg.tau1)
    j2 = integrate(lambda t: poly_eval(jerk, t) ** 2, 0.0, seg.tau1)
    e2 = integrate(lambda t: (poly_eval(vel, t) - cfg.v_des) ** 2, 0.0, seg.tau1)
    e2 += integrate(lambda t: (v_hold - cfg.v_des) ** 2, seg.tau1, seg.T)
    # The acceleration actually applied just after the start, and the jump to zero at tau1.
    moving = seg.tau1 > MOVING_T
    a_start = seg.a0 if moving else 0.0
    jumps = (a_start - a_prev) ** 2
    if moving and seg.tau1 < seg.T - MOVING_T:
        jumps += poly_eval(seg.acc_poly, seg.tau1) ** 2
    return j2 + cfg.lambda_v * e2 + jumps / cfg.dt_out


def hope(seg: RefSegment, start: float, world: World, cfg: PlannerConfig, rec: Recorder) -> bool:
    """Exact: no contact with any seen participant moving at constant velocity."""
    ok = True
    for x, u in zip(world.x.tolist(), world.u.tolist(), strict=True):
        lead = [Piece(0.0, math.inf, (x + u * start, u))]
        gap = min_gap(lead, seg.trace(), 0.0, seg.T)
        ok = rec.at_least(gap, cfg.min_gap, "hope gap") and ok
    return ok


def instants(start: float, T: float, t_p: float) -> list[float]:
    """Local times of the planning instants `k t_p` in `(start, start + T]`, and the end.

    An instant within rounding of the end is the end (a state read just past the end of a cut
    quartic would have lost its acceleration)."""
    out = []
    k = 1
    while k * t_p <= start + T + 1e-9:
        if k * t_p > start + 1e-9:
            out.append(k * t_p - start)
        k += 1
    if not out or out[-1] < T - 1e-9:
        out.append(T)
    out[-1] = T
    return out


def stop_position(p: float, v: float, a: float, t_hold: float, cfg: PlannerConfig) -> float:
    lim = cfg.ego_limits
    return fallback_trace(p, v, a, t_hold, lim.v_max, lim.a_min)[-1].c[0]


def prepare(
    seg: RefSegment,
    start: float,
    g_parent: float,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    rec: Recorder,
) -> tuple[bool, float]:
    """From every planning instant: hold one cycle, brake; clear of the hoped-for world.

    `g` is the farthest view end along the branch so far: hidden participants stand at
    `max(h0, g)`, tracked ones brake on from their state now, but never lower than `g`.
    Returns the verdict and `g` at the segment's end."""
    lim, env = cfg.ego_limits, cfg.env_limits
    g = g_parent
    ok = True
    for t in instants(start, seg.T, cfg.t_p):
        p, v, a = seg.state(t)
        g = max(g, float(vis.fov_end(p)))
        stop = stop_position(p, v, a, cfg.t_p, cfg)
        ok = rec.at_least(max(g, world.h0) - cfg.min_gap - MARGIN, stop, "prepare hidden") and ok
        ego = fallback_trace(p, v, a, cfg.t_p, lim.v_max, lim.a_min)
        leads = [
            (x + u * (start + t), u)
            for x, u in zip(world.x.tolist(), world.u.tolist(), strict=True)
        ]
        for x, u in zip(world.tracked_x.tolist(), world.tracked_v.tolist(), strict=True):
            x_t = trace_at(brake_trace(0.0, x, u, env.a_min), start + t)
            leads.append((max(x_t, g), max(u + env.a_min * (start + t), 0.0)))
        for x, u in leads:
            gap = min_gap(brake_trace(0.0, x, u, env.a_min), ego, 0.0, math.inf)
            ok = rec.at_least(gap, cfg.min_gap + MARGIN, "prepare seen") and ok
    return ok, g


def first_level(seg: RefSegment, world: World, cfg: PlannerConfig, rec: Recorder) -> bool:
    """The first segment, then braking at once, against every evolution from now (exact):
    seen and tracked participants braking from their state now, hidden ones standing."""
    lim, env = cfg.ego_limits, cfg.env_limits
    p, v, _ = seg.end()
    ego = seg.trace() + brake_trace(seg.T, p, min(v, lim.v_max), lim.a_min)
    stop = ego[-1].c[0]
    ok = rec.at_least(world.h0 - cfg.min_gap - MARGIN, stop, "first-level hidden")
    leads = zip(
        [*world.x.tolist(), *world.tracked_x.tolist()],
        [*world.u.tolist(), *world.tracked_v.tolist()],
        strict=True,
    )
    for x, u in leads:
        gap = min_gap(brake_trace(0.0, x, u, env.a_min), ego, 0.0, math.inf)
        ok = rec.at_least(gap, cfg.min_gap + MARGIN, "first-level seen") and ok
    return ok


# The tree -------------------------------------------------------------------------------------


@dataclass(slots=True)
class Node:
    seg: RefSegment | None
    parent: Node | None
    cost: float
    g: float  # the farthest view end along the branch
    end: tuple[float, float, float]

    def chain(self) -> list[RefSegment]:
        out: list[RefSegment] = []
        node: Node | None = self
        while node is not None and node.seg is not None:
            out.append(node.seg)
            node = node.parent
        return out[::-1]


@dataclass(slots=True)
class RefBranch:
    segments: list[RefSegment]
    starts: list[float]
    cost: float

    @property
    def end_states(self) -> list[tuple[float, float, float]]:
        return [s.end() for s in self.segments]


@dataclass(slots=True)
class ReferenceResult:
    branch: RefBranch | None
    levels: list[LevelStats] = field(default_factory=list)
    ambiguities: list[str] = field(default_factory=list)


def _prune(cands: list[Node], bins: int, rec: Recorder) -> list[Node]:
    """Cheapest candidate per bin of end velocity over `[min, max]` of the candidates'."""
    if not cands:
        return []
    vs = [c.end[1] for c in cands]
    lo, hi = min(vs), max(vs)
    width = (hi - lo) / bins
    if abs(width - BIN_WIDTH_MIN) < AMBIGUITY * 1e-3:
        rec.ambiguities.append(f"bin width {width!r}")
    best: dict[int, Node] = {}
    for c in cands:
        if width <= BIN_WIDTH_MIN:
            b = 0
        else:
            x = (c.end[1] - lo) / width
            near = round(x)
            if 0 < near < bins and abs(x - near) < 1e-9:
                rec.ambiguities.append(f"end velocity {c.end[1]!r} on a bin edge")
            b = min(math.floor(x), bins - 1)
        kept = best.get(b)
        if (
            kept is not None
            and _distinct(kept, c)
            and abs(kept.cost - c.cost) <= COST_TIE * max(1.0, abs(c.cost))
        ):
            rec.ambiguities.append(f"cost tie in bin {b}: {kept.cost!r} vs {c.cost!r}")
        if kept is None or c.cost < kept.cost:
            best[b] = c
    return [best[b] for b in sorted(best)]


def _distinct(a: Node, b: Node) -> bool:
    """Whether two candidates differ in motion (a held speed reached "firmly" and "gently"
    from zero acceleration is one motion under two names)."""
    if a.parent is not b.parent or a.seg is None or b.seg is None:
        return True
    T = a.seg.T
    for t in (0.25 * T, 0.5 * T, 0.75 * T, T):
        sa, sb = a.seg.state(t), b.seg.state(t)
        if any(abs(x - y) > 1e-9 for x, y in zip(sa, sb, strict=True)):
            return True
    return False


def reference_tree(
    p0: float,
    v0: float,
    a0: float,
    world: World,
    cfg: PlannerConfig,
    vis: Visibility,
    checks: Checks,
    bands: Mapping[str, float] | None = None,
) -> ReferenceResult:
    """The tree of `planner.tree.build_tree`, one candidate at a time, in scalar math.

    `bands` (see `Recorder`) marks decisions within a margin above their threshold as
    ambiguous, e.g. `{"hope gap": margin}` for a hope check that is conservative by `margin`.
    """
    lim = cfg.ego_limits
    rec = Recorder(bands)
    parents = [Node(None, None, 0.0, -math.inf, (float(p0), float(v0), float(a0)))]
    stats: list[LevelStats] = []
    chain: Node | None = parents[0]  # the node that braked at every level so far
    for start, T in zip(cfg.level_starts, cfg.level_durations, strict=True):
        proposals: list[tuple[Node, RefSegment]] = []
        for par in parents:
            _, pv, pa = par.end
            v_f, t_f = sample_targets(
                np.array([pv]),
                np.array([pa]),
                cfg.samples,
                cfg.v_des,
                lim.v_max,
                lim.a_min,
                lim.a_max,
                t_min=min(cfg.t_p, T),
                t_max=cfg.horizon,
            )
            for vf, tf in zip(v_f[0].tolist(), t_f[0].tolist(), strict=True):
                proposals.append((par, quartic_segment(*par.end, vf, tf, T)))
        for par in parents:
            proposals.append((par, brake_segment(par.end[0], par.end[1], lim.a_min, T)))
        n_feas = n_hope = 0
        valid: list[Node] = []
        for par, seg in proposals:
            if not feasible(seg, cfg, rec):
                continue
            n_feas += 1
            if not hope(seg, start, world, cfg, rec):
                continue
            n_hope += 1
            g = -math.inf
            if checks.prepare:
                ok, g = prepare(seg, start, par.g, world, cfg, vis, rec)
                if not ok:
                    continue
            if checks.first_level and start == 0.0 and not first_level(seg, world, cfg, rec):
                continue
            cum = par.cost + segment_cost(seg, par.end[2], cfg)
            valid.append(Node(seg, par, cum, g, seg.end()))
        kept = _prune(valid, cfg.bins, rec)
        # The brake chain stays, whatever the pruning (as `planner.tree.keep_chain`).
        nxt = next(
            (n for n in valid if n.parent is chain and n.seg is not None and n.seg.kind == "brake"),
            None,
        )
        if nxt is not None and not any(n is nxt for n in kept):
            kept.append(nxt)
        chain = nxt
        stats.append(LevelStats(len(proposals), n_feas, n_hope, len(valid), len(kept)))
        if not kept:
            return ReferenceResult(None, stats, rec.ambiguities)
        parents = kept
    best = parents[0]
    for node in parents[1:]:
        if _distinct(node, best) and abs(node.cost - best.cost) <= COST_TIE * abs(best.cost):
            rec.ambiguities.append(f"cost tie among leaves: {node.cost!r} vs {best.cost!r}")
        if node.cost < best.cost:
            best = node
    branch = RefBranch(best.chain(), list(cfg.level_starts), best.cost)
    return ReferenceResult(branch, stats, rec.ambiguities)
