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
    fig, axes = plt.subplots(
        2, len(scenarios), figsize=(6 * len(scenarios), 6.5), sharex=True, squeeze=False
    )
    for col, name in enumerate(scenarios):
        ax_v, ax_a = axes[0][col], axes[1][col]
        revealed = False
        for planner, tr in traces[name].items():
            t = tr["ego"]["t"]
            label = planner + (" (collision)" if tr["summary"]["collision"] else "")
            ax_v.plot(t, tr["ego"]["v"], color=COLORS.get(planner), label=label, lw=1.6)
            ax_a.plot(t, tr["ego"]["a"], color=COLORS.get(planner), lw=1.4)
            if tr["summary"]["collision"]:
                ax_v.plot(t[-1], tr["ego"]["v"][-1], "x", color=COLORS.get(planner), ms=10, mew=2.5)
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
            ax_v.text(
                0.98,
                0.97,
                "dashed: hidden vehicle revealed",
                fontsize=8,
                transform=ax_v.transAxes,
                ha="right",
                va="top",
            )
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


def intersection_figure(traces: dict[str, dict[str, dict[str, Any]]], path: Path) -> Path:
    """`traces[scenario][planner]` of scenarios with crossings → per scenario the speed over
    time (a cross where the ego shares a zone with a crossing vehicle, a dot where its rear
    leaves a zone) over how far up each crossing road the ego sees."""
    scenarios = list(traces)
    fig, axes = plt.subplots(
        2, len(scenarios), figsize=(6 * len(scenarios), 6.5), sharex=True, squeeze=False
    )
    styles = ("-", "--", ":", "-.")
    for col, name in enumerate(scenarios):
        ax_v, ax_s = axes[0][col], axes[1][col]
        for planner, tr in traces[name].items():
            t, v = tr["ego"]["t"], tr["ego"]["v"]
            s = tr["summary"]
            color = COLORS.get(planner)
            label = planner + (" (zone conflict)" if s.get("zone_conflict") else "")
            ax_v.plot(t, v, color=color, lw=1.6, label=label)
            if s.get("zone_conflict"):
                ax_v.plot(t[-1], v[-1], "x", color=color, ms=10, mew=2.5)
            for crossed in (s.get("crossed") or {}).values():
                if crossed is not None:
                    k = min(range(len(t)), key=lambda i: abs(t[i] - crossed))
                    ax_v.plot(crossed, v[k], "o", color=color, ms=4)
            for i, (cid, rows) in enumerate(tr.get("crossings", {}).items()):
                ax_s.plot(
                    t,
                    rows["seen"],
                    color=color,
                    ls=styles[i % len(styles)],
                    lw=1.2,
                    label=f"{cid} ({planner})" if planner == "contingency" else None,
                )
        ax_v.set_title(name)
        ax_v.set_ylabel("velocity [m/s]")
        ax_s.set_ylabel("seen up the crossing road [m]")
        ax_s.set_xlabel("time [s]")
        ax_v.text(
            0.98,
            0.03,
            "dot: rear leaves a zone",
            fontsize=8,
            transform=ax_v.transAxes,
            ha="right",
            va="bottom",
        )
        ax_v.legend(loc="lower left", fontsize=8)
        ax_s.legend(loc="upper left", fontsize=8)
        for ax in (ax_v, ax_s):
            ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def trace_figure(trace: dict[str, Any], path: Path) -> Path:
    draw = intersection_figure if trace.get("crossings") else figure
    return draw({trace["scenario"]: {trace["planner"]: trace}}, path)


def sumo_figure(trace: dict[str, Any], path: Path) -> Path:
    """A SUMO run: the ego's speed and acceleration, and its distance to each vehicle ahead in
    its lane with the view's reach, over time."""
    t = trace["ego"]["t"]
    p = trace["ego"]["p"]
    crossings = trace.get("crossings") or {}
    rows = 4 if crossings else 3
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.5 * rows), sharex=True)
    ax_v, ax_a, ax_d = axes[:3]
    if crossings:
        _crossing_panel(axes[3], t, crossings)
    color = COLORS.get(trace["planner"], "tab:blue")
    ax_v.plot(t, trace["ego"]["v"], color=color, lw=1.6, label=trace["planner"])
    ax_a.plot(t, trace["ego"]["a"], color=color, lw=1.2)
    ax_d.plot(
        t,
        [f - pe for f, pe in zip(trace["ego"]["fov_end"], p, strict=True)],
        color="grey",
        ls=":",
        lw=1.2,
        label="view's reach",
    )
    for vid, rows in trace["vehicles"].items():
        gap = [None if x is None else x - pe for x, pe in zip(rows["p"], p, strict=True)]
        ax_d.plot(t, gap, lw=1.0, label=vid)
    gap_cfg = trace["config"]["min_gap"]
    ax_d.axhline(gap_cfg, color="black", lw=0.8, ls="--", label=f"min_gap {gap_cfg:g} m")
    s = trace["summary"]
    ax_v.set_title(
        f"{trace['scenario']} in SUMO · {trace['planner']} · SUMO collisions "
        f"{s['sumo']['collisions']} · fallbacks {s['fallbacks']}"
    )
    ax_v.set_ylabel("speed [m/s]")
    ax_a.set_ylabel("acceleration [m/s²]")
    ax_d.set_ylabel("distance ahead [m]")
    axes[-1].set_xlabel("simulation time [s]")
    reach = max((f - pe for f, pe in zip(trace["ego"]["fov_end"], p, strict=True)), default=0)
    ax_d.set_ylim(0, max(2.5 * reach, 10.0))  # what is near the ego, not the whole road
    handles, labels = ax_d.get_legend_handles_labels()
    if len(labels) > 8:  # busy traffic: the view, the gap and the first few
        handles, labels = handles[:7], labels[:7]
    ax_d.legend(handles, labels, fontsize=7, loc="upper right", ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _crossing_panel(ax: Any, t: list[float], crossings: dict[str, Any]) -> None:
    """How far up each crossing road the ego sees (dotted) and each crossing vehicle's
    distance to its zone while it approaches (solid where seen, thin where hidden)."""
    for i, (cid, rows) in enumerate(crossings.items()):
        color = f"C{i}"
        ax.plot(t, rows["seen"], color=color, ls=":", lw=1.4, label=f"{cid}: seen")
        for vid, vr in rows["vehicles"].items():
            d = [x if x is not None and x >= 0.0 else None for x in vr["d"]]
            seen = [x if s else None for x, s in zip(d, vr["seen"], strict=True)]
            ax.plot(t, d, color=color, lw=0.5, alpha=0.5)
            ax.plot(t, seen, color=color, lw=1.3, label=vid)
    ax.set_ylabel("up the crossing roads [m]")
    top = max((max(r["seen"]) for r in crossings.values() if r["seen"]), default=50.0)
    ax.set_ylim(0, min(top * 1.1, 200.0))
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles[:10], labels[:10], fontsize=7, loc="upper left", ncol=2)
