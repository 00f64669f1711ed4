"""Trajectory segments of the tree, in closed form and vectorised over candidates.

A segment starts at `(p0, v0)` with acceleration `a0` and follows, for `tau1` seconds,

    p(t) = p0 + v0 t + a0 t²/2 + c3 t³ + c4 t⁴,

then holds the velocity it reached (zero acceleration) until the segment's end `T` — or,
where the batch has a second-phase acceleration `a2 < 0`, decelerates at `a2` to standstill
and stands. The kinds of action share this form:

- the Werling quartic to an end state `(v_f, a_f = 0)` at time `t_f` (`tau1 = min(t_f, T)`;
  a quartic longer than the segment is cut at `T`);
- the fallback, braking at `a_min` (`c3 = c4 = 0`, `a0 = a_min`) until standstill;
- where the ego has crossings to clear, accelerating at `a_max` until `v_max`;
- and, from the second level on, the clearing fallback after its held cycle: accelerating at
  `a_max` until the cycle at which the front has passed a zone, then braking at `a_min` to rest
  (`clear_actions`, the one kind with a second phase).

All functions take numpy arrays that broadcast against each other.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

EPS_T = 1e-12


def quartic_coefficients(
    v0: np.ndarray, a0: np.ndarray, v_f: np.ndarray, t_f: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`(c3, c4)` of the quartic with `v(t_f) = v_f` and `a(t_f) = 0` (Werling 2010)."""
    t_f = np.maximum(t_f, EPS_T)
    dv = v_f - v0 - a0 * t_f
    c4 = -(dv + 0.5 * a0 * t_f) / (2.0 * t_f**3)
    c3 = (-a0 - 12.0 * c4 * t_f**2) / (6.0 * t_f)
    return c3, c4


@dataclass(slots=True)
class Segments:
    """A batch of segments (one row per candidate); all arrays have the same shape. `a2`
    (≤ 0, per row) is the acceleration after `tau1` until standstill; None: 0 for every row,
    the velocity held (the batches of one lane never have a second phase). The few rows with
    a second phase are worked out on their own, after the rest: a level has some 4000 rows and
    at most two per parent brake in a second phase."""

    p0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    c3: np.ndarray
    c4: np.ndarray
    tau1: np.ndarray
    T: float
    a2: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.p0.shape[0])

    def take(self, idx: np.ndarray) -> Segments:
        return Segments(
            self.p0[idx],
            self.v0[idx],
            self.a0[idx],
            self.c3[idx],
            self.c4[idx],
            self.tau1[idx],
            self.T,
            None if self.a2 is None else _some(self.a2[idx]),
        )

    @classmethod
    def concat(cls, parts: Sequence[Segments], T: float) -> Segments:
        """The rows of `parts`, one batch after the other, with the duration `T`."""

        def join(get: Callable[[Segments], np.ndarray]) -> np.ndarray:
            return np.concatenate([get(part) for part in parts])

        return cls(
            join(lambda s: s.p0),
            join(lambda s: s.v0),
            join(lambda s: s.a0),
            join(lambda s: s.c3),
            join(lambda s: s.c4),
            join(lambda s: s.tau1),
            T,
            None
            if all(part.a2 is None for part in parts)
            else _some(join(lambda s: np.zeros_like(s.p0) if s.a2 is None else s.a2)),
        )

    def _second(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows with a second phase, and the batch's `a2` (empty where there is none)."""
        if self.a2 is None:
            return np.zeros(0, dtype=np.int64), np.zeros(0)  # (indexed by no rows)
        return np.flatnonzero(self.a2), self.a2

    @property
    def v1(self) -> np.ndarray:
        """Velocity held after `tau1`."""
        s = self.tau1
        return self.v0 + self.a0 * s + 3 * self.c3 * s**2 + 4 * self.c4 * s**3

    def state_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(p, v, a)` at segment-local time `t` (shape `[n]` or `[n, m]`), left limits."""
        p, v, s, (a0, c3, c4, tau1) = self._advance(t)
        # An action of zero length (braking at standstill) applies no acceleration at all.
        first = (t <= tau1 + 1e-12) & (tau1 > 0)
        a = (a0 + s * (6 * c3 + s * (12 * c4))) * first
        rows, a2_all = self._second()
        if rows.size:  # the second phase, until standstill (left limit there)
            col = self._col(t)
            a2, v1, t1 = (col(x[rows]) for x in (a2_all, self.v1, self.tau1))
            a[rows] += a2 * _braking(t[rows], t1, v1, a2, first[rows])
        return p, v, a

    def held_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`state_at`, but with the acceleration a fallback from each time holds for its cycle:
        the left limit, except where a second phase begins (or is due, at `T`) — there the
        segment brakes from then on, and so does the fallback (the right limit). Prepare reads
        its instants with this."""
        return self._held(t, *self.state_at(t))

    def held_end(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`end_state` with `held_at`'s acceleration."""
        return self._held(np.full(len(self), self.T), *self.end_state())

    def _held(
        self, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows, a2_all = self._second()
        if rows.size:
            col = self._col(t)
            begins = np.abs(t[rows] - col(self.tau1[rows])) < 1e-9
            a[rows] = np.where(begins, col(a2_all[rows]), a[rows])
        return p, v, a

    def position_at(self, t: np.ndarray) -> np.ndarray:
        """`p` at the segment-local times `t` (shape `[m]`, the same for every row): `[n, m]`,
        `state_at`'s numbers without the acceleration."""
        return self._advance(np.broadcast_to(t, (len(self), np.size(t))))[0]

    def _advance(
        self, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """`(p, v, s, (a0, c3, c4, tau1))` at local times `t` (`[n]` or `[n, m]`), with
        `s = min(t, tau1)` and the coefficients shaped to broadcast against `t`."""
        col = self._col(t)
        p0, v0, a0, c3, c4, tau1 = (
            col(x) for x in (self.p0, self.v0, self.a0, self.c3, self.c4, self.tau1)
        )
        s = np.minimum(t, tau1)
        v_s = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4)))
        p = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * c4))) + v_s * (t - s)
        rows, a2_all = self._second()
        if rows.size:  # braking at a2 after tau1, to rest, instead of holding the velocity
            dp, v_s[rows] = _second_phase(v_s[rows], col(a2_all[rows]), t[rows] - s[rows])
            p[rows] += dp
        return p, v_s, s, (a0, c3, c4, tau1)

    @staticmethod
    def _col(t: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """Shapes a per-row array to broadcast against times `t` (`[n]` or `[n, m]`)."""
        return (lambda x: x[:, None]) if np.ndim(t) == 2 else (lambda x: x)

    def end_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(p, v, a)` at the segment's end `T`."""
        c3, c4, a0, v0 = self.c3, self.c4, self.a0, self.v0
        s = np.minimum(self.tau1, self.T)  # (a clearing action may end a rounding past T)
        v_s = v0 + s * (a0 + s * (3 * c3 + s * (4 * c4)))
        p = self.p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * c4))) + v_s * (self.T - s)
        quartic = a0 + s * (6 * c3 + s * (12 * c4))
        a = quartic * (s >= self.T - EPS_T)
        rows, a2_all = self._second()
        if rows.size:  # (`state_at`'s numbers at T, for these rows alone)
            a2, t1 = a2_all[rows], self.tau1[rows]
            dp, v_end = _second_phase(v_s[rows], a2, self.T - s[rows])
            p[rows] += dp
            first = (t1 + 1e-12 >= self.T) & (t1 > 0)
            braking = _braking(self.T, t1, self.take(rows).v1, a2, first)
            v_s[rows], a[rows] = v_end, quartic[rows] * first + a2 * braking
        return p, v_s, a


def _second_phase(v1: np.ndarray, a2: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Braking at `a2` (to rest) for `dt` after `tau1` from the speed `v1` reached there: what
    it takes off the position that holding `v1` would reach, and the speed."""
    r = np.minimum(dt, v1 / -a2)
    return r * (0.5 * a2 * r) - v1 * (dt - r), np.maximum(v1 + a2 * r, 0.0)


def _braking(t: Any, t1: np.ndarray, v1: np.ndarray, a2: np.ndarray, first: np.ndarray) -> Any:
    """Where a second phase brakes at time `t` (its left limit): after the first phase, until
    it stands (`v1` at `t1`, braking at `a2`)."""
    stop = v1 / -a2
    return ~first & (t - t1 <= stop + 1e-12) & (stop > 0)


def _some(a2: np.ndarray) -> np.ndarray | None:
    """A batch's second-phase accelerations, or None where no row has one."""
    return a2 if a2.any() else None


def quartic_actions(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, v_f: np.ndarray, t_f: np.ndarray, T: float
) -> Segments:
    c3, c4 = quartic_coefficients(v0, a0, v_f, t_f)
    return Segments(p0, v0, a0, c3, c4, np.minimum(t_f, T), T)


def brake_actions(p0: np.ndarray, v0: np.ndarray, a_min: float, T: float) -> Segments:
    zeros = np.zeros_like(p0)
    return Segments(p0, v0, np.full_like(p0, a_min), zeros, zeros, np.minimum(v0 / -a_min, T), T)


def accel_actions(p0: np.ndarray, v0: np.ndarray, a_max: float, v_max: float, T: float) -> Segments:
    """Accelerating at `a_max` up to `v_max`, then holding it: the first part of the fallback
    that clears a crossing (`planner.crossing.Motion`)."""
    zeros = np.zeros_like(p0)
    rise = np.maximum(v_max - v0, 0.0) / a_max
    return Segments(p0, v0, np.full_like(p0, a_max), zeros, zeros, np.minimum(rise, T), T)


def clear_actions(
    p0: np.ndarray,
    v0: np.ndarray,
    x_clear: float,
    a_max: float,
    a_min: float,
    step: float,
    T: float,
) -> tuple[Segments, np.ndarray]:
    """Accelerating at `a_max` until the first multiple of `step` at which the front has reached
    `x_clear`, then braking at `a_min` to rest: the clearing fallback after its held cycle
    (`planner.crossing.Motion`), as one action, so that a branch can go on as the fallback
    does. Only for the parents whose braking begins inside the level or at its end (braking at
    once is the brake action; at the end, the action accelerates throughout, and says that
    braking is due: prepare's hold there is braking). Returns those actions and the parents'
    indices. One that would pass `v_max` is left to `feasible` to refuse (the fallback would
    cruise there)."""
    need = np.maximum(x_clear - p0, 0.0)
    s = (np.sqrt(v0 * v0 + 2.0 * a_max * need) - v0) / a_max
    s = np.ceil(s / step - 1e-9) * step
    rows = np.flatnonzero((s > EPS_T) & (s < T + 1e-9))
    n = rows.size
    zeros = np.zeros(n)
    seg = Segments(
        p0[rows], v0[rows], np.full(n, a_max), zeros, zeros, s[rows], T, np.full(n, a_min)
    )
    return seg, rows


def extrema(seg: Segments) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`(v_lo, v_hi, a_lo, a_hi)` over `(0, T]`, exactly: besides the end, the interior
    extrema of `a` (where the jerk vanishes) and of `v` (where `a` vanishes). The start state
    is not included (it is the parent's end). A second phase only slows down, at `a2`."""
    a0, c3, c4, tau1, v0 = seg.a0, seg.c3, seg.c4, seg.tau1, seg.v0
    # a(t) = a0 + B t + A t² and v(t) = v0 + a0 t + C3 t² + C4 t³ (each factor made once).
    A, B, C3, C4 = 12 * c4, 6 * c3, 3 * c3, 4 * c4

    def a_at(t: np.ndarray) -> np.ndarray:
        return a0 + t * (B + t * A)

    def v_at(t: np.ndarray) -> np.ndarray:
        return v0 + t * (a0 + t * (C3 + t * C4))

    def clamp(t: np.ndarray) -> np.ndarray:
        """Candidate extremum times outside (0, tau1) fall back to the end (included anyway)."""
        return np.where((t > 0) & (t < tau1), t, tau1)

    a_end = a_at(tau1)
    v_end = v_at(tau1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # a(t) is quadratic: its vertex, where the jerk B + 2 A t vanishes.
        a_star = a_at(clamp(np.where(c4 != 0, -c3 / C4, -1.0)))
        # v(t) is cubic: its extrema are the roots of a(t).
        disc = B * B - 4 * A * a0
        sq = np.sqrt(np.maximum(disc, 0.0))
        quad = np.abs(A) > 1e-12
        lin = np.where(B != 0, -a0 / B, -1.0)
        r1 = np.where(quad, np.where(disc >= 0, (-B - sq) / (2 * A), -1.0), lin)
        r2 = np.where(quad & (disc >= 0), (-B + sq) / (2 * A), -1.0)
    v1, v2 = v_at(clamp(r1)), v_at(clamp(r2))
    v_lo, a_lo = np.minimum(np.minimum(v1, v2), v_end), np.minimum(a_star, a_end)
    rows, a2_all = seg._second()
    if rows.size:  # they end slower, and brake at a2 if they still move after tau1
        s1 = np.minimum(tau1[rows], seg.T)  # (their end speed, as `end_state` has it)
        v_t = v0[rows] + s1 * (a0[rows] + s1 * (C3[rows] + s1 * C4[rows]))
        v_lo[rows] = np.minimum(v_lo[rows], _second_phase(v_t, a2_all[rows], seg.T - s1)[1])
        braking = (tau1[rows] < seg.T - EPS_T) & (v_end[rows] > 0)
        a_lo[rows] = np.where(braking, np.minimum(a_lo[rows], a2_all[rows]), a_lo[rows])
    return v_lo, np.maximum(np.maximum(v1, v2), v_end), a_lo, np.maximum(a_star, a_end)


def feasible(
    seg: Segments,
    v_max: float,
    a_min: float,
    a_max: float,
    tol: float = 1e-9,
    ext: tuple[np.ndarray, ...] | None = None,
) -> np.ndarray:
    """Velocity in `[0, v_max]` and acceleration in `[a_min, a_max]` over the whole segment
    (exact, by its `extrema`, or `ext` if computed already; the start state is the parent's
    end, checked already)."""
    v_lo, v_hi, a_lo, a_hi = extrema(seg) if ext is None else ext
    return (v_lo >= -tol) & (v_hi <= v_max + tol) & (a_lo >= a_min - tol) & (a_hi <= a_max + tol)


def cost(
    seg: Segments, v_des: float, lambda_v: float, a_prev: np.ndarray, dt_jump: float
) -> np.ndarray:
    """`∫ j² + λ (v - v_des)² dt` over the segment, in closed form.

    Acceleration jumps (into braking, and out of it at standstill) cost `Δa² / dt_jump`.
    """
    tau, T = seg.tau1, seg.T
    c3, c4 = seg.c3, seg.c4
    jerk = tau * (36 * c3**2 + tau * (144 * c3 * c4 + tau * (192 * c4**2)))
    # ∫ (k0 + k1 t + k2 t² + k3 t³)² dt, by the coefficients of the squared polynomial.
    k0, k1, k2, k3 = seg.v0 - v_des, seg.a0, 3 * c3, 4 * c4
    q = (
        k0 * k0,
        2 * k0 * k1,
        k1 * k1 + 2 * k0 * k2,
        2 * (k0 * k3 + k1 * k2),
        k2 * k2 + 2 * k1 * k3,
        2 * k2 * k3,
        k3 * k3,
    )
    vel = q[6] / 7
    for n in range(5, -1, -1):
        vel = vel * tau + q[n] / (n + 1)
    a_end = seg.a0 + 6 * c3 * tau + 12 * c4 * tau**2
    moving = tau > EPS_T
    jumps = np.where(moving, (seg.a0 - a_prev) ** 2, a_prev**2)
    hold = vel * tau + (seg.v1 - v_des) ** 2 * (T - tau)
    out = (
        jerk
        + lambda_v * hold
        + (jumps + np.where(moving & (tau < T - EPS_T), a_end**2, 0.0)) / dt_jump
    )
    rows, a2_all = seg._second()
    if rows.size:
        # The second phase instead of the hold, where the row still moves at `tau1`: at `a2`
        # for `r` (to rest or the end), then standing; jumps into it (from the start, if the
        # first phase has no length) and, at rest, out of it.
        a2, tr, v1 = a2_all[rows], tau[rows], seg.v1[rows]
        k, mv = v1 - v_des, moving[rows]
        r = np.minimum(T - tr, v1 / -a2)
        brake = r * (k * k + r * (k * a2 + r * a2 * a2 / 3.0)) + v_des**2 * (T - tr - r)
        second = tr < T - EPS_T
        active = second & (v1 > 0.0)
        a_in = np.where(active, a2, 0.0)  # what follows the first phase
        jump = np.where(mv, (seg.a0[rows] - a_prev[rows]) ** 2, (a_in - a_prev[rows]) ** 2)
        jump = jump + np.where(mv & second, (a_in - a_end[rows]) ** 2, 0.0)
        jump = jump + np.where(active & (tr + r < T - EPS_T), a2 * a2, 0.0)
        out[rows] = jerk[rows] + lambda_v * (vel[rows] * tr + brake) + jump / dt_jump
    return out


def sample_targets(
    v0: np.ndarray,
    a0: np.ndarray,
    samples: int,
    v_des: float,
    v_max: float,
    a_min: float,
    a_max: float,
    t_min: float,
    t_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The `Q = samples` end conditions `(v_f, t_f)` per parent, shape `[n, Q]`.

    Half spread `v_f` over `[0, v_max]` (plus the parent's own speed, to hold it), each
    reached firmly and gently; the other half hold `v_f = v_des` over a spread of `t_f`.
    Durations account for the parent's acceleration, which the quartic must unwind.
    """
    n_vel = samples // 2
    n_grid = max(n_vel // 2, 1)
    grid = _linspace(0.0, v_max, n_grid)
    v0c, a0c = v0[:, None], a0[:, None]
    v_f = (
        np.concatenate([np.broadcast_to(grid[:-1], (len(v0), n_grid - 1)), v0c], axis=1)
        if n_grid > 1
        else v0c
    )
    dv = v_f - v0c
    a_ref = np.where(dv >= 0, a_max, -a_min)
    base = np.abs(dv) / a_ref + np.abs(a0c) / a_ref
    # From rest acceleration a quartic peaks at 1.5 |Δv| / t_f: firm ones use ~90 % of the limit.
    firm = np.clip(1.65 * base, t_min, t_max)
    gentle = np.clip(3.5 * base + 1.0, t_min, t_max)
    vel_v = np.concatenate([v_f, v_f], axis=1)[:, :n_vel]
    vel_t = np.concatenate([firm, gentle], axis=1)[:, :n_vel]
    n_des = samples - vel_v.shape[1]
    des_t = np.broadcast_to(_linspace(t_min, t_max, n_des), (len(v0), n_des))
    des_v = np.full((len(v0), n_des), v_des)
    return np.concatenate([vel_v, des_v], axis=1), np.concatenate([vel_t, des_t], axis=1)


@lru_cache(maxsize=64)
def _linspace(lo: float, hi: float, n: int) -> np.ndarray:
    """`np.linspace(lo, hi, n)`, made once per arguments (every level of every plan asks for
    the same few), read-only."""
    out = np.linspace(lo, hi, n)
    out.flags.writeable = False
    return out
