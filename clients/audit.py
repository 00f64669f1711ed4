"""An independent audit of a closed-loop trace: is braking *now* always safe?

At every cycle start, braking at the ego's `a_min` from the ego state must stay behind the
lowest reachable position of every participant the ego could know of at that moment:
- each seen participant braking at the environment's `a_min` from its observed state;
- hidden ones standing at the farthest field-of-view edge seen so far.
Nothing else is assumed about hidden participants. The check samples both braking traces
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


def audit_trace(trace: dict[str, Any], step: float = 1e-3) -> list[str]:
    """Violations of the braking-now invariant, as readable lines (empty: none)."""
    cfg = trace["config"]
    a_ego, a_env = cfg["ego_limits"]["a_min"], cfg["env_limits"]["a_min"]
    gap = cfg["min_gap"]
    ego = trace["ego"]
    t = np.asarray(ego["t"])
    fov_max = np.maximum.accumulate(np.asarray(ego["fov_end"]))
    problems = []
    for cycle in trace["cycles"]:
        k = int(np.argmin(np.abs(t - cycle["t"])))
        p, v = ego["p"][k], ego["v"][k]
        stop_t = v / -a_ego
        tau = np.append(np.arange(0.0, stop_t, step), stop_t)
        pe = _brake(p, v, a_ego, tau)
        if pe[-1] > fov_max[k] - gap + TOL:
            problems.append(f"t={t[k]:.2f}: braking stops at {pe[-1]:.4f}, beyond the hidden "
                            f"bound {fov_max[k]:.4f}")
        for vid, rows in trace["vehicles"].items():
            if not rows["seen"][k]:
                continue
            low = _brake(rows["p"][k], rows["v"][k], a_env, tau)
            worst = float(np.min(low - pe))
            if worst < gap - TOL:
                problems.append(f"t={t[k]:.2f}: braking would reach {vid} braking at "
                                f"{a_env} (gap {worst:.4f} m)")
    return problems


def kinematic_error(trace: dict[str, Any]) -> float:
    """The largest difference [m] between a step's displacement and what the ego's speeds and
    accelerations at its two ends imply, `(v_k + v_k+1) dt / 2 + (a_k - a_k+1) dt² / 12` (exact
    for a cubic `p`; a jump of the acceleration by `Δa` at a sample adds up to `Δa dt² / 3`).

    A trace whose ego stands still for a step while its speed says it moves, or jumps, shows
    here: this is the check that the simulator (or a bridge) follows the plans it reports.
    """
    ego = trace["ego"]
    t, p, v, a = (np.asarray(ego[k], dtype=float) for k in ("t", "p", "v", "a"))
    if t.size < 2:
        return 0.0
    dt = np.diff(t)
    implied = 0.5 * (v[:-1] + v[1:]) * dt + (a[:-1] - a[1:]) * dt * dt / 12.0
    return float(np.max(np.abs(np.diff(p) - implied)))
