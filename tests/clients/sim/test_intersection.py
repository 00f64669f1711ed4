"""Occluded intersections (docs/PLANNER.md §8) in closed loop: the built-in junctions and a
randomized sweep of the `intersection` family.

Claims: contingency never shares a zone with a crossing vehicle and the independent audit
passes; hope-only, which ignores what it cannot see, meets the car that emerges from behind
the corner; the safety filter brakes hard; contingency crosses the free junction without
stopping and gently; and where nobody comes and the view at the stop line suffices, it does
not wait there (`clients.sim.sweep.deadlocks`).
"""

from __future__ import annotations

import numpy as np
import pytest

from clients.sim.audit import audit_trace
from clients.sim.campaign import RunSpec, run_seed
from clients.sim.scenario import BUILTINS, Scenario, load_scenario, scenario_from_dict
from clients.sim.simulator import simulate
from clients.sim.sweep import check_trace, deadlocks, intersection_scenario

JUNCTIONS = ("intersection-free", "intersection-hidden")


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, str], dict]:
    return {
        (name, planner): simulate(load_scenario(name), planner)
        for name in JUNCTIONS
        for planner in ("hope_only", "safety_filter", "contingency")
    }


@pytest.mark.parametrize("name", JUNCTIONS)
def test_contingency_crosses_both_junctions_without_conflict_and_the_audit_passes(runs, name):
    tr = runs[name, "contingency"]
    s = tr["summary"]
    assert not s["zone_conflict"] and not s["collision"]
    assert audit_trace(tr) == []
    assert check_trace(tr) == []
    assert all(t is not None for t in s["crossed"].values())  # it crossed both roads
    assert s["fallbacks"] == 0 and s["interventions"] == 0


def test_hope_only_meets_the_car_from_behind_the_corner(runs):
    s = runs["intersection-hidden", "hope_only"]["summary"]
    assert s["zone_conflict"]
    assert audit_trace(runs["intersection-hidden", "hope_only"])  # unsafe before it


def test_the_safety_filter_brakes_hard_and_contingency_far_more_gently(runs):
    for name in JUNCTIONS:
        filt = runs[name, "safety_filter"]["summary"]
        cont = runs[name, "contingency"]["summary"]
        assert filt["interventions"] > 0 and filt["min_a"] == pytest.approx(-5.0)
        assert not filt["zone_conflict"]
        assert cont["jerk_cost"] < filt["jerk_cost"] / 10.0


def test_contingency_crosses_the_free_junction_without_stopping_and_gently(runs):
    tr = runs["intersection-free", "contingency"]
    s = tr["summary"]
    assert min(tr["ego"]["v"]) > 5.0  # the corners open early enough: no stop
    assert s["min_a"] >= -2.5
    assert s["jerk_cost"] < 20.0
    # It hoped: faster through the junction than the filter, which brakes to its view.
    assert (
        s["crossed"]["right"]
        <= runs["intersection-free", "safety_filter"]["summary"]["crossed"]["right"]
    )


def test_the_trace_carries_the_crossings_on_the_common_time_base(runs):
    tr = runs["intersection-hidden", "contingency"]
    n = len(tr["ego"]["t"])
    rows = tr["crossings"]["left"]
    assert len(rows["seen"]) == n and len(rows["vehicles"]["c1"]["d"]) == n
    seen = rows["vehicles"]["c1"]["seen"]
    assert not seen[0] and any(seen)  # it emerges from behind the corner
    d = np.asarray(rows["vehicles"]["c1"]["d"])
    assert np.all(np.diff(d) <= 1e-9)  # it approaches, never reverses


def test_the_ego_waits_at_a_blind_corner_and_that_is_no_deadlock():
    """A corner that never opens: clearing needs more view than there is, so the ego stops
    at the line and waits — what the view requires, not a deadlock."""
    doc = {**BUILTINS["intersection-free"], "name": "blind", "duration": 14.0}
    blind = {"kind": "table", "points": [[0.0, 3.0], [200.0, 3.0]]}
    doc["crossings"] = [{**c, "visibility": blind} for c in doc["crossings"]]
    tr = simulate(scenario_from_dict(doc), "contingency")
    s = tr["summary"]
    assert not s["zone_conflict"] and s["crossed"]["left"] is None
    assert max(tr["ego"]["p"]) <= 100.0 - tr["config"]["min_gap"] + 1e-6
    assert deadlocks(tr) == [] and check_trace(tr) == []


def test_a_wait_where_the_view_suffices_is_reported_as_a_deadlock(runs):
    tr = runs["intersection-free", "contingency"]
    stuck = {**tr, "ego": {**tr["ego"], "v": [0.0] * len(tr["ego"]["v"])}}
    found = deadlocks(stuck)
    assert found and "waits" in found[0]


SWEEP_CHUNKS = 8
SWEEP_RUNS = 25  # per chunk: 200 closed loops in all
# A smaller tree than the paper's (Q = 64, B = 16) and no smoothing, so that 200 loops fit in
# the everyday test run: the safety and no-deadlock properties hold for any tree size (every
# node keeps its brake and accelerate actions), and the smoothed plans have their own chunk.
SWEEP_TREE = {"samples": 64, "bins": 16}


def sweep_scenario(i: int, tree: dict[str, int]) -> Scenario:
    drawn = intersection_scenario(np.random.default_rng(run_seed(1217, i)), duration=10.0)
    doc = drawn.to_dict()
    doc["planner"] = {**doc["planner"], **tree}
    return scenario_from_dict(doc)


@pytest.mark.parametrize("chunk", range(SWEEP_CHUNKS))
def test_contingency_is_safe_and_never_deadlocks_in_random_intersections(chunk):
    for i in range(chunk * SWEEP_RUNS, (chunk + 1) * SWEEP_RUNS):
        trace = simulate(sweep_scenario(i, SWEEP_TREE), "contingency", smoothing=False)
        problems = check_trace(trace)
        assert problems == [], f"run {i} (seed {run_seed(1217, i)}): {problems}"


def test_smoothed_contingency_is_safe_in_random_intersections_at_the_paper_s_tree():
    for i in range(1000, 1016):
        trace = simulate(sweep_scenario(i, {}), "contingency")
        problems = check_trace(trace)
        assert problems == [], f"run {i} (seed {run_seed(1217, i)}): {problems}"
        assert trace["summary"]["smoothed_share"] > 0.5


@pytest.mark.parametrize("index", [3, 24])
def test_a_lead_braking_hard_past_the_junction_is_followed_as_a_branch(index):
    """Two runs of a campaign (seed 17) whose lead brakes at -8 m/s² just past the junction
    while the ego is in it: stopping would rest inside a zone, so the ego must clear the zone
    and stop behind the lead — the clearing fallback. The tree follows it as a branch (its
    clearing action), so no cycle falls back, and every check passes. Before the clearing
    action, both fell back for lack of a branch."""
    scenario = RunSpec(index, run_seed(17, index), "intersection", "contingency", True).scenario()
    (lead,) = scenario.to_dict()["vehicles"]
    assert lead["accel"][-1][1] == -8.0  # the premise: it brakes as hard as the world allows
    trace = simulate(scenario, "contingency")
    assert check_trace(trace) == []
    assert trace["summary"]["fallbacks"] == 0
    assert all(t is not None for t in trace["summary"]["crossed"].values())
