"""Smoothing of the tree's chosen branch by a quadratic program (PLANNER.md §7).

The branch is piecewise quartic with kinks in jerk (and jumps in acceleration where a brake
action starts or ends). It is refined on a time grid `0 = τ_0 < … < τ_N = horizon` (the
`qp_dt` grid plus the planning instants): states `p, v, a` at the knots, constant jerk `j_k` on
`[τ_k, τ_k+1]`, exact constant-jerk dynamics, the initial state fixed to the ego state.

Reference and variables. The variables are deviations from a *reference*: the branch projected
onto the grid — the constant-jerk profile from the ego state that has the branch's acceleration
at every knot (right limits where a level starts). The reference satisfies the dynamics exactly,
so every dynamics row has right-hand side zero. It meets the bounds below wherever the branch
does, up to the projection's error (an acceleration jump spread over one piece, a stop between
knots that the projection overshoots), so it is often, though not always, a feasible point
of the QP (about two thirds of the paper's states); the polish starts from it only when it
is. Bounds are the true limits with two exceptions: where the branch's jerk
leaves `[j_min, j_max]` (an acceleration jump) that piece's jerk bound is *widened* to the
reference's jerk — not clipped — and the vertex row of the first piece is widened to the ego
state that fixes it.

Cost: `w_j ∫ j² + λ (v - v_des)² dt` (`w_j = qp_w_jerk`; 1 is the tree's cost) exactly
(Gauss–Legendre on each piece) plus a light pull
`qp_w_ref ∫ (δp² + δv² + δa²)` towards the reference.

Bounds derived from the tree's reachability. At each planning instant the fallback's rest
position is `S = q + w² / (2 |a_min|)` with `q = p + v t_p + a t_p²/2` (where the ego is after
holding its acceleration for one cycle) and `w = v + a t_p` (its speed then). For each
constraint family — hidden participants at `max(h0, fov_end(p))` (the better of the two pieces;
`fov_end` linearised with slope `σ` at the reference, a lower bound where it is convex), and
each seen participant at its predicted state (the exact closed-form gap, with the rest position
as the moving part) — the exact checks leave a slack `s` at the reference (the hint of the
issue: the branch's position plus that slack bounds the position). The matrix is fixed, so the
slack is split between rows with constant coefficients: `δq ≤ (1-α) s` (both `δq` and
`δq - δp` where `0 < σ < 1`) and `δw ≤ r` with `c r + r²/(2|a_min|) = α s`, `c = w/|a_min|`.
Where `fov_end` moves with the ego (`σ = 1`) the position cancels, and one row `δw ≤ r` with a
floor on `δa` carries it (no second, nearly parallel row). Because `S` is exactly quadratic in
`w`, a point meeting these rows meets `δS ≤ s`, the fallback check itself (unclipped regime).
The hope predictions bound `p` at every knot; first-level safety bounds `p` and `v` at the end
of the first level (braking now) and `p` during it; rows `v_k + (h/2) a_k ∈ [0, v_max]` keep
the speed within its limits between knots.

Solve. The QP is formulated once with CasADi (symbolic cost and constraints, fixed sparsity);
its Hessian and constraint matrix are extracted as sparse matrices and handed to OSQP once.
Each cycle only `q`, `l`, `u` are updated, and OSQP warm-starts from the previous cycle's
solution shifted by the elapsed time. Two devices make it fast and exact: a *working set* —
rows the reference touches or nearly touches, the fallback speed rows, rows active last cycle;
the others are loose to OSQP (the polish holds them all) — and an *exact polish*: OSQP runs a
few iterations at a loose tolerance (1e-3; 100, then at most 150 more), and an active-set
method in the jerks alone (the dynamics eliminated) starts from its iterate's active set and
solves the QP exactly, with every row, not only the working set's: primal-dual rounds (violated
rows join, wrongly signed ones leave) until a point is feasible, then primal active-set steps
that keep it feasible and lower the cost. `solved` means the polished point meets every bound
to 1e-9 and either satisfies the KKT conditions (the exact optimum) or OSQP itself converged.
The whole solve is limited to `qp_time_limit`; OSQP's statuses map to `SmoothingStatus`.
Bounds keep `QP_MARGIN` inside the true ones except where that alone would exclude the
reference (see `Smoother.bounds`).

Re-verification. The solution's jerks are integrated exactly from the ego state and the result
goes through `planner.trajcheck` (feasibility, hope, and — as the variant requires — first-level
safety and prepare at every planning instant). Only a `solved` status and passing checks serve
the smoothed plan; anything else serves the branch, and the result says why.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import lapack

from planner.config import PlannerConfig
from planner.errors import SmoothingError
from planner.reach import (
    MARGIN,
    ego_fallback_phases,
    ego_stop_position,
    min_gap_profiles,
    other_brake_phases,
    other_lower,
)
from planner.trajcheck import JerkProfile, prepare_instants, verify
from planner.tree import Branch, World
from planner.visibility import Visibility

# Gauss–Legendre nodes and weights on [0, 1] (3 points: exact for the quartic (v - v_des)²).
_GL_X = np.array([0.5 - math.sqrt(15.0) / 10.0, 0.5, 0.5 + math.sqrt(15.0) / 10.0])
_GL_W = np.array([5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0])

QP_MARGIN = 1e-6  # extra room the QP keeps from every bound it can (m, m/s, m/s²)
C_FLOOR = 0.5  # [s] lower bound on `c` when splitting a slack (lets a resting ego start)
# OSQP's stages (tolerance, iteration cap), each followed by the exact polish (Smoother._solve)
OSQP_STAGES = ((1e-3, 100), (1e-3, 150))
DUAL_TOL = 1e-9  # a multiplier of the wrong sign beyond this means the guess was wrong
GUESS_ROUNDS = 5  # primal-dual rounds of the exact polish from OSQP's guess (~60 us each)
PRIMAL_ROUNDS = 40  # primal active-set steps from a feasible point: each adds the rows that
# block it, or releases one; a polish that certifies saves the 150 OSQP iterations and the
# second polish that follow a failed one
PLAIN_PIVOT = 1e3  # the plain Cholesky factor serves if its pivots exceed this × the rank tol.
STEP_TOL = 1e-9  # a row changes along a step if its rate exceeds this × |row| × |step|
NEAR_BOUND = 0.05  # rows whose bound is this close to the reference start in the working set
ACTIVE_TOL = 1e-7  # a row within this of a bound is active (deviation units)
VIOLATION_TOL = 1e-9  # a left-out row beyond its bound by more than this joins the set
DA_FLOOR = 2.0  # [m/s²] most the acceleration may drop below the reference at a bound instant


# The final steps measured side by side (benchmarks.smoothing --exact-steps): OSQP's first
# stage then DAQP (served), DAQP alone from its previous working set, OSQP's own polish.
EXACT_STEPS = ("daqp", "daqp_alone", "osqp_polish", "active_set")
OSQP_GUESS = (1e-3, 25)  # OSQP's stage before DAQP: (tolerance, iteration cap)
GUESS_DUAL = 1e-8  # an OSQP multiplier beyond this puts its row in DAQP's starting set
DAQP_PRIMAL_TOL = 1e-10  # DAQP's own default (1e-6) lets bounds be broken by up to 1e-6
_DAQP_INF = 1e30  # DAQP's infinity
_ACTIVE, _LOWER = 1, 2  # DAQP's sense flags: in the starting working set; at the lower bound
_DAQP_OVERDETERMINED = -6  # DAQP's exit flag for a starting working set it cannot hold


class SmoothingStatus(enum.StrEnum):
    """Outcome of the smoothing QP, in the project's own terms (not OSQP's codes)."""

    SOLVED = "solved"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    NON_CONVEX = "non_convex"
    FAILED = "failed"
    DISABLED = "disabled"  # smoothing is off for this planner
    SKIPPED = "skipped"  # nothing to smooth (no nominal branch)


def _status_map() -> dict[int, SmoothingStatus]:
    import osqp

    s = osqp.SolverStatus
    return {
        int(s.OSQP_SOLVED): SmoothingStatus.SOLVED,
        int(s.OSQP_SOLVED_INACCURATE): SmoothingStatus.INACCURATE,
        int(s.OSQP_PRIMAL_INFEASIBLE): SmoothingStatus.INFEASIBLE,
        int(s.OSQP_PRIMAL_INFEASIBLE_INACCURATE): SmoothingStatus.INFEASIBLE,
        int(s.OSQP_DUAL_INFEASIBLE): SmoothingStatus.UNBOUNDED,
        int(s.OSQP_DUAL_INFEASIBLE_INACCURATE): SmoothingStatus.UNBOUNDED,
        int(s.OSQP_MAX_ITER_REACHED): SmoothingStatus.MAX_ITER,
        int(s.OSQP_TIME_LIMIT_REACHED): SmoothingStatus.TIME_LIMIT,
        int(s.OSQP_NON_CVX): SmoothingStatus.NON_CONVEX,
    }


# DAQP's exit flags (1: optimal) in the project's terms.
_DAQP_STATUS = {
    -1: SmoothingStatus.INFEASIBLE,
    -3: SmoothingStatus.UNBOUNDED,
    -4: SmoothingStatus.MAX_ITER,
    -5: SmoothingStatus.NON_CONVEX,
    -7: SmoothingStatus.TIME_LIMIT,
}


def _daqp_model(H: np.ndarray, A: np.ndarray) -> Any:
    """A DAQP workspace for `min ½ xᵀHx + fᵀx` subject to rows `A` (data set per solve)."""
    import daqp

    model = daqp.Model()
    m = A.shape[0]
    flag, _ = model.setup(
        H,
        np.zeros(H.shape[0]),
        A,
        np.full(m, _DAQP_INF),
        np.full(m, -_DAQP_INF),
        np.zeros(m, dtype=np.int32),
    )
    if flag < 0:
        raise SmoothingError(f"DAQP refused the smoothing QP (exit flag {flag})")
    model.settings = {"primal_tol": DAQP_PRIMAL_TOL}
    return model


@dataclass(frozen=True, slots=True)
class SmoothingResult:
    """What the smoother did: the profile to serve (None: serve the branch) and why."""

    profile: JerkProfile | None
    status: SmoothingStatus
    solve_ms: float
    reason: str
    iterations: int = 0

    @property
    def applied(self) -> bool:
        return self.profile is not None

    def to_dict(self) -> dict[str, Any]:
        """The PLAN document's `smoothing` field."""
        return {
            "applied": self.applied,
            "status": str(self.status),
            "solve_ms": round(self.solve_ms, 4),
            "reason": self.reason,
        }


def not_applied(status: SmoothingStatus, reason: str) -> dict[str, Any]:
    """The PLAN document's `smoothing` field when nothing was smoothed."""
    return SmoothingResult(None, status, 0.0, reason).to_dict()


@dataclass(frozen=True, slots=True)
class _Solution:
    status: SmoothingStatus
    x: np.ndarray | None
    iterations: int
    solve_ms: float
    y: np.ndarray | None = None


def qp_grid(cfg: PlannerConfig) -> np.ndarray:
    """Knot times: the `qp_dt` grid over the horizon plus every planning instant."""
    n = math.ceil(cfg.horizon / cfg.qp_dt - 1e-9)
    uniform = np.minimum(np.arange(n + 1) * cfg.qp_dt, cfg.horizon)
    extra = np.concatenate([prepare_instants(cfg), [cfg.level_durations[0], cfg.horizon]])
    t = np.unique(np.round(np.concatenate([uniform, extra]), 9))
    keep = np.concatenate([[True], np.diff(t) > 1e-6])
    return t[keep]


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


def _psd_solve(S: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A solution of `S x = rhs` on a maximal independent set of rows, for a small symmetric
    positive semi-definite `S`; returns `(x, kept)`.

    LAPACK's plain Cholesky factor serves sets that are plainly independent; otherwise its
    pivoted one (`dpstrf`) finds the rank and an independent set of rows (`kept`, a mask),
    and the leading factor solves for those, and the others (rows that depend on the kept
    ones: active rows implied by other active rows, or contradicting them) get `x = 0`. The
    systems are small: below the size at which OpenBLAS starts threads (which stall for
    milliseconds on a loaded machine).
    """
    k = S.shape[0]
    if k == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    tiny = 1e-11 * max(float(S.diagonal().max()), 1e-300)  # S's diagonal is ≥ 0
    # Most sets are independent, and the plain factor (two LAPACK calls) is then enough: its
    # pivots are the rows' Schur complements in their order. All of them far above `tiny`
    # keep the system well enough conditioned (the pivots bound the diagonally scaled
    # condition, not the smallest eigenvalue: a near-dependent pair can still pass, and is
    # then solved rather than dropped; the polish's checks judge the point either way).
    # Nearer to `tiny`, the pivoted factor decides the rank.
    c, info = lapack.dpotrf(S, lower=0, clean=0)
    if info == 0 and float(c.diagonal().min()) ** 2 > PLAIN_PIVOT * tiny:
        sol, info = lapack.dpotrs(c, rhs, lower=0)
        if info == 0:
            return sol, np.ones(k, dtype=bool)
    kept = np.zeros(k, dtype=bool)
    x = np.zeros(k)
    u, piv, rank, info = lapack.dpstrf(S, tol=tiny, lower=0)
    if info < 0:
        raise np.linalg.LinAlgError(f"dpstrf failed (info {info})")
    if rank == 0:  # every row is zero
        return x, kept
    idx = piv[:rank] - 1
    U = u[:rank, :rank]  # dtrtrs reads the upper triangle only
    z, info1 = lapack.dtrtrs(U, rhs[idx], lower=0, trans=1)
    sol, info2 = lapack.dtrtrs(U, z, lower=0, trans=0)
    if info1 or info2:
        raise np.linalg.LinAlgError("singular factor")
    x[idx] = sol
    kept[idx] = True
    return x, kept


class Smoother:
    """The smoothing QP of one configuration: set up once, updated and re-solved per cycle."""

    def __init__(
        self,
        cfg: PlannerConfig,
        visibility: Visibility,
        *,
        prepare: bool,
        first_level: bool,
        exact_step: str = "daqp",
    ) -> None:
        if exact_step not in EXACT_STEPS:
            raise ValueError(f"exact_step must be one of {EXACT_STEPS}, not {exact_step!r}")
        self.exact_step = exact_step
        self.cfg = cfg
        self.visibility = visibility
        self.prepare = prepare
        self.first_level = first_level
        self.t = qp_grid(cfg)
        self.h = np.diff(self.t)
        self.n = self.h.size
        inst = prepare_instants(cfg)
        self.inst = np.searchsorted(self.t, inst - 1e-9)
        if not np.allclose(self.t[self.inst], inst, atol=1e-6):
            raise SmoothingError("planning instants are not knots of the QP grid")
        self.k1 = int(np.searchsorted(self.t, cfg.level_durations[0] - 1e-9))
        try:
            self._build()
        except Exception as exc:  # any failure to set the model up is the same error to callers
            raise SmoothingError(f"could not set up the smoothing QP: {exc}") from exc
        self._status_of = _status_map()
        self._uniform = bool(np.allclose(self.h, cfg.qp_dt, atol=1e-9))
        self._shift_maps: dict[int, np.ndarray] = {}
        self._last: tuple[float | None, np.ndarray, np.ndarray, np.ndarray] | None = None

    # Model ------------------------------------------------------------------------------------

    def _build(self) -> None:
        import casadi as ca
        import osqp
        import scipy.sparse as sp

        cfg, n, h = self.cfg, self.n, self.h
        tp = cfg.t_p
        nv = 4 * n + 3
        x = ca.SX.sym("x", nv)
        dp, dv, da, dj = (
            x[0 : n + 1],
            x[n + 1 : 2 * n + 2],
            x[2 * n + 2 : 3 * n + 3],
            x[3 * n + 3 :],
        )
        jref = ca.SX.sym("jref", n)
        vres = ca.SX.sym("vres", 3 * n)  # v_ref - v_des at the Gauss nodes of every piece
        trap = np.zeros(n + 1)
        trap[:-1] += h / 2
        trap[1:] += h / 2
        H = ca.DM(h)
        cost = cfg.qp_w_jerk * ca.dot(H, (jref + dj) ** 2)
        for g in range(3):
            s = ca.DM(h * _GL_X[g])
            dvg = dv[:-1] + da[:-1] * s + dj * (s * s / 2)
            cost += cfg.lambda_v * ca.dot(ca.DM(h * _GL_W[g]), (vres[g::3] + dvg) ** 2)
        cost += cfg.qp_w_ref * ca.dot(ca.DM(trap), dp**2 + dv**2 + da**2)
        inst = self.inst.tolist()
        ni = len(inst)
        dq = dp[inst] + tp * dv[inst] + tp**2 / 2 * da[inst]
        blocks: list[tuple[str, Any, range]] = [
            (
                "dyn_p",
                dp[1:] - dp[:-1] - H * dv[:-1] - H**2 / 2 * da[:-1] - H**3 / 6 * dj,
                range(n),
            ),
            ("dyn_v", dv[1:] - dv[:-1] - H * da[:-1] - H**2 / 2 * dj, range(n)),
            ("dyn_a", da[1:] - da[:-1] - H * dj, range(n)),
            ("init_p", dp[0], range(1)),
            ("init_v", dv[0], range(1)),
            ("init_a", da[0], range(1)),
            ("v", dv[1:], range(1, n + 1)),
            ("a", da[1:], range(1, n + 1)),
            ("j", dj, range(n)),
            ("p", dp[1:], range(1, n + 1)),
            # v(s) inside piece k stays within v_k + (h/2) a_k of the knot (see bounds)
            ("vm", dv[:-1] + H / 2 * da[:-1], range(n)),
            ("q", dq, range(ni)),
            ("q_rel", dq - dp[inst], range(ni)),
            ("w", dv[inst] + tp * da[inst], range(ni)),
        ]
        self._tags = [(kind, i) for kind, _, idx in blocks for i in idx]
        g = ca.vertcat(*(expr for _, expr, _ in blocks))
        self.m = int(g.shape[0])
        self.sl = {}
        o = 0
        for kind, _, idx in blocks:
            self.sl[kind] = slice(o, o + len(idx))
            o += len(idx)
        self.sl["dyn"] = slice(0, 3 * n)
        self.sl["init"] = slice(3 * n, 3 * n + 3)

        def csc(expr: Any) -> sp.csc_matrix:
            dm = ca.Function("f", [], [expr])()["o0"]
            colind, row = dm.sparsity().get_ccs()
            return sp.csc_matrix(
                (np.array(dm.nonzeros()), np.array(row), np.array(colind)), shape=dm.shape
            )

        hess, grad = ca.hessian(cost, x)
        P = sp.triu(csc(hess), format="csc")
        A = csc(ca.jacobian(g, x))
        # q = ∂cost/∂x at x = 0 is linear in the parameters: extract its two matrices.
        q0 = ca.substitute(grad, x, ca.DM.zeros(nv))
        self._q_jref = csc(ca.jacobian(q0, jref)).toarray()
        self._q_vres = csc(ca.jacobian(q0, vres)).toarray()
        self.P, self.A, self.nv = sp.csc_matrix(P), A, nv
        # The dynamics eliminated: x = M dj (zero initial deviation), for the exact polish.
        M = np.zeros((nv, n))
        for i in range(n):
            unit = JerkProfile.simulate(self.t, 0.0, 0.0, 0.0, np.eye(n)[i])
            M[:, i] = np.concatenate([unit.p, unit.v, unit.a, unit.j])
        full_p = (self.P + sp.triu(self.P, 1).T).toarray()
        self._M, self._AM = M, np.asarray(A @ M)
        self._Hc = M.T @ full_p @ M  # the cost's Hessian in the jerks
        self._Pc_inv = np.linalg.inv(self._Hc)
        self._AM_Pinv = self._AM @ self._Pc_inv
        self._row_norm = np.abs(self._AM).sum(axis=1)
        self._margin_hi = np.zeros(self.m, dtype=bool)
        self._margin_lo = np.zeros(self.m, dtype=bool)
        for kind in ("v", "a", "vm", "p"):
            self._margin_hi[self.sl[kind]] = True
        for kind in ("v", "a", "vm"):
            self._margin_lo[self.sl[kind]] = True
        self._margin_lo[self.sl["vm"].start] = False
        self._margin_hi[self.sl["vm"].start] = False  # the first piece's: widened to the ego
        if self.first_level:  # the first level's end: its own budget
            for kind in ("v", "p"):
                self._margin_hi[self.sl[kind].start + self.k1 - 1] = False
        self._free_rows = np.ones(self.m, dtype=bool)
        self._free_rows[self.sl["dyn"]] = self._free_rows[self.sl["init"]] = False
        self._solver = osqp.OSQP()
        l0 = np.zeros(self.m)
        u0 = np.zeros(self.m)
        self._solver.setup(
            self.P,
            np.zeros(nv),
            self.A,
            l0,
            u0,
            verbose=False,
            eps_abs=OSQP_STAGES[-1][0],
            eps_rel=OSQP_STAGES[-1][0],
            polishing=False,
            warm_starting=True,
            time_limit=cfg.qp_time_limit,
            max_iter=4000,
        )
        self._deadline = 0.0
        self._daqp = _daqp_model(self._Hc, self._AM[self._free_rows])

    # One cycle --------------------------------------------------------------------------------

    def reference(self, ego: tuple[float, float, float], branch: Branch) -> JerkProfile:
        """The branch projected onto the grid (its knot accelerations, exact dynamics).

        Where the branch comes to rest between knots, the knot accelerations alone overshoot
        the stop (the speed ends below zero and stays there, violating every later speed
        row); there the two pieces before the first negative knot speed are replaced by the
        jerks that reach rest (`v = a = 0`) exactly at that knot, if that keeps every speed
        on the way at or above zero; from rest the reference follows the branch's knot
        accelerations again (standing still while the branch does, pulling away with it)."""
        _, v_b, a_b = branch.sample(self.t, joints="right")
        a_knots = np.concatenate([[ego[2]], a_b[1:]])
        j = np.diff(a_knots) / self.h
        ref = JerkProfile.simulate(self.t, ego[0], ego[1], ego[2], j)
        below = np.flatnonzero(ref.v < 0.0)
        if below.size and below[0] >= 2 and v_b[below[0]] <= 1e-9:
            settled = self._settle(ref, int(below[0]), ego, a_b)
            if settled is not None:
                return settled
        return ref

    def _settle(
        self, ref: JerkProfile, k: int, ego: tuple[float, float, float], a_b: np.ndarray
    ) -> JerkProfile | None:
        """`ref` with the pieces `k-2`, `k-1` brought to rest at knot `k`, and from there the
        branch's knot accelerations `a_b` again (see `reference`)."""
        h1, h2 = self.h[k - 2], self.h[k - 1]
        v0, a0 = ref.v[k - 2], ref.a[k - 2]
        # a_k = a0 + h1 j1 + h2 j2 = 0;  v_k = v0 + (h1 + h2) a0 + (h1²/2 + h1 h2) j1
        #                                        + (h2²/2) j2 = 0
        m = np.array([[h1, h2], [h1 * h1 / 2 + h1 * h2, h2 * h2 / 2]])
        try:
            j1, j2 = np.linalg.solve(m, [-a0, -v0 - (h1 + h2) * a0])
        except np.linalg.LinAlgError:
            return None
        j = ref.j.copy()
        j[k - 2], j[k - 1] = j1, j2
        j[k:] = np.diff(np.concatenate([[0.0], a_b[k + 1 :]])) / self.h[k:]
        out = JerkProfile.simulate(self.t, ego[0], ego[1], ego[2], j)
        _, v_fine, _ = out.state_at(np.linspace(self.t[k - 2], self.t[k], 41))
        if np.min(out.v[k - 2 :]) < -1e-12 or np.min(v_fine) < -1e-9:
            return None
        moving = np.flatnonzero(a_b[k + 1 :] != 0.0)
        rest = slice(k, k + 1 + (int(moving[0]) if moving.size else a_b.size))
        out.v[rest] = 0.0  # exactly at rest while the branch is
        out.a[rest] = 0.0
        return out

    def linear_cost(self, ref: JerkProfile) -> np.ndarray:
        """The cost's linear term `q` (in the deviations from `ref`)."""
        vres = (
            ref.v[:-1, None]
            + ref.a[:-1, None] * (self.h[:, None] * _GL_X)
            + 0.5 * ref.j[:, None] * (self.h[:, None] * _GL_X) ** 2
            - self.cfg.v_des
        )
        return self._q_jref @ ref.j + self._q_vres @ vres.ravel()

    def bounds(
        self, ref: JerkProfile, world: World, vis: Visibility | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds `(lo, hi)`, as deviations from the reference.

        The bounds keep `QP_MARGIN` from the true ones, except where the margin alone would
        exclude the reference (it meets the true bound, e.g. cruising at `v_max` or braking at
        `a_min`): there the bound is the reference's own value, so that the reference stays a
        feasible point for the exact polish to start from (a served speed a rounding error
        below zero is served as zero, `Trajectory.from_samples`). The limit rows are widened
        here; the budgets of the first level's end and of prepare,
        where the margin enters non-linearly, in `_room`.
        """
        lo, hi = self._margined_bounds(ref, world, vis or self.visibility)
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
            slack = world.h0 - gap - MARGIN - (pe + ve * ve / (2 * brake))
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
        s_h0 = world.h0 - gap - MARGIN - stop
        s_fov = fov - gap - MARGIN - stop
        use_fov = s_fov > s_h0
        s_hid = np.where(use_fov, s_fov, s_h0)
        sig = np.where(use_fov, sigma, 0.0)
        b, r = _split(s_hid, c, tp, brake)
        inf = np.full_like(b, np.inf)
        b1 = np.where(sig < 1.0, b, inf)
        b3 = np.where((sig > 0.0) & (sig < 1.0), b, inf)
        # Where the view's end moves with the ego (σ = 1) the position cancels:
        # δ(S - h) = (t_p + c) δw - (t_p²/2) δa + δw²/(2|a_min|). One row on δw and a floor on
        # δa (spending at most a quarter of the slack) bound it; no second, nearly parallel row.
        s_pos = _room(s_hid)
        da_floor = np.clip(0.25 * s_pos / (0.5 * tp * tp), 0.0, DA_FLOOR)
        rest = s_pos - 0.5 * tp * tp * da_floor
        ct = tp + c
        r_move = np.where(
            rest >= 0,
            brake * (np.sqrt(ct * ct + 2.0 * np.maximum(rest, 0.0) / brake) - ct),
            rest / ct,
        )
        moving = sig >= 1.0
        r = np.where(moving, r_move, r)
        da_lo = np.where(moving, -da_floor, -np.inf)
        ti = self.t[k]
        # Seen participants at their predicted states; tracked ones braking since now (not
        # raised to the branch's view: a budget may be smaller than the check allows).
        lows = [
            (x + uu * ti, np.full_like(ti, uu))
            for x, uu in zip(world.x.tolist(), world.u.tolist(), strict=True)
        ]
        lows += list(zip(*world.tracked_at(ti, env.a_min), strict=True))
        for X, U in lows:
            ego_ph = ego_fallback_phases(v, a, tp, lim.v_max, lim.a_min)
            gmin = min_gap_profiles((p, v, ego_ph), (X, U, other_brake_phases(U, env.a_min)))
            bs, rs = _split(gmin - gap - MARGIN, c, tp, brake)
            b1 = np.minimum(b1, bs)
            r = np.minimum(r, rs)
        return b1, b3, r, w, da_lo

    def _row_shift(self, knots: int) -> np.ndarray:
        """For every row, the row of the same kind `knots` knots later (`-1`: none)."""
        if knots not in self._shift_maps:
            per_inst = self.inst[1] - self.inst[0] if self.inst.size > 1 else 0
            index = {tag: r for r, tag in enumerate(self._tags)}
            out = np.full(self.m, -1, dtype=np.int64)
            for r, (kind, i) in enumerate(self._tags):
                if kind.startswith("init"):
                    continue
                step = (
                    knots
                    if kind not in ("q", "q_rel", "w")
                    else (knots // per_inst if per_inst and knots % per_inst == 0 else -(10**9))
                )
                out[r] = index.get((kind, i + step), -1)
            self._shift_maps[knots] = out
        return self._shift_maps[knots]

    def _warm_start(
        self, t0: float | None, ego: tuple[float, float, float], ref: JerkProfile
    ) -> np.ndarray | None:
        """Start from the previous cycle's solution, shifted by the time elapsed since.

        Returns the previous cycle's active rows, shifted likewise (None: no usable history).
        Without times (`t0` None, now and then) the previous solve is taken as the same time
        base: OSQP keeps its last iterate and the previous active rows are returned as they are.
        """
        last = self._last
        if last is None:
            return None
        if t0 is None or last[0] is None:
            return last[3] if t0 is None and last[0] is None else None
        if not self._uniform:
            return None
        knots = round((t0 - last[0]) / self.cfg.qp_dt)
        if knots < 1 or knots >= self.n or abs(knots * self.cfg.qp_dt - (t0 - last[0])) > 1e-6:
            return None
        _, j_prev, y_prev, active_prev = last
        j = np.concatenate([j_prev[knots:], np.zeros(knots)])
        guess = JerkProfile.simulate(self.t, ego[0], ego[1], ego[2], j)
        x = np.concatenate([guess.p - ref.p, guess.v - ref.v, guess.a - ref.a, j - ref.j])
        rows = self._row_shift(knots)
        has = rows >= 0
        y = np.where(has, y_prev[np.maximum(rows, 0)], 0.0)
        self._solver.warm_start(x=x, y=y)
        return has & active_prev[np.maximum(rows, 0)]

    def _solve_working_set(
        self,
        q: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        t0: float | None,
        ego: tuple[float, float, float],
        ref: JerkProfile,
    ) -> tuple[_Solution, np.ndarray]:
        """Solve with OSQP seeing only the rows likely to be active, and the polish all rows.

        Rows left out are loose to OSQP (infinite bounds), so a single penalty `rho` suits the
        rows that matter; the exact polish holds every row, so a solved point is feasible, and
        optimal when certified, for the whole QP (no re-solve with more rows is ever needed).
        The working set is the rows the reference touches or nearly touches, the fallback
        speed rows, and the rows active in the previous cycle (shifted by the elapsed time).
        Returns the solution and its active rows within the working set (all of it if the
        solve failed), for the next cycle.
        """
        working = (lo > -ACTIVE_TOL) | (hi < ACTIVE_TOL) | (np.minimum(-lo, hi) < NEAR_BOUND)
        working[self.sl["dyn"]] = working[self.sl["init"]] = True
        if self.prepare:  # the fallback's speed rows are the ones the speed reward presses on
            working[self.sl["w"]] = True
        shift = self._warm_start(t0, ego, ref)
        if shift is not None:
            working |= shift
        self._deadline = time.perf_counter() + self.cfg.qp_time_limit
        sol = self._solve(q, np.where(working, lo, -np.inf), np.where(working, hi, np.inf), lo, hi)
        if sol.status is not SmoothingStatus.SOLVED or sol.x is None:
            return sol, working
        ax = self.A @ sol.x
        return sol, working & ((ax > hi - ACTIVE_TOL) | (ax < lo + ACTIVE_TOL))

    def _polish(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray | None, bool]:
        """Exact solution in the jerks alone by an active-set method, started from the active
        set guessed from OSQP's iterate `(x, y)`.

        The dynamics are eliminated (`x = M dj`); the active rows become equalities and the
        small KKT system is solved in the range space (`S λ = G dj0 - b`, `S = G Pc⁻¹ Gᵀ`),
        rows that depend on other active rows dropped from the set. A row pulls the wrong way
        if its multiplier has the wrong sign (`Pc dj + qc + Gᵀ λ = 0`: an upper bound needs
        `λ ≥ 0`). First, for a few rounds, rows found violated join the set and rows pulling
        the wrong way leave it (a primal-dual step: fast from a good guess). From the first
        feasible point — or from the reference, if no round found one and the reference is
        feasible — a primal active-set method takes over: it steps towards the solution on the
        current set as far as the rows outside it allow (those that block first join), and
        from the solution it releases the row pulling hardest the wrong way; the cost falls at
        every step and every point stays feasible (to the tolerance). The polish stops at the
        solve's deadline.
        Returns `(x, certified)`: `x` satisfies every row to `VIOLATION_TOL` (else None) and
        `certified` says the KKT conditions hold — `x` is the exact optimum.
        """
        z = self.A @ x
        free = self._free_rows
        lower = free & (z - lo < -y) & np.isfinite(lo)
        upper = free & (hi - z < y) & np.isfinite(hi) & ~lower
        qc = self._M.T @ q
        dj0 = -self._Pc_inv @ qc
        z0 = self._AM @ dj0
        start = None
        for _ in range(GUESS_ROUNDS):
            if time.perf_counter() > self._deadline:
                return None, False
            dj, lam, rows = self._on_set(dj0, z0, lo, hi, lower, upper)
            zp = self._AM @ dj
            over = free & (zp > hi + VIOLATION_TOL)
            under = free & (zp < lo - VIOLATION_TOL)
            wrong = self._wrong(lam, rows, lo, hi, lower, upper)
            if not (over.any() or under.any()):
                if not wrong.any():
                    return self._M @ dj, True
                start = dj
                break
            upper |= over
            lower |= under
            upper[rows[wrong]] = lower[rows[wrong]] = False
        if start is None:  # from the reference (infeasible in about a third of the states)
            if np.any(free & ((lo > VIOLATION_TOL) | (hi < -VIOLATION_TOL))):
                return None, False
            start = np.zeros_like(dj0)
            lower = free & (np.abs(lo) <= VIOLATION_TOL)  # held only where it is at the bound
            upper = free & (np.abs(hi) <= VIOLATION_TOL) & ~lower
        dj, certified = self._primal_active_set(start, dj0, z0, lo, hi, lower, upper)
        z = self._AM @ dj
        if np.any(free & ((z > hi + VIOLATION_TOL) | (z < lo - VIOLATION_TOL))):
            return None, False
        return self._M @ dj, certified

    def _on_set(
        self,
        dj0: np.ndarray,
        z0: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The minimiser with the rows of `lower`/`upper` held at those bounds: `(dj, λ,
        rows)`, from the unconstrained minimiser `dj0` and its rows `z0 = AM dj0`; rows that
        depend on the others leave the sets (in place)."""
        rows = (lower | upper).nonzero()[0]
        if not rows.size:
            return dj0, np.zeros(0), rows
        GP = self._AM_Pinv[rows]
        b = np.where(lower[rows], lo[rows], hi[rows])
        lam, kept = _psd_solve(GP @ self._AM[rows].T, z0[rows] - b)
        if not kept.all():
            dependent = rows[~kept]
            upper[dependent] = lower[dependent] = False
        return dj0 - lam @ GP, lam, rows

    @staticmethod
    def _wrong(
        lam: np.ndarray,
        rows: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> np.ndarray:
        """Which of `rows` (still in the sets) pull the wrong way: a mask over `rows`."""
        held = upper[rows] | lower[rows]
        wrong = np.where(upper[rows], lam < -DUAL_TOL, lam > DUAL_TOL)
        return wrong & held & (lo[rows] < hi[rows])

    def _primal_active_set(
        self,
        dj: np.ndarray,
        dj0: np.ndarray,
        z0: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> tuple[np.ndarray, bool]:
        """From the feasible `dj` whose held rows are `lower`/`upper` (at their bounds): the
        primal active-set method of `_polish`. Returns `(dj, certified)`."""
        free = self._free_rows
        for _ in range(PRIMAL_ROUNDS):
            if time.perf_counter() > self._deadline:
                break
            target, lam, rows = self._on_set(dj0, z0, lo, hi, lower, upper)
            d = target - dj
            z, zd = self._AM @ dj, self._AM @ d
            out = free & ~(lower | upper)
            # A row blocks the step only if it changes beyond rounding (the rows that depend
            # on the held ones, `zd` ≈ 0 up to noise, must not, or they would join and leave
            # again for ever) and would end beyond its bound by more than half the tolerance
            # (else a step of rounding size, from a point that meets a row to rounding, is
            # blocked by it at t < 0, again and again). A row may so end a step up to that
            # half beyond its bound, more only by rounding-level drift; the final check
            # refuses a point beyond the tolerance.
            noise = (STEP_TOL * float(np.abs(d).max())) * self._row_norm
            rising = out & (zd > noise) & (z + zd > hi + VIOLATION_TOL / 2)
            falling = out & (zd < -noise) & (z + zd < lo - VIOLATION_TOL / 2)
            t = np.full(z.size, np.inf)
            t[rising] = (hi[rising] - z[rising]) / zd[rising]
            t[falling] = (lo[falling] - z[falling]) / zd[falling]
            k = int(t.argmin())
            if t[k] < 1.0:  # the rows outside the set that block the step first join it
                dj = dj + max(t[k], 0.0) * d
                block = t <= t[k] + 1e-12
                upper |= block & rising
                lower |= block & falling
                continue
            dj = target
            wrong = self._wrong(lam, rows, lo, hi, lower, upper)
            if not wrong.any():
                return dj, True
            # Release the row that pulls hardest the wrong way, only that one: rows at the same
            # bound that depend on each other share their multipliers arbitrarily, and
            # releasing all of those at once is undone at once by a step of length zero.
            worst = rows[np.where(wrong, np.abs(lam), -1.0).argmax()]
            upper[worst] = lower[worst] = False
        return dj, False

    def _solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> _Solution:
        """OSQP on the working set's bounds `lo`, `hi`, then the exact step (`exact_step`)
        on all of them (`lo_all`, `hi_all`)."""
        if self.exact_step in ("daqp", "daqp_alone"):
            return self._solve_daqp(q, lo, hi, lo_all, hi_all)
        if self.exact_step == "osqp_polish":
            return self._solve_osqp_polish(q, lo, hi, lo_all, hi_all)
        return self._solve_active_set(q, lo, hi, lo_all, hi_all)

    def _solve_daqp(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> _Solution:
        """OSQP's first stage, then DAQP's exact solution of the QP in the jerks alone.

        ADMM finds the active set long before it is accurate: OSQP's iterate (its multipliers'
        signs) is DAQP's starting working set. DAQP, a dual active-set method, solves the
        QP with the dynamics eliminated (`x = M dj`) and every row held, to the optimum.
        """
        t0 = time.perf_counter()
        if self.exact_step == "daqp_alone":
            dj, status, its = self._exact(q, lo_all, hi_all, None)
            ms = (time.perf_counter() - t0) * 1e3
            x = None if dj is None else self._M @ dj
            return _Solution(status, x, its, ms, np.zeros(self.m))
        self._solver.update(q=q, l=lo, u=hi)
        eps, max_iter = OSQP_GUESS
        left = self._deadline - time.perf_counter()
        if left <= 0.0:
            return _Solution(SmoothingStatus.TIME_LIMIT, None, 0, 0.0)
        self._solver.update_settings(eps_abs=eps, eps_rel=eps, time_limit=left, max_iter=max_iter)
        res = self._solver.solve(raise_error=False)
        its = int(res.info.iter)
        status = self._status_of.get(int(res.info.status_val), SmoothingStatus.FAILED)
        if status not in (
            SmoothingStatus.SOLVED,
            SmoothingStatus.MAX_ITER,
            SmoothingStatus.INACCURATE,
        ):
            return _Solution(status, None, its, (time.perf_counter() - t0) * 1e3)
        y = np.array(res.y)
        dj, status, more = self._exact(q, lo_all, hi_all, y)
        ms = (time.perf_counter() - t0) * 1e3
        return _Solution(status, None if dj is None else self._M @ dj, its + more, ms, y)

    def _exact(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, y: np.ndarray | None
    ) -> tuple[np.ndarray | None, SmoothingStatus, int]:
        """DAQP on the jerks from the working set OSQP's multipliers `y` guess (None: DAQP's
        own last one): `(dj, status, iterations)`; `dj` meets every row to `VIOLATION_TOL`,
        else it is None."""
        free = self._free_rows
        sense = None
        if y is not None:
            yf = y[free]
            upper = (yf > GUESS_DUAL) & np.isfinite(hi[free])
            lower = (yf < -GUESS_DUAL) & np.isfinite(lo[free])
            sense = np.where(upper, _ACTIVE, np.where(lower, _ACTIVE | _LOWER, 0))
            sense = sense.astype(np.int32)
        left = self._deadline - time.perf_counter()
        if left <= 0.0:
            return None, SmoothingStatus.TIME_LIMIT, 0
        model = self._daqp
        model.update(
            f=self._M.T @ q,
            bupper=np.minimum(hi[free], _DAQP_INF),
            blower=np.maximum(lo[free], -_DAQP_INF),
            sense=sense,
        )
        model.settings = {"time_limit": left}
        dj, _, flag, info = model.solve()
        its = int(info["iterations"])
        if flag == _DAQP_OVERDETERMINED:  # the guessed rows depend on each other: from nothing
            model.update(sense=np.zeros(int(free.sum()), dtype=np.int32))
            dj, _, flag, info = model.solve()
            its += int(info["iterations"])
        if flag != 1:
            return None, _DAQP_STATUS.get(flag, SmoothingStatus.FAILED), its
        z = self._AM[free] @ dj
        if np.any((z > hi[free] + VIOLATION_TOL) | (z < lo[free] - VIOLATION_TOL)):
            return None, SmoothingStatus.INACCURATE, its
        return np.asarray(dj), SmoothingStatus.SOLVED, its

    def _solve_osqp_polish(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> _Solution:
        """OSQP in stages, each followed by OSQP's own polish; a polished point that meets
        every row (rows left out of the working set join it when it breaks them) is solved."""
        t0 = time.perf_counter()
        self._solver.update(q=q, l=lo, u=hi)
        its = 0
        status = SmoothingStatus.FAILED
        y = None
        for eps, max_iter in (*OSQP_STAGES, *OSQP_STAGES):
            left = self._deadline - time.perf_counter()
            if left <= 0.0:
                status = SmoothingStatus.TIME_LIMIT
                break
            self._solver.update_settings(
                eps_abs=eps, eps_rel=eps, time_limit=left, max_iter=max_iter, polishing=True
            )
            res = self._solver.solve(raise_error=False)
            its += int(res.info.iter)
            status = self._status_of.get(int(res.info.status_val), SmoothingStatus.FAILED)
            if status not in (
                SmoothingStatus.SOLVED,
                SmoothingStatus.MAX_ITER,
                SmoothingStatus.INACCURATE,
            ):
                break
            x, y = np.array(res.x), np.array(res.y)
            z = self.A @ x
            broken = (z > hi_all + VIOLATION_TOL) | (z < lo_all - VIOLATION_TOL)
            if not broken.any() and int(res.info.status_polish) == 1:
                ms = (time.perf_counter() - t0) * 1e3
                return _Solution(SmoothingStatus.SOLVED, x, its, ms, y)
            out = broken & ~np.isfinite(lo) & ~np.isfinite(hi)
            if out.any():
                lo, hi = np.where(out, lo_all, lo), np.where(out, hi_all, hi)
                self._solver.update(l=lo, u=hi)
            status = SmoothingStatus.INACCURATE
        ms = (time.perf_counter() - t0) * 1e3
        return _Solution(status, None, its, ms, y)

    def _solve_active_set(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> _Solution:
        """OSQP in stages of growing effort, each iterate followed by the exact polish.

        ADMM finds the active set long before it is accurate. So OSQP first runs a few
        iterations at a loose tolerance; its iterate seeds the polish, and a polished point
        that meets the KKT conditions is the exact optimum (`solved`). Otherwise OSQP
        continues, warm, from where it stopped, with more iterations;
        once it reports `solved` itself, a polished point meeting every bound is accepted too.
        OSQP sees the working set's bounds `lo`, `hi`; the polish sees all of them (`lo_all`,
        `hi_all`), so that its point is feasible, and optimal when certified, for the whole QP.
        """
        t0 = time.perf_counter()
        self._solver.update(q=q, l=lo, u=hi)
        its = 0
        status = SmoothingStatus.FAILED
        y = None
        for eps, max_iter in OSQP_STAGES:
            left = self._deadline - time.perf_counter()
            if left <= 0.0:
                status = SmoothingStatus.TIME_LIMIT
                break
            self._solver.update_settings(
                eps_abs=eps, eps_rel=eps, time_limit=left, max_iter=max_iter
            )
            res = self._solver.solve(raise_error=False)
            its += int(res.info.iter)
            status = self._status_of.get(int(res.info.status_val), SmoothingStatus.FAILED)
            if status not in (
                SmoothingStatus.SOLVED,
                SmoothingStatus.MAX_ITER,
                SmoothingStatus.INACCURATE,
            ):
                break
            y = np.array(res.y)
            x, certified = self._polish(q, lo_all, hi_all, np.array(res.x), y)
            if x is not None and (certified or status is SmoothingStatus.SOLVED):
                ms = (time.perf_counter() - t0) * 1e3
                return _Solution(SmoothingStatus.SOLVED, x, its, ms, y)
            if status is SmoothingStatus.SOLVED:
                status = SmoothingStatus.INACCURATE
        ms = (time.perf_counter() - t0) * 1e3
        return _Solution(status, None, its, ms, y)

    def smooth(
        self,
        ego: tuple[float, float, float],
        branch: Branch,
        world: World,
        t0: float | None = None,
        vis: Visibility | None = None,
    ) -> SmoothingResult:
        """Refine `branch` from the ego state `(p, v, a)` at time `t0`, under the visibility
        model `vis` the branch was planned with (default: the smoother's own).

        Never returns a profile that failed its checks. With `t0`, the previous cycle's solution
        (shifted by the elapsed time) is the warm start; else OSQP's last iterate is.
        """
        ref = self.reference(ego, branch)
        q = self.linear_cost(ref)
        vis = vis or self.visibility
        lo, hi = self.bounds(ref, world, vis)
        crossed = np.flatnonzero(lo > hi)
        if crossed.size:  # no point meets them; OSQP would refuse them (and print so)
            self._last = None
            kind, i = self._tags[int(crossed[0])]
            return SmoothingResult(
                None,
                SmoothingStatus.INFEASIBLE,
                0.0,
                f"bounds cross (lower above upper) in row {kind}[{i}]",
            )
        try:
            sol, working = self._solve_working_set(q, lo, hi, t0, ego, ref)
        except Exception as exc:  # a solver error is a failed solve: serve the branch
            self._last = None
            return SmoothingResult(None, SmoothingStatus.FAILED, 0.0, f"solver error: {exc}")
        if sol.status is not SmoothingStatus.SOLVED or sol.x is None or sol.y is None:
            self._last = None
            return SmoothingResult(
                None, sol.status, sol.solve_ms, f"solver status {sol.status}", sol.iterations
            )
        n = self.n
        j = ref.j + sol.x[3 * n + 3 :]
        self._last = (t0, j, sol.y, working)
        prof = JerkProfile.simulate(self.t, ego[0], ego[1], ego[2], j)
        why = verify(prof, world, self.cfg, vis, prepare=self.prepare, first_level=self.first_level)
        # Jerk within its limits, or within the branch's own where the branch jumps.
        j_lo = np.minimum(self.cfg.j_min, ref.j) - 1e-9
        j_hi = np.maximum(self.cfg.j_max, ref.j) + 1e-9
        if not why and not np.all((j >= j_lo) & (j <= j_hi)):
            k = int(np.argmax(np.maximum(j_lo - j, j - j_hi)))
            why = f"jerk {j[k]:.3f} m/s³ outside its limits at t = {self.t[k]:.2f} s"
        if why:
            return SmoothingResult(
                None, sol.status, sol.solve_ms, f"rejected: {why}", sol.iterations
            )
        return SmoothingResult(prof, sol.status, sol.solve_ms, "", sol.iterations)
