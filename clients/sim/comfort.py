"""Executed comfort with and without smoothing, over the sweep's randomized families.

What the user feels is the executed trajectory — the first cycle of every plan, one after
another — not each plan's own jerk. For every scenario the same closed loop is run twice,
smoothing on and off, and the executed jerk (the trace's `ego.j`, the step-to-step change of
the executed acceleration) is measured:

- `∫j²` over the whole run [m²/s⁵];
- outside the cycles that brake at the limit (a step of the cycle starts or ends at `a_min`,
  where comfort gives way to safety): the 95th percentile of `|j|` and the share of time with
  `|j|` above nuPlan's comfort bound of 4.13 m/s³;
- the share of the nominal cycles whose plan was served smoothed (the rest served the branch:
  the QP infeasible, or its solution refused by the re-verification).

`python -m clients.sim.comfort --runs 100 --seed 11` prints per family and over all: the
medians with and without smoothing, in how many scenarios smoothing lowered `∫j²`, and the
mean smoothed share.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from clients.sim.simulator import simulate
from clients.sim.sweep import FAMILIES, add_campaign_args, campaign_families

COMFORT_JERK = 4.13  # [m/s³] nuPlan's comfort bound on |jerk|
AT_LIMIT = 1e-3  # [m/s²] an acceleration this close to a_min is braking at the limit


@dataclass(frozen=True, slots=True)
class Comfort:
    """Executed comfort of one closed loop (see the module doc)."""

    jerk_cost: float  # ∫ j² dt over the run [m²/s⁵]
    jerk_p95: float  # 95th percentile of |j| outside limit-braking cycles [m/s³]
    above_share: float  # share of that time with |j| > COMFORT_JERK
    limit_share: float  # share of the run's time in cycles that brake at the limit
    smoothed_share: float  # share of the nominal cycles served smoothed


def comfort(trace: dict[str, Any]) -> Comfort:
    """The executed comfort of a trace (its `ego.a`, `ego.j` and cycle starts)."""
    t = np.asarray(trace["ego"]["t"], dtype=float)
    a = np.asarray(trace["ego"]["a"], dtype=float)
    j = np.asarray(trace["ego"]["j"], dtype=float)
    nominal = [c for c in trace["cycles"] if c["status"] == "nominal"]
    smoothed = sum(c["smoothed"] for c in nominal) / len(nominal) if nominal else 0.0
    if t.size < 2:
        return Comfort(0.0, 0.0, 0.0, 0.0, smoothed)
    dt = float(t[1] - t[0])
    a_min = float(trace["config"]["ego_limits"]["a_min"])
    # Step k (from sample k-1 to k) is executed by the cycle whose plan holds at t[k-1]; a
    # cycle brakes at the limit if any of its steps starts or ends at a_min.
    starts = np.asarray([c["t"] for c in trace["cycles"]], dtype=float)
    cycle = np.maximum(np.searchsorted(starts, t[:-1] + 1e-9, side="right") - 1, 0)
    at_step = np.minimum(a[:-1], a[1:]) <= a_min + AT_LIMIT
    at_limit = np.zeros(max(starts.size, 1), dtype=bool)
    np.logical_or.at(at_limit, cycle, at_step)
    keep = ~at_limit[cycle]
    jj = np.abs(j[1:])
    kept = jj[keep]
    return Comfort(
        jerk_cost=float(np.sum(j[1:] ** 2) * dt),
        jerk_p95=float(np.percentile(kept, 95)) if kept.size else 0.0,
        above_share=float(np.mean(kept > COMFORT_JERK)) if kept.size else 0.0,
        limit_share=float(np.mean(~keep)),
        smoothed_share=smoothed,
    )


def run(
    runs: int, seed: int, families: list[str], planner: str = "contingency"
) -> dict[str, list[tuple[Comfort, Comfort]]]:
    """Per family, `(with, without)` smoothing for each of the scenarios drawn."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[tuple[Comfort, Comfort]]] = {f: [] for f in families}
    t0 = time.time()
    for i in range(runs):
        family = families[i % len(families)]
        sc = FAMILIES[family](rng)
        on = comfort(simulate(sc, planner, smoothing=True))
        off = comfort(simulate(sc, planner, smoothing=False))
        out[family].append((on, off))
        if (i + 1) % 10 == 0 or i + 1 == runs:
            print(
                f"\r{i + 1}/{runs} scenarios, {time.time() - t0:.0f} s",
                end="",
                file=sys.stderr,
                flush=True,
            )
    print(file=sys.stderr)
    return out


def report(results: dict[str, list[tuple[Comfort, Comfort]]]) -> list[str]:
    """The table `main` prints: per family and over all."""
    lines = [
        f"{'family':8s} {'runs':>4s}   {'median ∫j²':>17s}   {'p95 |j| (m/s³)':>15s}   "
        f"{'time |j|>4.13':>15s}   {'∫j² lower':>9s}   {'smoothed':>8s}",
        f"{'':8s} {'':4s}   {'with':>8s} {'without':>8s}   {'with':>7s} {'without':>7s}   "
        f"{'with':>7s} {'without':>7s}   {'with':>9s}   {'nominal':>8s}",
    ]
    groups = {**results, "all": [r for rs in results.values() for r in rs]}
    for name, rs in groups.items():
        if not rs:
            continue
        on = [r[0] for r in rs]
        off = [r[1] for r in rs]

        def med(cs: list[Comfort], field: str) -> float:
            return float(np.median([getattr(c, field) for c in cs]))

        lower = sum(a.jerk_cost < b.jerk_cost for a, b in rs)
        lines.append(
            f"{name:8s} {len(rs):4d}   {med(on, 'jerk_cost'):8.1f} {med(off, 'jerk_cost'):8.1f}   "
            f"{med(on, 'jerk_p95'):7.2f} {med(off, 'jerk_p95'):7.2f}   "
            f"{100 * med(on, 'above_share'):6.1f}% {100 * med(off, 'above_share'):6.1f}%   "
            f"{lower:4d}/{len(rs):<4d}   "
            f"{100 * np.mean([c.smoothed_share for c in on]):7.1f}%"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m clients.sim.comfort",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_campaign_args(ap, runs=100, seed=11)
    ap.add_argument("--planner", choices=("safety_filter", "contingency"), default="contingency")
    args = ap.parse_args(argv)
    families = campaign_families(ap, args)
    for line in report(run(args.runs, args.seed, families, args.planner)):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
