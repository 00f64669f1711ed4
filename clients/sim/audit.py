"""An independent audit of a closed-loop trace: is braking *now* always safe?

At every cycle start, braking at the ego's `a_min` from the ego state must stay behind the
lowest reachable position of every participant the ego could know of at that moment, by the
world's own limits (the trace's `environment`; the planner's assumptions may differ, and then
this is where it shows):
- each seen participant braking at the world's `a_min` from its observed state;
- each participant seen at an earlier cycle start and not now, braking since it was last seen,
  and, since it was not seen at the cycle starts after, beyond the view's end of each of them
  (from there braking with its lowest possible speed);
- participants never seen standing at the farthest view end of the cycle starts so far.
Only what the ego observed (at cycle starts) counts. The check samples both braking traces
densely (1 ms), independently of the planner's closed forms.

With crossings (docs/PLANNER.md §8), braking now may stop the ego inside a zone; then the
ego's other way out is to clear it. At every cycle start, some fallback must then be safe:
braking now, or accelerating at the ego's `a_max` (to `v_max`) until its rear has left one of
the zones and then braking — begun on the planning cycle's grid, as the planner serves it — each
clear of the lane as above, and for every crossing either resting `min_gap` before its zone
or out of it before the earliest time crossing traffic can reach it: a vehicle seen now
accelerating at the world's `a_max` to the crossing's `v_max`, one seen
earlier at the earliest it can have come and beyond every later view's end, one never seen
beyond every view's end so far coming at `v_max`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

TOL = 1e-9
KINEMATIC_TOL = 2e-3  # [m] per step; a frozen step at 1 m/s and dt 0.02 s is 20 mm off


def _brake(x: float, u: float, a: float, tau: np.ndarray) -> np.ndarray:
    s = np.minimum(tau, u / -a)
    return x + u * s + 0.5 * a * s * s


class _Vanished:
    """What the audit knows of a participant last seen at `(x, u)` at `t`: at `t_ref` it was
    at `x_ref` or beyond."""

    def __init__(self, t: float, x: float, u: float) -> None:
        self.t, self.u = t, u
        self.t_ref, self.x_ref = t, x

    def speed(self, t: float, a: float) -> float:
        return max(self.u + a * (t - self.t), 0.0)

    def position(self, t: float, a: float) -> float:
        return float(_brake(self.x_ref, self.speed(self.t_ref, a), a, np.array(t - self.t_ref)))

    def not_seen(self, t: float, fov: float, a: float) -> None:
        if fov > self.position(t, a):
            self.t_ref, self.x_ref = t, fov


def reach_time(dist: float, v: float, a: float, cap: float) -> float:
    """How long covering `dist` takes from speed `v`, accelerating at `a` up to `cap`."""
    if dist <= 0.0:
        return 0.0
    t1 = max(cap - v, 0.0) / a
    d1 = v * t1 + 0.5 * a * t1 * t1
    if dist <= d1:
        return float((np.sqrt(v * v + 2.0 * a * dist) - v) / a)
    return t1 + (dist - d1) / cap


def _arrival(d: float, v: float, v_max: float, a_max: float) -> float:
    """When a crossing vehicle at `(d, v)` can first have its front at the zone: with `a_max`
    up to `max(v_max, v)`."""
    return reach_time(d, v, a_max, max(v_max, v))


class _CrossingKnowledge:
    """What the ego could know of one crossing at the cycle starts so far (see the doc)."""

    def __init__(self, rows: dict[str, Any], a_max: float) -> None:
        self.rows = rows
        self.z_in, self.z_out = rows["zone"]
        self.v_max, self.a_max = rows["v_max"], a_max
        self.views: list[tuple[float, float]] = []  # (t, seen) at the cycle starts
        self.last: dict[str, tuple[float, float, float]] = {}  # vid -> (t, d, v) last seen

    def earliest(self, k: int, tk: float) -> float:
        """The earliest arrival [s after tk] of any crossing vehicle, updating the record."""
        self.views.append((tk, self.rows["seen"][k]))
        edge = max(seen - self.v_max * (tk - t) for t, seen in self.views)
        out = max(edge, 0.0) / self.v_max
        width = self.rows["width"]
        for vid, vr in self.rows["vehicles"].items():
            d, v = vr["d"][k], vr["v"][k]
            if vr["seen"][k]:
                self.last[vid] = (tk, d, v)
                if d >= -(width + vr.get("length", 4.5)):
                    out = min(out, _arrival(d, v, self.v_max, self.a_max))
            elif vid in self.last:
                t_s, d_s, v_s = self.last[vid]
                if d_s < -(width + vr.get("length", 4.5)):
                    continue  # it had passed the zone
                since = _arrival(d_s, v_s, self.v_max, self.a_max) - (tk - t_s)
                later = max(seen - self.v_max * (tk - t) for t, seen in self.views if t > t_s)
                out = min(out, max(since, max(later, 0.0) / self.v_max))
        return out


def _motion(
    p: float, v: float, lim: dict[str, float], x_clear: float, step: float, quantum: float
) -> tuple[np.ndarray, np.ndarray]:
    """`(tau, p)` sampled every `step` of: accelerate at the ego's `a_max` up to its `v_max`
    until the front reaches `x_clear`, on to the next multiple of `quantum`, then brake at its
    `a_min` to rest."""
    a_up, v_max, a_min = lim["a_max"], lim["v_max"], lim["a_min"]
    v = min(v, v_max)
    t_b = reach_time(x_clear - p, v, a_up, v_max)
    t_b = float(np.ceil(t_b / quantum - 1e-9) * quantum)
    t1 = (v_max - v) / a_up

    def up(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.minimum(tau, t1)
        return p + v * s + 0.5 * a_up * s * s + v_max * (tau - s), np.minimum(v + a_up * tau, v_max)

    tau_up = np.append(np.arange(0.0, t_b, step), t_b)
    p_up, _ = up(tau_up)
    p_b, v_b = (float(x) for x in up(np.array(t_b)))
    stop = v_b / -a_min
    tau_dn = np.append(np.arange(step, stop, step), stop) if stop > 0 else np.zeros(0)
    p_dn = p_b + v_b * tau_dn + 0.5 * a_min * tau_dn * tau_dn
    return np.concatenate([tau_up, t_b + tau_dn]), np.concatenate([p_up, p_dn])


@dataclass
class _Cycle:
    """What the ego could know at one cycle start, and the checks of a fallback against it."""

    tk: float
    gap: float
    a_env: float
    fov_max: float
    lane: list[tuple[str, float, float, str]]
    crossings: dict[str, _CrossingKnowledge]
    arrivals: dict[str, float]
    ego_length: float

    def lane_problems(self, tau: np.ndarray, pe: np.ndarray, what: str) -> list[str]:
        out = []
        if pe[-1] > self.fov_max - self.gap + TOL:
            out.append(
                f"t={self.tk:.2f}: {what} stops at {pe[-1]:.4f}, beyond the hidden bound "
                f"{self.fov_max:.4f}"
            )
        for vid, x, u, how in self.lane:
            worst = float(np.min(_brake(x, u, self.a_env, tau) - pe))
            if worst < self.gap - TOL:
                out.append(
                    f"t={self.tk:.2f}: {what} would reach {vid} ({how} at {self.a_env}, gap "
                    f"{worst:.4f} m)"
                )
        return out

    def crossing_problems(self, tau: np.ndarray, pe: np.ndarray, what: str) -> list[str]:
        out = []
        for cid, kn in self.crossings.items():
            if pe[-1] <= kn.z_in - self.gap + TOL:
                continue  # rests before the zone
            at = float(np.interp(self.arrivals[cid], tau, pe))
            if at - self.ego_length < kn.z_out - TOL:
                out.append(
                    f"t={self.tk:.2f}: {what} is not out of crossing {cid} when traffic can "
                    f"arrive ({self.arrivals[cid]:.3f} s: rear at {at - self.ego_length:.3f}, "
                    f"zone ends at {kn.z_out})"
                )
        return out

    def problems(self, tau: np.ndarray, pe: np.ndarray, what: str) -> list[str]:
        return self.lane_problems(tau, pe, what) + self.crossing_problems(tau, pe, what)


def audit_trace(trace: dict[str, Any], step: float = 1e-3) -> list[str]:
    """Violations of the invariant that some fallback is safe at every cycle start (without
    crossings: braking now), as readable lines (empty: none)."""
    cfg = trace["config"]
    world = trace.get("environment") or cfg["env_limits"]
    lim = cfg["ego_limits"]
    a_ego, a_env = lim["a_min"], world["a_min"]
    ego = trace["ego"]
    t = np.asarray(ego["t"])
    crossings = {
        cid: _CrossingKnowledge(rows, world["a_max"])
        for cid, rows in (trace.get("crossings") or {}).items()
    }
    ego_length = float(trace.get("ego_length", 0.0))
    problems = []
    fov_max = -np.inf
    vanished: dict[str, _Vanished] = {}
    for cycle in trace["cycles"]:
        k = int(np.argmin(np.abs(t - cycle["t"])))
        tk, fov = float(t[k]), float(ego["fov_end"][k])
        fov_max = max(fov_max, fov)
        p, v = ego["p"][k], ego["v"][k]
        lane: list[tuple[str, float, float, str]] = []
        for vid, rows in trace["vehicles"].items():
            if rows["seen"][k]:
                x, u, how = rows["p"][k], rows["v"][k], "braking"
                vanished[vid] = _Vanished(tk, x, u)
            elif vid in vanished:
                gone = vanished[vid]
                gone.not_seen(tk, fov, a_env)
                x, u = gone.position(tk, a_env), gone.speed(tk, a_env)
                how = f"unseen since t={gone.t:.2f}, braking"
            else:
                continue
            lane.append((vid, x, u, how))
        arrivals = {cid: kn.earliest(k, tk) for cid, kn in crossings.items()}
        now = _Cycle(tk, cfg["min_gap"], a_env, fov_max, lane, crossings, arrivals, ego_length)
        stop_t = v / -a_ego
        tau = np.append(np.arange(0.0, stop_t, step), stop_t)
        failed = now.problems(tau, _brake(p, v, a_ego, tau), "braking")
        if not failed or not crossings:
            problems += failed
            continue
        grid = cfg["t_p"]
        if not any(
            not now.problems(*_motion(p, v, lim, kn.z_out + ego_length, step, grid), "clearing")
            for kn in sorted(crossings.values(), key=lambda c: c.z_out)
        ):
            problems += [*failed, f"t={tk:.2f}: and no clearing fallback is safe either"]
    return problems


def kinematic_error(trace: dict[str, Any]) -> float:
    """The largest difference [m] between a step's displacement and what the ego's speeds and
    accelerations at its two ends imply, `(v_k + v_k+1) dt / 2 + (a_k - a_k+1) dt² / 12` (exact
    for a cubic `p`; a jump of the acceleration by `Δa` at a sample adds up to `Δa dt² / 3`).

    A trace whose `acceleration` is `"step"` (a SUMO run: the acceleration SUMO applied over
    each step) moves `(v_k + v_k+1) dt / 2` a step exactly. A trace whose ego stands still for a
    step while its speed says it moves, or jumps, shows here: this is the check that the
    simulator (or a bridge) follows the plans it reports.
    """
    ego = trace["ego"]
    t, p, v, a = (np.asarray(ego[k], dtype=float) for k in ("t", "p", "v", "a"))
    if t.size < 2:
        return 0.0
    dt = np.diff(t)
    implied = 0.5 * (v[:-1] + v[1:]) * dt
    if trace.get("acceleration", "sample") == "sample":  # else constant over each step
        implied += (a[:-1] - a[1:]) * dt * dt / 12.0
    return float(np.max(np.abs(np.diff(p) - implied)))
