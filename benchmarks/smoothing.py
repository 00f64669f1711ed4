"""Benchmark of the smoothing QP: solve time, share served, and the jerk it removes.

The states are the planning cycles of closed-loop runs of both paper scenarios with every
planner variant (smoothing on). Each run's observations are replayed in order through a fresh
planner, so the QP sees the same sequence (and warm starts) as in the closed loop. Figures:

- QP solve time (`smoothing.solve_ms`, wall clock: OSQP's stage and DAQP's exact step)
  p50/p99, and the CPU time smoothing adds to a plan (the same
  state planned without smoothing subtracted; not inflated by other processes on the machine);
- the same solve time, per state the best of `--repeats` replays (default 3): on a shared
  machine the single run's tail is partly other processes' time;
- share of nominal cycles whose smoothed plan was served;
- `∫ j²` of the served trajectory (`Trajectory.jerk_cost`, jumps included) against the
  branch's: the median over the states of the relative reduction — over all states with any
  jerk, and over those whose branch's `∫ j²` is not negligible (cruising branches with `∫ j²`
  of 1e-6 make the ratio meaningless) — and the reduction of the summed `∫ j²`. The branch is
  measured twice: as the planner samples it, and sampled with right limits at level joints
  (robust to a float rounding of joint times that once read a spurious `a = 0` sample there).

Benchmarks print figures; they are not timed tests.
"""

from __future__ import annotations

import argparse
import gc
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from clients.sim.scenario import load_scenario
from clients.sim.simulator import simulate
from clients.sim.transport import observation_from_dict
from planner import Planner, PlannerConfig, Trajectory, visibility_from_dict
from planner.planners import output_times
from planner.smoothing import EXACT_STEPS

SCENARIOS = ("crest-free", "crest-hidden")
SIGNIFICANT_JERK = 1e-2  # [m²/s⁵] ∫j² over the horizon below which a branch counts as jerk-free
PLANNERS = ("hope_only", "safety_filter", "contingency")


def _reduction(served: float, branch: float) -> float | None:
    """Relative `∫ j²` reduction; None where the branch has (numerically) no jerk."""
    if branch <= 1e-9:
        return None
    return 1.0 - served / branch


def _states(scenario: str, planner: str) -> tuple[Any, list[dict[str, Any]]]:
    sc = load_scenario(scenario)
    trace = simulate(sc, planner, smoothing=True, record_observations=True)
    return sc, trace["cycles"]


def _planner(sc: Any, variant: str, smoothing: bool) -> Planner:
    return Planner(
        PlannerConfig.from_dict(sc.planner_config()),
        visibility_from_dict(sc.visibility),
        variant,
        smoothing=smoothing,
    )


def _inputs(cyc: dict[str, Any]) -> tuple[Any, float]:
    """A recorded cycle's observation and hidden lower bound, as the planner takes them."""
    lower = np.inf if cyc["hidden_lower"] is None else float(cyc["hidden_lower"])
    return observation_from_dict(cyc["observation"]), lower


def best_of(
    loops: list[tuple[Any, str, list[dict[str, Any]]]],
    more: int,
    best: dict[tuple[int, int], float],
) -> np.ndarray:
    """Per nominal state `(loop, cycle)`, the least `solve_ms` of `best` (a first replay's)
    and of `more` further replays of every loop (each through a fresh planner, so warm starts
    are as in the loop): the solve's own cost, with what other processes on the machine add
    to a single run mostly removed."""
    best = dict(best)
    for _ in range(more):
        for li, (sc, variant, cycles) in enumerate(loops):
            planner = _planner(sc, variant, smoothing=True)
            for ci, cyc in enumerate(cycles):
                plan = planner.plan(*_inputs(cyc))
                ms = plan.smoothing["solve_ms"]
                if plan.status == "nominal" and ms > 0:
                    best[(li, ci)] = min(best.get((li, ci), math.inf), ms)
    return np.array(sorted(best.values()))


def run(
    report: Callable[[str], None] = print, quick: bool = False, repeats: int = 3
) -> dict[str, Any]:
    """Replay the closed-loop states of both scenarios; print and return the figures."""
    planners = ("contingency",) if quick else PLANNERS
    rows: list[dict[str, Any]] = []
    loops: list[tuple[Any, str, list[dict[str, Any]]]] = []
    first: dict[tuple[int, int], float] = {}
    for name in SCENARIOS:
        for variant in planners:
            sc, cycles = _states(name, variant)
            loops.append((sc, variant, cycles))
    # All loops are recorded before any replay, and collected once: the traces then sit in
    # the oldest generation, out of the young collections a replay triggers (recorded
    # between replays, they were rescanned by those: up to 3.5 ms each, inside timed solves).
    gc.collect()
    for li, (sc, variant, cycles) in enumerate(loops):
        name = sc.name
        planner = _planner(sc, variant, smoothing=True)
        plain = _planner(sc, variant, smoothing=False)
        cfg = planner.config
        times = output_times(cfg)
        for ci, cyc in enumerate(cycles):
            obs, lower = _inputs(cyc)
            c0 = time.process_time()
            plain.plan(obs, lower)
            c1 = time.process_time()
            t0 = time.perf_counter()
            plan = planner.plan(obs, lower)
            plan_ms = (time.perf_counter() - t0) * 1e3
            added_cpu_ms = (time.process_time() - c1 - (c1 - c0)) * 1e3
            sm = plan.smoothing
            if plan.status == "nominal" and sm["solve_ms"] > 0:
                first[(li, ci)] = sm["solve_ms"]
            row: dict[str, Any] = {
                "scenario": name,
                "planner": variant,
                "status": str(plan.status),
                "plan_ms": plan_ms,
                "added_cpu_ms": added_cpu_ms,
                "applied": sm["applied"],
                "qp_status": sm["status"],
                "solve_ms": sm["solve_ms"],
                "reason": sm["reason"],
            }
            if plan.branch is not None:
                p, v, a = plan.branch.sample(times)
                j_branch = Trajectory.from_samples(cfg.dt_out, times, p, v, a).jerk_cost()
                p, v, a = plan.branch.sample(times, joints="right")
                j_robust = Trajectory.from_samples(cfg.dt_out, times, p, v, a).jerk_cost()
                j_served = plan.trajectory.jerk_cost()
                row.update(j_branch=j_branch, j_branch_robust=j_robust, j_served=j_served)
            rows.append(row)
    nominal = [r for r in rows if r["status"] == "nominal"]
    solved = [r["solve_ms"] for r in nominal if r["solve_ms"] > 0]
    share = float(np.mean([r["applied"] for r in nominal])) if nominal else 0.0
    red = [x for r in nominal if (x := _reduction(r["j_served"], r["j_branch"])) is not None]
    red_rob = [
        x for r in nominal if (x := _reduction(r["j_served"], r["j_branch_robust"])) is not None
    ]
    # States whose branch is practically jerk-free (cruising) make the ratio meaningless.
    sig = [r for r in nominal if r["j_branch"] >= SIGNIFICANT_JERK]
    red_sig = [1.0 - r["j_served"] / r["j_branch"] for r in sig]
    total = sum(r["j_branch"] for r in nominal)
    total_red = 1.0 - sum(r["j_served"] for r in nominal) / total if total > 0 else None
    reasons: dict[str, int] = {}
    for r in nominal:
        if not r["applied"]:
            key = r["reason"] or r["qp_status"]
            reasons[key] = reasons.get(key, 0) + 1
    out: dict[str, Any] = {
        "states": len(rows),
        "nominal": len(nominal),
        "solve_ms_p50": float(np.percentile(solved, 50)) if solved else None,
        "solve_ms_p99": float(np.percentile(solved, 99)) if solved else None,
        "solve_ms_max": float(np.max(solved)) if solved else None,
        "plan_ms_p50": float(np.percentile([r["plan_ms"] for r in rows], 50)),
        "added_cpu_ms_p50": float(np.percentile([r["added_cpu_ms"] for r in nominal], 50)),
        "added_cpu_ms_p99": float(np.percentile([r["added_cpu_ms"] for r in nominal], 99)),
        "served_share": share,
        "jerk_reduction_median": float(np.median(red)) if red else None,
        "jerk_reduction_median_robust_branch": float(np.median(red_rob)) if red_rob else None,
        "jerk_reduction_median_significant": float(np.median(red_sig)) if red_sig else None,
        "jerk_states_significant": len(red_sig),
        "jerk_reduction_total": total_red,
        "jerk_states": len(red),
        "jerk_states_robust": len(red_rob),
        "not_served": reasons,
    }
    report(
        f"smoothing QP over {out['states']} states ({out['nominal']} nominal) of "
        f"{', '.join(SCENARIOS)} x {', '.join(planners)}"
    )
    report(
        f"  QP solve time      p50 {out['solve_ms_p50']:.3f} ms   p99 "
        f"{out['solve_ms_p99']:.3f} ms   max {out['solve_ms_max']:.3f} ms"
    )
    if repeats > 1:
        best = best_of(loops, repeats - 1, first)
        out["solve_ms_best_p50"] = float(np.percentile(best, 50))
        out["solve_ms_best_p99"] = float(np.percentile(best, 99))
        report(
            f"  QP solve time, per state the best of {repeats} replays: p50 "
            f"{out['solve_ms_best_p50']:.3f} ms   p99 {out['solve_ms_best_p99']:.3f} ms"
        )
    report(
        f"  plan time (total)  p50 {out['plan_ms_p50']:.2f} ms;   CPU time smoothing adds to a "
        f"plan (reference, bounds, QP, checks) p50 {out['added_cpu_ms_p50']:.2f} ms   p99 "
        f"{out['added_cpu_ms_p99']:.2f} ms"
    )
    report(f"  smoothed plan served in {100 * share:.1f} % of nominal cycles")
    if red:
        med = out["jerk_reduction_median"]
        report(
            f"  ∫j² reduction, median over {len(red)} states: {100 * med:.1f} %"
            f" (against the branch as sampled), "
            f"{100 * out['jerk_reduction_median_robust_branch']:.1f} % over {len(red_rob)}"
            " states (against the branch sampled with right limits at joints)"
        )
    if red_sig:
        report(
            f"  ∫j² reduction, median over the {len(red_sig)} states whose branch has "
            f"∫j² ≥ {SIGNIFICANT_JERK:g} m²/s⁵: "
            f"{100 * out['jerk_reduction_median_significant']:.1f} %;   of the summed ∫j² "
            f"over all nominal states: {100 * (total_red or 0.0):.1f} %"
        )
    for why, count in sorted(reasons.items(), key=lambda kv: -kv[1]):
        report(f"  not served ({count}): {why}")
    return out


class _Probe:
    """Wraps a smoother's solve to record, per solved QP, how far its point is beyond the
    QP's bounds (every row, in deviation units) and its cost (for optimality across steps)."""

    def __init__(self, sm: Any) -> None:
        self.sm = sm
        self.inner = sm.solver._solve_working_set
        self.last: tuple[float, float] | None = None
        full = sm.model.P + sm.model.P.T - sp.diags(sm.model.P.diagonal())
        self.full = full

    def __call__(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, *rest: Any) -> Any:
        sol, working = self.inner(q, lo, hi, *rest)
        self.last = None
        if sol.x is not None:
            z = self.sm.model.A @ sol.x
            beyond = float(max(0.0, np.max(z - hi), np.max(lo - z)))
            self.last = (beyond, float(0.5 * sol.x @ (self.full @ sol.x) + q @ sol.x))
        return sol, working


def compare_exact_steps(
    steps: tuple[str, ...], report: Callable[[str], None] = print, quick: bool = False
) -> dict[str, dict[str, Any]]:
    """The exact final steps side by side, in one run, on the same states: every step's
    planner replays the same recorded observations (its own warm starts, as in the loop)."""
    planners = ("contingency",) if quick else PLANNERS
    loops = []
    for name in SCENARIOS:
        for variant in planners:
            sc, cycles = _states(name, variant)
            loops.append((sc, variant, cycles))
    gc.collect()
    per: dict[str, dict[tuple[int, int], dict[str, Any]]] = {s: {} for s in steps}
    for li, (sc, variant, cycles) in enumerate(loops):
        planners_by_step: dict[str, tuple[Planner, _Probe]] = {}
        for step in steps:
            planner = _planner(sc, variant, smoothing=True)
            sm = planner._smoother
            assert sm is not None
            sm.solver.exact_step = step
            probe = _Probe(sm)
            setattr(sm.solver, "_solve_working_set", probe)  # noqa: B010 (instrumentation)
            planners_by_step[step] = (planner, probe)
        times = output_times(planners_by_step[steps[0]][0].config)
        for ci, cyc in enumerate(cycles):
            obs, lower = _inputs(cyc)
            for step in steps:  # interleaved: the machine's load falls on every step alike
                planner, probe = planners_by_step[step]
                plan = planner.plan(obs, lower)
                if plan.status != "nominal" or plan.branch is None:
                    continue
                p, v, a = plan.branch.sample(times, joints="right")
                j_branch = Trajectory.from_samples(
                    planner.config.dt_out, times, p, v, a
                ).jerk_cost()
                per[step][(li, ci)] = {
                    "applied": plan.smoothing["applied"],
                    "status": plan.smoothing["status"],
                    "reason": plan.smoothing["reason"],
                    "solve_ms": plan.smoothing["solve_ms"],
                    "beyond": None if probe.last is None else probe.last[0],
                    "cost": None if probe.last is None else probe.last[1],
                    "j_branch": j_branch,
                    "j_served": plan.trajectory.jerk_cost(),
                }
    states = sorted(set.intersection(*(set(d) for d in per.values())))
    best_cost = {
        k: min((c for s in steps if (c := per[s][k]["cost"]) is not None), default=None)
        for k in states
    }
    out: dict[str, dict[str, Any]] = {}
    report(
        f"exact final steps over the same {len(states)} nominal states of "
        f"{', '.join(SCENARIOS)} x {', '.join(planners)}"
    )
    report(
        f"  {'step':12s} {'solve p50':>10s} {'p99':>8s} {'served':>8s} {'solved':>7s} "
        f"{'beyond max':>11s} {'cost>best max':>14s} {'∫j² red. med':>13s}"
    )
    for step in steps:
        rows = [per[step][k] for k in states]
        ms = np.array([r["solve_ms"] for r in rows if r["solve_ms"] > 0])
        solved = [r for r in rows if r["beyond"] is not None]
        worse = [
            r["cost"] - best_cost[k]
            for k, r in zip(states, rows, strict=True)
            if r["cost"] is not None and best_cost[k] is not None
        ]
        red = [x for r in rows if (x := _reduction(r["j_served"], r["j_branch"])) is not None]
        fig: dict[str, Any] = {
            "solve_ms_p50": float(np.percentile(ms, 50)),
            "solve_ms_p99": float(np.percentile(ms, 99)),
            "served_share": float(np.mean([r["applied"] for r in rows])),
            "solved_share": len(solved) / len(rows),
            "beyond_max": max((r["beyond"] for r in solved), default=0.0),
            "cost_above_best_max": max(worse, default=0.0),
            "jerk_reduction_median": float(np.median(red)) if red else None,
            "not_served": {},
        }
        for r in rows:
            if not r["applied"]:
                why = r["reason"] or r["status"]
                fig["not_served"][why] = fig["not_served"].get(why, 0) + 1
        out[step] = fig
        report(
            f"  {step:12s} {fig['solve_ms_p50']:8.3f} ms {fig['solve_ms_p99']:5.3f} ms "
            f"{100 * fig['served_share']:7.1f}% {100 * fig['solved_share']:6.1f}% "
            f"{fig['beyond_max']:11.1e} {fig['cost_above_best_max']:14.1e} "
            f"{100 * (fig['jerk_reduction_median'] or 0.0):12.1f}%"
        )
    for step in steps:
        for why, n in sorted(out[step]["not_served"].items(), key=lambda kv: -kv[1]):
            report(f"  {step}: not served ({n}): {why}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the contingency planner only")
    ap.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="replays for the per-state best solve time (1: none; default 3)",
    )
    ap.add_argument(
        "--exact-steps",
        default=None,
        help="compare these exact final steps side by side instead (comma-separated, of "
        f"{', '.join(EXACT_STEPS)})",
    )
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if args.exact_steps:
        steps = tuple(s.strip() for s in args.exact_steps.split(",") if s.strip())
        if not steps or any(s not in EXACT_STEPS for s in steps):
            ap.error(f"--exact-steps: each of {', '.join(EXACT_STEPS)}")
        compare_exact_steps(steps, quick=args.quick)
        return 0
    run(quick=args.quick, repeats=args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
