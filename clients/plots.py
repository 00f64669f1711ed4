"""The paper's result figure: velocity and acceleration over time, three planners, two scenarios."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

COLORS = {"hope_only": "tab:red", "safety_filter": "tab:orange", "contingency": "tab:blue"}
V_STAR = 11.29  # fastest always-safe speed with 15 m sight, t_p = 0.2 s, a_min = -5 (PLANNER §6)


def reveal_time(trace: dict[str, Any]) -> float | None:
    """First time a vehicle that started unseen comes into view."""
    times = trace["ego"]["t"]
    first = None
    for rows in trace["vehicles"].values():
        seen = rows["seen"]
        if seen and not seen[0] and any(seen):
            t = times[seen.index(True)]
            first = t if first is None else min(first, t)
    return first


def figure(traces: dict[str, dict[str, dict[str, Any]]], path: Path) -> Path:
    """`traces[scenario][planner]` → a 2×N grid (velocity over acceleration per scenario)."""
    scenarios = list(traces)
    fig, axes = plt.subplots(2, len(scenarios), figsize=(6 * len(scenarios), 6.5), sharex=True,
                             squeeze=False)
    for col, name in enumerate(scenarios):
        ax_v, ax_a = axes[0][col], axes[1][col]
        reveal = None
        for planner, tr in traces[name].items():
            t = tr["ego"]["t"]
            label = planner + (" (collision)" if tr["summary"]["collision"] else "")
            ax_v.plot(t, tr["ego"]["v"], color=COLORS.get(planner), label=label, lw=1.6)
            ax_a.plot(t, tr["ego"]["a"], color=COLORS.get(planner), lw=1.4)
            if tr["summary"]["collision"]:
                ax_v.plot(t[-1], tr["ego"]["v"][-1], "x", color=COLORS.get(planner), ms=10,
                          mew=2.5)
            reveal = reveal if reveal is not None else reveal_time(tr)
        ax_v.axhline(V_STAR, color="grey", ls=":", lw=1)
        ax_v.text(0.1, V_STAR + 0.2, "v* ≈ 11.29 m/s", color="grey", fontsize=8)
        for ax in (ax_v, ax_a):
            if reveal is not None:
                ax.axvline(reveal, color="k", ls="--", lw=1)
            ax.grid(alpha=0.3)
        if reveal is not None:
            ax_v.text(reveal + 0.1, 1.0, "hidden vehicle revealed", fontsize=8)
        ax_v.set_title(name)
        ax_v.set_ylabel("velocity [m/s]")
        ax_a.set_ylabel("acceleration [m/s²]")
        ax_a.set_xlabel("time [s]")
        ax_v.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def trace_figure(trace: dict[str, Any], path: Path) -> Path:
    return figure({trace["scenario"]: {trace["planner"]: trace}}, path)
