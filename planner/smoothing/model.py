"""The smoothing QP's model: its grid, variables, cost and rows, and its reference.

The grid is `0 = τ_0 < … < τ_N = horizon` (the `qp_dt` grid plus the planning instants):
states `p, v, a` at the knots, constant jerk `j_k` on `[τ_k, τ_k+1]`, exact constant-jerk
dynamics, the initial state fixed to the ego state.

The variables are deviations from a *reference*: the branch projected onto the grid — the
constant-jerk profile from the ego state that has the branch's acceleration at every knot
(right limits where a level starts). The reference satisfies the dynamics exactly, so every
dynamics row has right-hand side zero.

Cost: `w_j ∫ j² + λ (v - v_des)² dt` (`w_j = qp_w_jerk`; 1 is the tree's cost) exactly
(Gauss–Legendre on each piece) plus a light pull `qp_w_ref ∫ (δp² + δv² + δa²)` towards the
reference.

CasADi formulates it once (symbolic cost and rows, fixed sparsity); its Hessian `P` and row
matrix `A` are extracted as sparse matrices for OSQP, and the same QP with the dynamics
eliminated (`x = M dj`: Hessian `Hc`, rows `AM`) for DAQP.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from planner.config import PlannerConfig
from planner.errors import SmoothingError
from planner.trajcheck import JerkProfile, prepare_instants
from planner.tree import Branch

# Gauss–Legendre nodes and weights on [0, 1] (3 points: exact for the quartic (v - v_des)²).
_GL_X = np.array([0.5 - math.sqrt(15.0) / 10.0, 0.5, 0.5 + math.sqrt(15.0) / 10.0])
_GL_W = np.array([5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0])


def qp_grid(cfg: PlannerConfig) -> np.ndarray:
    """Knot times: the `qp_dt` grid over the horizon plus every planning instant."""
    n = math.ceil(cfg.horizon / cfg.qp_dt - 1e-9)
    uniform = np.minimum(np.arange(n + 1) * cfg.qp_dt, cfg.horizon)
    extra = np.concatenate([prepare_instants(cfg), [cfg.level_durations[0], cfg.horizon]])
    t = np.unique(np.round(np.concatenate([uniform, extra]), 9))
    keep = np.concatenate([[True], np.diff(t) > 1e-6])
    return t[keep]


@functools.lru_cache(maxsize=32)
def shared_model(cfg: PlannerConfig) -> QPModel:
    """The `QPModel` of a configuration, built once per process and shared by every smoother
    of it (nothing writes to it after set-up; its dense arrays are flagged read-only): setting
    one up takes ~9 ms of CasADi once warm (~220 ms the first time in a process), which every
    session of the same configuration would otherwise pay again."""
    return QPModel(cfg)


class QPModel:
    """The QP of one configuration: grid, row layout, cost and row matrices (set up once).

    Rows come in named blocks (`sl[kind]` is a block's slice, `tags[r]` a row's `(kind, i)`):
    the dynamics (`dyn_p`, `dyn_v`, `dyn_a`) and the initial state (`init_*`), fixed at zero;
    the limits (`v`, `a`, `j` per knot or piece, `vm` inside each piece); the hope positions
    `p`; and per planning instant the fallback's rows `q` (position after one cycle of held
    acceleration), `q_rel` (`q` less the position) and `w` (speed after one cycle).
    """

    def __init__(self, cfg: PlannerConfig) -> None:
        self.cfg = cfg
        self.t = qp_grid(cfg)
        self.h = np.diff(self.t)
        self.n = self.h.size
        inst = prepare_instants(cfg)
        self.inst = np.searchsorted(self.t, inst - 1e-9)
        if not np.allclose(self.t[self.inst], inst, atol=1e-6):
            raise SmoothingError("planning instants are not knots of the QP grid")
        self.k1 = int(np.searchsorted(self.t, cfg.level_durations[0] - 1e-9))
        self.uniform = bool(np.allclose(self.h, cfg.qp_dt, atol=1e-9))
        try:
            self._build()
        except Exception as exc:  # any failure to set the model up is the same error to callers
            raise SmoothingError(f"could not set up the smoothing QP: {exc}") from exc

    def _build(self) -> None:
        import casadi as ca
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
            # v(s) inside piece k stays within v_k + (h/2) a_k of the knot (see the bounds)
            ("vm", dv[:-1] + H / 2 * da[:-1], range(n)),
            ("q", dq, range(ni)),
            ("q_rel", dq - dp[inst], range(ni)),
            ("w", dv[inst] + tp * da[inst], range(ni)),
        ]
        self.tags = [(kind, i) for kind, _, idx in blocks for i in idx]
        g = ca.vertcat(*(expr for _, expr, _ in blocks))
        self.m = int(g.shape[0])
        self.sl: dict[str, slice] = {}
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
        self.P = sp.csc_matrix(sp.triu(csc(hess), format="csc"))  # OSQP takes the upper half
        self.A = csc(ca.jacobian(g, x))
        self.nv = nv
        # q = ∂cost/∂x at x = 0 is linear in the parameters: extract its two matrices.
        q0 = ca.substitute(grad, x, ca.DM.zeros(nv))
        self._q_jref = csc(ca.jacobian(q0, jref)).toarray()
        self._q_vres = csc(ca.jacobian(q0, vres)).toarray()
        # The dynamics eliminated: x = M dj (zero initial deviation).
        M = np.zeros((nv, n))
        for i in range(n):
            unit = JerkProfile.simulate(self.t, 0.0, 0.0, 0.0, np.eye(n)[i])
            M[:, i] = np.concatenate([unit.p, unit.v, unit.a, unit.j])
        full_p = (self.P + sp.triu(self.P, 1).T).toarray()
        self.M = M
        self.AM = np.asarray(self.A @ M)
        self.Hc = M.T @ full_p @ M  # the cost's Hessian in the jerks
        # Rows other than the dynamics and the initial state (which `x = M dj` meets exactly).
        self.free_rows = np.ones(self.m, dtype=bool)
        self.free_rows[self.sl["dyn"]] = self.free_rows[self.sl["init"]] = False
        # Shared by every smoother of this configuration (`shared_model`): never written.
        for arr in (self.t, self.h, self.inst, M, self.AM, self.Hc, self.free_rows):
            arr.setflags(write=False)
        for arr in (self._q_jref, self._q_vres, self.P.data, self.A.data):
            arr.setflags(write=False)

    def jerks(self, x: np.ndarray) -> np.ndarray:
        """The jerk deviations of a point `x` of the QP."""
        return x[3 * self.n + 3 :]

    def reference(self, ego: tuple[float, float, float], branch: Branch) -> JerkProfile:
        """The branch projected onto the grid (its knot accelerations, exact dynamics).

        Where the branch comes to rest between knots, the knot accelerations alone miss the
        stop: they overshoot it (the speed ends below zero and stays there, violating every
        later speed row) or fall short of it (the speed stays above zero and the reference
        creeps on, metres past where the branch stands by the horizon's end, breaking its hope
        rows). There the two pieces before the first knot where the branch is at rest (or the
        reference's speed below zero) are replaced by the jerks that reach rest (`v = a = 0`)
        exactly at that knot, if that keeps every speed on the way at or above zero; from rest
        the reference follows the branch's knot accelerations again (standing still while the
        branch does, pulling away with it)."""
        _, v_b, a_b = branch.sample(self.t, joints="right")
        a_knots = np.concatenate([[ego[2]], a_b[1:]])
        j = np.diff(a_knots) / self.h
        ref = JerkProfile.simulate(self.t, ego[0], ego[1], ego[2], j)
        below = np.flatnonzero(ref.v < 0.0)
        k = int(below[0]) if below.size and v_b[below[0]] <= 1e-9 else ref.v.size
        # ... or where the branch is at rest and the reference still moving (it would creep on
        # over the rest of the horizon, past where the branch stands).
        rest = np.flatnonzero((v_b <= 1e-9) & (np.abs(ref.v) > 1e-9))
        if rest.size:
            k = min(k, int(rest[0]))
        if 2 <= k < ref.v.size:
            settled = self._settle(ref, k, ego, a_b)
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
