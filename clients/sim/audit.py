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
"""

from __future__ import annotations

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


def audit_trace(trace: dict[str, Any], step: float = 1e-3) -> list[str]:
    """Violations of the braking-now invariant, as readable lines (empty: none)."""
    cfg = trace["config"]
    world = trace.get("environment") or cfg["env_limits"]
    a_ego, a_env = cfg["ego_limits"]["a_min"], world["a_min"]
    gap = cfg["min_gap"]
    ego = trace["ego"]
    t = np.asarray(ego["t"])
    problems = []
    fov_max = -np.inf
    vanished: dict[str, _Vanished] = {}
    for cycle in trace["cycles"]:
        k = int(np.argmin(np.abs(t - cycle["t"])))
        tk, fov = float(t[k]), float(ego["fov_end"][k])
        fov_max = max(fov_max, fov)
        p, v = ego["p"][k], ego["v"][k]
        stop_t = v / -a_ego
        tau = np.append(np.arange(0.0, stop_t, step), stop_t)
        pe = _brake(p, v, a_ego, tau)
        if pe[-1] > fov_max - gap + TOL:
            problems.append(
                f"t={tk:.2f}: braking stops at {pe[-1]:.4f}, beyond the hidden bound {fov_max:.4f}"
            )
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
            worst = float(np.min(_brake(x, u, a_env, tau) - pe))
            if worst < gap - TOL:
                problems.append(
                    f"t={tk:.2f}: braking would reach {vid} ({how} at {a_env}, gap {worst:.4f} m)"
                )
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
