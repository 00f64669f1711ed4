"""Solving the smoothing QP: OSQP's first stage, then DAQP's exact solution.

OSQP holds the QP's sparse matrices (set up once; each cycle only `q`, `l`, `u` change) and
warm-starts from the previous cycle's solution shifted by the elapsed time. It sees a
*working set* — rows the reference touches or nearly touches, the fallback speed rows, rows
active last cycle; the others are loose to it — and runs a few iterations at a loose
tolerance: ADMM finds the active set long before it is accurate. Its multipliers' signs are
the starting working set of DAQP (a dual active-set solver), which solves the QP with the
dynamics eliminated (the jerks alone) and every row held, to the optimum. A solution is
`solved` only if DAQP reports it optimal and it meets every row to `VIOLATION_TOL`.

The whole solve is limited to `qp_time_limit`; both solvers' statuses map to
`SmoothingStatus`. `EXACT_STEPS` names the alternatives that `benchmarks.smoothing
--exact-steps` measures side by side with it.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import SmoothingError
from planner.smoothing.model import QPModel
from planner.trajcheck import JerkProfile

# The final steps measured side by side (benchmarks.smoothing --exact-steps): OSQP's first
# stage then DAQP (served), DAQP alone from its previous working set, OSQP's own polish.
EXACT_STEPS = ("daqp", "daqp_alone", "osqp_polish")
OSQP_GUESS = (1e-3, 25)  # OSQP's stage before DAQP: (tolerance, iteration cap)
OSQP_STAGES = ((1e-3, 100), (1e-3, 150))  # the stages of the `osqp_polish` alternative
GUESS_DUAL = 1e-8  # an OSQP multiplier beyond this puts its row in DAQP's starting set
DAQP_PRIMAL_TOL = 1e-10  # DAQP's own default (1e-6) lets bounds be broken by up to 1e-6
NEAR_BOUND = 0.05  # rows whose bound is this close to the reference start in the working set
ACTIVE_TOL = 1e-7  # a row within this of a bound is active (deviation units)
VIOLATION_TOL = 1e-9  # most a solution may be beyond any bound (deviation units)
_DAQP_INF = 1e30  # DAQP's infinity
_ACTIVE, _LOWER = 1, 2  # DAQP's sense flags: in the starting working set; at the lower bound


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
    """A DAQP workspace for `min ½ xᵀHx + fᵀx` subject to rows `A` (data set per solve).

    DAQP's setup takes writable buffers only: it gets copies, not the shared model's read-only
    arrays."""
    import daqp

    H, A = np.array(H, dtype=float, order="C"), np.array(A, dtype=float, order="C")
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
class QPSolution:
    """A solve's outcome: `x` the QP's point (None unless solved), `y` OSQP's multipliers."""

    status: SmoothingStatus
    x: np.ndarray | None
    iterations: int
    solve_ms: float
    y: np.ndarray | None = None


class QPSolver:
    """OSQP and DAQP set up for one model; solves a cycle's QP from the previous cycle's."""

    def __init__(self, model: QPModel, *, prepare: bool, exact_step: str = "daqp") -> None:
        import osqp

        if exact_step not in EXACT_STEPS:
            raise ValueError(f"exact_step must be one of {EXACT_STEPS}, not {exact_step!r}")
        self.model = model
        self.exact_step = exact_step
        self.prepare = prepare
        self.cfg = model.cfg
        self.A, self.m, self.sl, self.inst = model.A, model.m, model.sl, model.inst
        self._M, self._AM, self._free_rows = model.M, model.AM, model.free_rows
        self._status_of = _status_map()
        self._solver = osqp.OSQP()
        self._solver.setup(
            model.P,
            np.zeros(model.nv),
            model.A,
            np.zeros(self.m),
            np.zeros(self.m),
            verbose=False,
            eps_abs=OSQP_GUESS[0],
            eps_rel=OSQP_GUESS[0],
            polishing=False,
            warm_starting=True,
            time_limit=self.cfg.qp_time_limit,
            max_iter=4000,
        )
        self._daqp = _daqp_model(model.Hc, model.AM[model.free_rows])
        self._deadline = 0.0
        self._shift_maps: dict[int, np.ndarray] = {}
        self._last: tuple[float | None, np.ndarray, np.ndarray, np.ndarray] | None = None

    def forget(self) -> None:
        """No warm start from the last solve (it failed, or was not used)."""
        self._last = None

    def solve(
        self,
        q: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        t0: float | None,
        ego: tuple[float, float, float],
        ref: JerkProfile,
    ) -> QPSolution:
        """The QP's solution for the linear cost `q` and the bounds `lo`, `hi` (deviations
        from `ref`), at time `t0`; a solved one is the next cycle's warm start."""
        sol, working = self._solve_working_set(q, lo, hi, t0, ego, ref)
        if sol.status is SmoothingStatus.SOLVED and sol.x is not None and sol.y is not None:
            self._last = (t0, ref.j + self.model.jerks(sol.x), sol.y, working)
        else:
            self._last = None
        return sol

    def _row_shift(self, knots: int) -> np.ndarray:
        """For every row, the row of the same kind `knots` knots later (`-1`: none)."""
        if knots not in self._shift_maps:
            per_inst = self.inst[1] - self.inst[0] if self.inst.size > 1 else 0
            index = {tag: r for r, tag in enumerate(self.model.tags)}
            out = np.full(self.m, -1, dtype=np.int64)
            for r, (kind, i) in enumerate(self.model.tags):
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
        if not self.model.uniform:
            return None
        knots = round((t0 - last[0]) / self.cfg.qp_dt)
        if (
            knots < 1
            or knots >= self.model.n
            or abs(knots * self.cfg.qp_dt - (t0 - last[0])) > 1e-6
        ):
            return None
        _, j_prev, y_prev, active_prev = last
        j = np.concatenate([j_prev[knots:], np.zeros(knots)])
        guess = JerkProfile.simulate(self.model.t, ego[0], ego[1], ego[2], j)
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
    ) -> tuple[QPSolution, np.ndarray]:
        """Solve with OSQP seeing only the rows likely to be active, and the exact step all rows.

        Rows left out are loose to OSQP (infinite bounds), so a single penalty `rho` suits the
        rows that matter; the exact step holds every row, so a solved point is feasible and
        optimal for the whole QP (no re-solve with more rows is ever needed).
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

    def _solve(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> QPSolution:
        """OSQP on the working set's bounds `lo`, `hi`, then the exact step on all of them
        (`lo_all`, `hi_all`)."""
        if self.exact_step == "osqp_polish":
            return self._solve_osqp_polish(q, lo, hi, lo_all, hi_all)
        return self._solve_daqp(q, lo, hi, lo_all, hi_all)

    def _solve_daqp(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> QPSolution:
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
            return QPSolution(status, x, its, ms, np.zeros(self.m))
        self._solver.update(q=q, l=lo, u=hi)
        eps, max_iter = OSQP_GUESS
        left = self._deadline - time.perf_counter()
        if left <= 0.0:
            return QPSolution(SmoothingStatus.TIME_LIMIT, None, 0, 0.0)
        self._solver.update_settings(eps_abs=eps, eps_rel=eps, time_limit=left, max_iter=max_iter)
        res = self._solver.solve(raise_error=False)
        its = int(res.info.iter)
        status = self._status_of.get(int(res.info.status_val), SmoothingStatus.FAILED)
        if status not in (
            SmoothingStatus.SOLVED,
            SmoothingStatus.MAX_ITER,
            SmoothingStatus.INACCURATE,
        ):
            return QPSolution(status, None, its, (time.perf_counter() - t0) * 1e3)
        y = np.array(res.y)
        dj, status, more = self._exact(q, lo_all, hi_all, y)
        ms = (time.perf_counter() - t0) * 1e3
        return QPSolution(status, None if dj is None else self._M @ dj, its + more, ms, y)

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
        if flag != 1:
            return None, _DAQP_STATUS.get(flag, SmoothingStatus.FAILED), its
        z = self._AM[free] @ dj
        if np.any((z > hi[free] + VIOLATION_TOL) | (z < lo[free] - VIOLATION_TOL)):
            return None, SmoothingStatus.INACCURATE, its
        return np.asarray(dj), SmoothingStatus.SOLVED, its

    def _solve_osqp_polish(
        self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo_all: np.ndarray, hi_all: np.ndarray
    ) -> QPSolution:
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
                return QPSolution(SmoothingStatus.SOLVED, x, its, ms, y)
            out = broken & ~np.isfinite(lo) & ~np.isfinite(hi)
            if out.any():
                lo, hi = np.where(out, lo_all, lo), np.where(out, hi_all, hi)
                self._solver.update(l=lo, u=hi)
            status = SmoothingStatus.INACCURATE
        ms = (time.perf_counter() - t0) * 1e3
        return QPSolution(status, None, its, ms, y)
