"""`python -m benchmarks.crossing`: plan time with crossings against the single lane.

All are measured side by side in one run, at the paper's parameters (Q, B, N, t_p, limits):
the single lane on the states contingency meets in the paper's two crest scenarios, the
crossings on the states it meets in the two built-in junctions (two crossing roads, a
session's belief each), and those junction states once more as a road without a junction.
Medians and 99th percentiles of wall-clock time per plan, the three timed plan by plan in
turn so that a busy machine weighs on all alike; the ratio is of medians, to the crest's single
lane.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from clients.sim.scenario import load_scenario
from clients.sim.simulator import simulate
from clients.sim.transport import observation_from_dict
from planner import Belief, Observation, Planner, PlannerConfig, PlanningSession
from planner.crossing import crossings_from_dicts
from planner.visibility import PAPER_CREST, visibility_from_dict

TARGET = 1.5  # the crossings' plan time within this many single-lane plan times (issue 17)

Job = Callable[[], Any]


def lane_jobs(cfg: PlannerConfig, smoothing: bool) -> list[Job]:
    """One plan per cycle of contingency in both crest scenarios (their recorded states)."""
    planner = Planner(cfg, PAPER_CREST, "contingency", smoothing=smoothing)
    jobs: list[Job] = []
    for name in ("crest-free", "crest-hidden"):
        tr = simulate(load_scenario(name), "contingency", smoothing=False, record_observations=True)
        for c in tr["cycles"]:
            obs = observation_from_dict(c["observation"])
            h = float("inf") if c["hidden_lower"] is None else c["hidden_lower"]
            jobs.append(functools.partial(planner.plan, obs, hidden_lower=h))
    return jobs


def crossing_jobs(cfg: PlannerConfig, smoothing: bool, crossings: bool = True) -> list[Job]:
    """One plan per cycle of contingency in both junctions, with the session's belief then
    (without `crossings`: the same states planned as if the road had no junction)."""
    jobs: list[Job] = []
    for name in ("intersection-free", "intersection-hidden"):
        sc = load_scenario(name)
        tr = simulate(sc, "contingency", smoothing=False, record_observations=True)
        planner = Planner(
            cfg,
            visibility_from_dict(sc.visibility),
            "contingency",
            smoothing=smoothing,
            crossings=crossings_from_dicts([c.wire for c in sc.crossings]),
        )
        session = PlanningSession(planner)
        lane = Planner(cfg, planner.visibility, "contingency", smoothing=smoothing)
        for c in tr["cycles"]:
            obs: Observation = observation_from_dict(c["observation"])
            belief: Belief = session.observe(obs)
            if crossings:
                jobs.append(functools.partial(planner.plan, obs, belief=belief))
            else:
                bare = Observation(obs.t, obs.ego, obs.vehicles, obs.fov_end)
                jobs.append(functools.partial(lane.plan, bare, hidden_lower=belief.lower))
    return jobs


def timed(jobs: list[Job]) -> list[float]:
    out = []
    for job in jobs:
        t0 = time.perf_counter()
        job()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def interleaved(groups: list[list[Job]]) -> list[list[float]]:
    """Each group's plans once, timed plan by plan in turn across the groups (the shorter
    ones from the start again), so that a moment of load on a shared machine weighs on all
    of them alike; their times per group."""
    out: list[list[float]] = [[] for _ in groups]
    for i in range(max(len(g) for g in groups)):
        for k, group in enumerate(groups):
            if i < len(group):
                out[k] += timed([group[i]])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.crossing", description=__doc__)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"{'planner':<34} {'states':>6} {'p50 ms':>8} {'p99 ms':>8} {'× lane':>7}")
    for smoothing in (False, True):
        cfg = PlannerConfig.paper()
        # The junctions' own planner section is v_des = 12; the paper's parameters otherwise.
        town = cfg.replace(v_des=12.0)
        lane = lane_jobs(cfg, smoothing)
        bare = crossing_jobs(town, smoothing, crossings=False)
        cross = crossing_jobs(town, smoothing)
        timed(lane[:3] + bare[:3] + cross[:3])  # warm-up (the smoothing model is built once)
        t_lane: list[float] = []
        t_bare: list[float] = []
        t_cross: list[float] = []
        for _ in range(args.rounds):
            a, b, c = interleaved([lane, bare, cross])
            t_lane, t_bare, t_cross = t_lane + a, t_bare + b, t_cross + c
        base = float(np.median(t_lane))
        tag = " +smoothing" if smoothing else ""
        for label, ms, n in (
            ("single lane (crest)" + tag, t_lane, len(lane)),
            ("junction, no crossings" + tag, t_bare, len(bare)),
            ("two crossings" + tag, t_cross, len(cross)),
        ):
            print(
                f"{label:<34} {n:>6} {np.median(ms):8.2f} {np.percentile(ms, 99):8.2f} "
                f"{np.median(ms) / base:7.2f}"
            )
    print(f"target: two crossings within {TARGET}× the single lane (medians)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
