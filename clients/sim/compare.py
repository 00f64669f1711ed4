"""`hopeplan compare`: the paper's experiment (both crest scenarios × three planners), then the
occluded intersection (docs/PLANNER.md §8: both junction scenarios × three planners), each with
its table and figure."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from clients.sim.audit import audit_trace
from clients.sim.plots import figure, intersection_figure
from clients.sim.scenario import load_scenario
from clients.sim.simulator import finite_json, simulate
from clients.sim.summary import HEADER, summary_line

SCENARIOS = ("crest-free", "crest-hidden")
INTERSECTIONS = ("intersection-free", "intersection-hidden")
PLANNERS = ("hope_only", "safety_filter", "contingency")


def compare(out: Path, smoothing: bool = True) -> dict[str, dict[str, dict[str, Any]]]:
    """Both experiments; returns `traces[scenario][planner]` of all four scenarios."""
    traces = _experiment(out, SCENARIOS, "compare.png", smoothing)
    print()
    junction = _experiment(out, INTERSECTIONS, "intersection.png", smoothing)
    return {**traces, **junction}


def _experiment(
    out: Path, scenarios: tuple[str, ...], picture: str, smoothing: bool
) -> dict[str, dict[str, dict[str, Any]]]:
    out.mkdir(parents=True, exist_ok=True)
    traces: dict[str, dict[str, dict[str, Any]]] = {}
    rows = []
    total = len(scenarios) * len(PLANNERS)
    crossing = scenarios == INTERSECTIONS
    for i, name in enumerate(scenarios):
        traces[name] = {}
        for k, planner in enumerate(PLANNERS):
            print(
                f"[{i * len(PLANNERS) + k + 1}/{total}] {name} · {planner} …",
                file=sys.stderr,
                flush=True,
            )
            tr = simulate(load_scenario(name), planner, smoothing=smoothing)
            tr["summary"]["braking_now_violations"] = len(audit_trace(tr))
            traces[name][planner] = tr
            (out / f"{name}.{planner}.json").write_text(
                json.dumps(finite_json(tr)) + "\n", encoding="utf-8"
            )
            line = summary_line(tr)
            if crossing:
                line += " " + crossing_columns(tr)
            rows.append(line + f" {tr['summary']['braking_now_violations']:>6}")
    print(HEADER + (" " + CROSSING_HEADER if crossing else "") + f" {'unsafe':>6}")
    print("\n".join(rows))
    fig = (intersection_figure if crossing else figure)(traces, out / picture)
    summary = {n: {p: traces[n][p]["summary"] for p in PLANNERS} for n in scenarios}
    name = "intersection-summary.json" if crossing else "summary.json"
    (out / name).write_text(json.dumps(finite_json(summary), indent=2) + "\n", encoding="utf-8")
    print(f"\nfigure: {fig}   traces and {name}: {out}/")
    if crossing:
        print(
            "unsafe = cycles at which neither braking nor clearing a zone is safe against "
            "everything the ego could know of; crossed = when the rear left the last zone"
        )
    else:
        print("unsafe = cycles at which braking now could hit something the ego could know of")
    return traces


CROSSING_HEADER = f"{'conflict':<8} {'crossed':>7}"


def crossing_columns(trace: dict[str, Any]) -> str:
    """Whether the ego shared a zone with a crossing vehicle, and when its rear left the last
    zone (`-`: it did not)."""
    s = trace["summary"]
    times = list((s.get("crossed") or {}).values())
    last = None if not times or any(x is None for x in times) else max(times)
    return f"{'yes' if s.get('zone_conflict') else 'no':<8} " + (
        f"{'-':>7}" if last is None else f"{last:>7.2f}"
    )
