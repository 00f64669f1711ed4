"""`hopeplan compare`: the paper's experiment, both scenarios × three planners."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from clients.sim.audit import audit_trace
from clients.sim.plots import figure
from clients.sim.scenario import load_scenario
from clients.sim.simulator import finite_json, simulate
from clients.sim.summary import HEADER, summary_line

SCENARIOS = ("crest-free", "crest-hidden")
PLANNERS = ("hope_only", "safety_filter", "contingency")


def compare(out: Path, smoothing: bool = True) -> dict[str, dict[str, dict[str, Any]]]:
    out.mkdir(parents=True, exist_ok=True)
    traces: dict[str, dict[str, dict[str, Any]]] = {}
    rows = []
    total = len(SCENARIOS) * len(PLANNERS)
    for i, name in enumerate(SCENARIOS):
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
            rows.append(summary_line(tr) + f" {tr['summary']['braking_now_violations']:>6}")
    print(HEADER + f" {'unsafe':>6}")
    print("\n".join(rows))
    fig = figure(traces, out / "compare.png")
    summary = {n: {p: traces[n][p]["summary"] for p in PLANNERS} for n in SCENARIOS}
    (out / "summary.json").write_text(
        json.dumps(finite_json(summary), indent=2) + "\n", encoding="utf-8"
    )
    print(f"\nfigure: {fig}   traces and summary.json: {out}/")
    print("unsafe = cycles at which braking now could hit something the ego could know of")
    return traces
