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
