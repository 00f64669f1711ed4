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
        revealed = False
        for planner, tr in traces[name].items():
            t = tr["ego"]["t"]
            label = planner + (" (collision)" if tr["summary"]["collision"] else "")
            ax_v.plot(t, tr["ego"]["v"], color=COLORS.get(planner), label=label, lw=1.6)
            ax_a.plot(t, tr["ego"]["a"], color=COLORS.get(planner), lw=1.4)
            if tr["summary"]["collision"]:
                ax_v.plot(t[-1], tr["ego"]["v"][-1], "x", color=COLORS.get(planner), ms=10,
                          mew=2.5)
            reveal = reveal_time(tr)
            if reveal is not None:  # each planner sees the hidden vehicle at its own time
                revealed = True
                for ax in (ax_v, ax_a):
                    ax.axvline(reveal, color=COLORS.get(planner), ls="--", lw=0.9)
        ax_v.axhline(V_STAR, color="grey", ls=":", lw=1)
        ax_v.text(0.1, V_STAR + 0.2, "v* ≈ 11.29 m/s", color="grey", fontsize=8)
        for ax in (ax_v, ax_a):
            ax.grid(alpha=0.3)
        if revealed:
            ax_v.text(0.98, 0.97, "dashed: hidden vehicle revealed", fontsize=8,
                      transform=ax_v.transAxes, ha="right", va="top")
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
