"""`hopeplan bench`: plan latency, how it scales, and the speed-up over the scalar reference.

Figures are medians and 99th percentiles of wall-clock time on this machine, measured in one
run; ratios compare configurations measured in that same run. Nothing here is a pass/fail test.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from clients.sim.scenario import load_scenario
from clients.sim.simulator import simulate
from clients.sim.transport import observation_from_dict
from planner import Observation, Planner, PlannerConfig, VehicleObs
from planner.checks import World
from planner.tree import CONTINGENCY
from planner.visibility import PAPER_CREST

Report = Callable[[str], None]


def representative_states() -> list[tuple[Observation, float]]:
    """Observations (and hidden lower bounds) met by the contingency planner in both scenarios."""
    states = []
    for name in ("crest-free", "crest-hidden"):
        tr = simulate(load_scenario(name), "contingency", smoothing=False, record_observations=True)
        for c in tr["cycles"]:
            h = c["hidden_lower"]
            states.append(
                (observation_from_dict(c["observation"]), float("inf") if h is None else h)
            )
    return states


def _time_plans(planner: Planner, states: list[tuple[Observation, float]], reps: int) -> np.ndarray:
    for obs, h in states[:3]:
        planner.plan(obs, hidden_lower=h)  # warm-up
    out = []
    for _ in range(reps):
        for obs, h in states:
            t0 = time.perf_counter()
            planner.plan(obs, hidden_lower=h)
            out.append(time.perf_counter() - t0)
    return np.asarray(out) * 1e3


def _with_leads(states: list[tuple[Observation, float]], k: int) -> list[tuple[Observation, float]]:
    """The same states with `k` seen leads ahead, driving at 12–14 m/s."""
    out = []
    for obs, h in states:
        leads = tuple(
            VehicleObs(f"lead-{i}", obs.ego.p + 25.0 + 8.0 * i, 12.0 + 0.5 * i) for i in range(k)
        )
        out.append((Observation(obs.t, obs.ego, obs.vehicles + leads, obs.fov_end), h))
    return out


def run(report: Report = print, quick: bool = False, only: str | None = None) -> dict[str, Any]:
    results: dict[str, Any] = {}
    if only in (None, "plan"):
        results["plan"] = bench_plan(report, quick)
    for part, module in (
        ("smoothing", "benchmarks.smoothing"),
        ("transport", "benchmarks.transport"),
    ):
        if only not in (None, part):
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            report(f"\n[{part}] not available: {exc}")
            continue
        report("")
        results[part] = mod.run(report=report, quick=quick)
    return results


def bench_plan(report: Report, quick: bool) -> dict[str, Any]:
    report("Collecting representative states (closed loops of both paper scenarios) …")
    states = representative_states()
    reps = 1 if quick else 2
    base = PlannerConfig.paper()  # the paper's parameters, its crest (PAPER_CREST)
    res: dict[str, Any] = {}

    report(
        f"\nPlan latency at the paper's parameters (Q={base.samples}, B={base.bins}, "
        f"N={base.levels}), {len(states) * reps} plans over {len(states)} states, one process"
    )
    report(f"{'planner':<28} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    for variant in ("hope_only", "safety_filter", "contingency"):
        for smoothing in (False, True):
            if smoothing and variant != "contingency":
                continue
            try:
                pl = Planner(base, PAPER_CREST, variant=variant, smoothing=smoothing)
            except Exception as exc:  # smoothing unavailable
                report(f"{variant + ' +smoothing':<28} unavailable: {exc}")
                continue
            ms = _time_plans(pl, states, reps)
            label = variant + (" +smoothing" if smoothing else "")
            report(f"{label:<28} {np.median(ms):8.2f} {np.percentile(ms, 99):8.2f} {ms.max():8.2f}")
            res[label] = {"p50": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}

    sub = states[:: 6 if quick else 3]
    ref_ms = 0.0
    report(
        f"\nScaling (contingency, no smoothing, p50 over {len(sub)} states); "
        f"'per unit' = (ms / ms at paper values) / (Q·B·N / paper Q·B·N)"
    )
    report(f"{'config':<22} {'Q·B·N':>8} {'p50 ms':>8} {'p99 ms':>8} {'per unit':>9}")
    qbn0 = base.samples * base.bins * base.levels
    rows: list[tuple[str, dict[str, int]]] = [("paper", {})]
    rows += [(f"Q={q}", {"samples": q}) for q in (32, 64, 256)]
    rows += [(f"B={b}", {"bins": b}) for b in (8, 16, 64)]
    rows += [(f"N={n}", {"levels": n}) for n in (3, 8)]
    scaling = []
    for label, change in rows:
        cfg = base.replace(**change)
        ms = _time_plans(Planner(cfg, PAPER_CREST, variant="contingency"), sub, 1)
        qbn = cfg.samples * cfg.bins * cfg.levels
        ref_ms = ref_ms or float(np.median(ms))
        unit = (np.median(ms) / ref_ms) / (qbn / qbn0)
        report(
            f"{label:<22} {qbn:>8} {np.median(ms):8.2f} {np.percentile(ms, 99):8.2f} {unit:9.2f}"
        )
        scaling.append(
            {"config": label, "qbn": qbn, "p50": float(np.median(ms)), "per_unit": float(unit)}
        )
    report(f"\n{'seen participants':<22} {'p50 ms':>8} {'p99 ms':>8} {'× 0 seen':>9}")
    zero = None
    for k in (0, 1, 2, 4, 8):
        ms = _time_plans(Planner(base, PAPER_CREST, variant="contingency"), _with_leads(sub, k), 1)
        zero = zero or float(np.median(ms))
        report(
            f"{k:<22} {np.median(ms):8.2f} {np.percentile(ms, 99):8.2f} {np.median(ms) / zero:9.2f}"
        )
    res["scaling"] = scaling

    try:
        from planner.reference import reference_tree
    except ImportError as exc:
        report(f"\nscalar reference not available: {exc}")
        return res
    ref_states = states[:: max(1, len(states) // (2 if quick else 4))]
    fast, slow = [], []
    for obs, h in ref_states:
        world = World(
            np.array([v.p for v in obs.vehicles]), np.array([v.v for v in obs.vehicles]), h
        )
        pl = Planner(base, PAPER_CREST, variant="contingency")
        t0 = time.perf_counter()
        pl.plan(obs, hidden_lower=h)
        fast.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        reference_tree(obs.ego.p, obs.ego.v, obs.ego.a, world, base, pl.visibility, CONTINGENCY)
        slow.append(time.perf_counter() - t0)
    f, s = np.median(fast) * 1e3, np.median(slow) * 1e3
    report(
        f"\nScalar reference (plain Python loops) vs vectorised tree, paper parameters, "
        f"{len(ref_states)} states: reference p50 {s:.0f} ms, tree p50 {f:.2f} ms, "
        f"speed-up ×{s / f:.0f}"
    )
    res["reference"] = {"reference_p50": s, "tree_p50": f, "speedup": s / f}
    return res
