"""A campaign's report (`hopeplan sweep --report DIR`): the runs that did not pass first, each
with the command that replays it, then a table per family and planner, and a figure."""

from __future__ import annotations

import json
import shlex
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from clients.sim.campaign import (
    CAMPAIGN_FILE,
    SCENARIO_DIR,
    duration_text,
    read_rows,
    scenario_file,
)
from clients.sim.errors import ScenarioError

SHOWN_FAILURES = 20
COLUMNS = (
    ("family", "{:<12}"),
    ("planner", "{:<13}"),
    ("runs", "{:>6}"),
    ("passed", "{:>6}"),
    ("coll", "{:>5}"),
    ("unsafe", "{:>6}"),
    ("gap_min", "{:>8}"),
    ("a_min", "{:>6}"),
    ("∫j²_med", "{:>8}"),
    ("v_mean", "{:>6}"),
    ("fallb", "{:>6}"),
    ("intv", "{:>5}"),
    ("p50_ms", "{:>6}"),
    ("p99_ms", "{:>6}"),
)


def load(out: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    meta_path = out / CAMPAIGN_FILE
    if not meta_path.exists():
        raise ScenarioError(f"{out}: no campaign here ({CAMPAIGN_FILE} is missing)")
    return json.loads(meta_path.read_text(encoding="utf-8")), read_rows(out)


def _fmt(value: float | None, spec: str = "{:.2f}") -> str:
    return "-" if value is None else spec.format(value)


def table(rows: list[dict[str, Any]]) -> list[str]:
    """One line per family × planner: runs, passed, collisions (a zone shared with a crossing
    vehicle counts as one), runs the audit flagged, the smallest gap and acceleration, the
    median ∫j², mean speed, fallbacks and interventions in all, and plan time (the median of
    the runs' p50 and the largest of their p99)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["family"], r["planner"])].append(r)
    head = " ".join(fmt.format(name) for name, fmt in COLUMNS)
    lines = [head]
    for (family, planner), rs in sorted(groups.items()):
        ran = [r for r in rs if r["result"] in ("passed", "failed")]

        def values(name: str, rs: list[dict[str, Any]] = ran) -> list[float]:
            return [r[name] for r in rs if r.get(name) is not None]

        cells = [
            family,
            planner,
            str(len(rs)),
            str(sum(r["result"] == "passed" for r in rs)),
            str(sum(bool(r.get("collision")) or bool(r.get("zone_conflict")) for r in ran)),
            str(sum(bool(r.get("audit_violations")) for r in ran)),
            _fmt(min(values("min_gap"), default=None)),
            _fmt(min(values("min_a"), default=None)),
            _fmt(float(np.median(values("jerk_cost"))) if values("jerk_cost") else None, "{:.1f}"),
            _fmt(float(np.mean(values("mean_v"))) if values("mean_v") else None),
            str(int(sum(values("fallbacks")))),
            str(int(sum(values("interventions")))),
            _fmt(float(np.median(values("plan_ms_p50"))) if values("plan_ms_p50") else None),
            _fmt(max(values("plan_ms_p99"), default=None)),
        ]
        lines.append(" ".join(fmt.format(c) for c, (_, fmt) in zip(cells, COLUMNS, strict=True)))
    return lines


def failures(out: Path, rows: list[dict[str, Any]]) -> list[str]:
    bad = sorted((r for r in rows if r["result"] != "passed"), key=lambda r: r["index"])
    lines = []
    for r in bad[:SHOWN_FAILURES]:
        scenario = out / SCENARIO_DIR / scenario_file(r)
        lines.append(
            f"run {r['index']} ({r['family']}, {r['planner']}, seed {r['seed']}): "
            f"{r['result']}: {(r.get('problems') or ['?'])[0]}"
        )
        smoothing = "" if r.get("smoothing", True) else " --no-smoothing"
        lines.append(
            f"  replay: hopeplan simulate {shlex.quote(str(scenario))} "
            f"--planner {r['planner']}{smoothing}"
        )
    if len(bad) > SHOWN_FAILURES:
        lines.append(f"... and {len(bad) - SHOWN_FAILURES} more (result != passed in the runs)")
    return lines


def report(out: Path) -> tuple[str, int]:
    """The report's text and how many runs did not pass."""
    meta, rows = load(out)
    bad = sum(r["result"] != "passed" for r in rows)
    seconds = sum(r.get("seconds") or 0.0 for r in rows)
    lines = [
        f"campaign {out}: seed {meta['seed']}, {meta['runs']} scenarios of "
        f"{', '.join(meta['families'])} × {', '.join(meta['planners'])}"
        f"{'' if meta.get('smoothing', True) else ', no smoothing'}",
        f"{len(rows)} runs recorded, {len(rows) - bad} passed, {bad} did not "
        f"({duration_text(seconds)} of closed loops, summed over the workers)",
    ]
    if bad:
        lines += ["", "Not passed:", *failures(out, rows)]
    lines += ["", *table(rows)]
    return "\n".join(lines), bad


def plot(out: Path, path: Path) -> None:
    """Per family: each run's smallest gap over its mean speed, by planner; runs that did not
    pass are marked with a cross."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, rows = load(out)
    families = sorted({r["family"] for r in rows})
    planners = sorted({r["planner"] for r in rows})
    colours = {"contingency": "tab:blue", "safety_filter": "tab:orange", "hope_only": "tab:red"}
    fig, axes = plt.subplots(
        1, max(len(families), 1), figsize=(4 * max(len(families), 1), 3.6), squeeze=False
    )
    for ax, family in zip(axes[0], families, strict=False):
        for planner in planners:
            rs = [
                r
                for r in rows
                if r["family"] == family
                and r["planner"] == planner
                and r.get("min_gap") is not None
                and r.get("mean_v") is not None
            ]
            ok = [r for r in rs if r["result"] == "passed"]
            ax.scatter(
                [r["mean_v"] for r in ok],
                [r["min_gap"] for r in ok],
                s=6,
                alpha=0.5,
                color=colours.get(planner),
                label=f"{planner} ({len(rs)})",
            )
            bad = [r for r in rs if r["result"] != "passed"]
            if bad:
                ax.scatter(
                    [r["mean_v"] for r in bad],
                    [r["min_gap"] for r in bad],
                    marker="x",
                    s=40,
                    color="black",
                    label=f"{planner}: not passed ({len(bad)})",
                )
        ax.axhline(0.0, color="red", lw=0.8)
        ax.set_title(family)
        ax.set_xlabel("mean speed [m/s]")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
    axes[0][0].set_ylabel("smallest gap to any vehicle [m]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
