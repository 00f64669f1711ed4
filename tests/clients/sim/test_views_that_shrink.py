"""Views that shrink (a corner, a parked truck, an occluder's plateau): a vehicle that leaves
the view never leaves the planner's mind, the next cycle always has the plan this one promised,
and the world keeps its own limits whatever the planner assumes.

The scenario files in `scenarios/` are the cases of the safety review that found the defects;
`hopeplan simulate FILE` replays each.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clients.sim.audit import audit_trace
from clients.sim.scenario import ScenarioError, load_scenario, scenario_from_dict
from clients.sim.simulator import Traffic, simulate
from clients.sim.sweep import FAMILIES, check_trace
from clients.sim.transport import InprocSession, InprocTransport, observation_from_dict
from planner import Belief, Planner, PlannerConfig, PlanningSession, visibility_from_dict
from planner.margins import POSITION_SLACK

SCENARIOS = Path(__file__).parent / "scenarios"


def run(name: str, planner: str = "contingency", **kw) -> dict:
    return simulate(load_scenario(str(SCENARIOS / f"{name}.json")), planner, **kw)


@pytest.mark.parametrize("smoothing", [True, False], ids=["smoothed", "branch"])
@pytest.mark.parametrize(
    "name",
    [
        "vmax-lead-lost",
        "lead-past-corner",
        "speeder-behind-occluder",
        "gentle-lead-brakes-early",
        "gentle-lead-brakes-late",
    ],
)
def test_review_cases_are_safe_audited_and_free_of_phantom_fallbacks(name, smoothing, capfd):
    """No collision, braking now safe at every cycle start, no fallback at all, and nothing
    printed by a solver. (The gentle cases: a lead braking at -3 where the ego brakes at -5
    leaves cycles starting within millimetres of the braking bound; their brake actions must
    still pass.)"""
    trace = run(name, smoothing=smoothing)
    assert check_trace(trace) == []
    assert trace["summary"]["fallbacks"] == 0
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_the_branch_that_brakes_at_every_level_survives_pruning():
    """A sweep run (plateau, seed 7, run 813): the safety filter's smoothed plan brakes as
    gently as hope allows, and a cycle later stopping behind the standing lead needs braking
    at once. Pruning per velocity bin had kept a cheaper node in the brake chain's bin, with
    no future: a fallback that no observation explains. The brake chain is kept now."""
    trace = run("brake-chain-pruned", "safety_filter")
    assert check_trace(trace) == []
    assert trace["summary"]["fallbacks"] == 0 and not trace["summary"]["collision"]


def test_a_lead_lost_by_rounding_at_the_occluder_is_kept_and_not_hit():
    """Case 1: the lead at v_max reaches the plateau at 14.000000000000004; the planner keeps
    its reachable set and stops behind where it stands (about 39 m), with the standstill gap
    (2 m: the file has no planner section)."""
    trace = run("vmax-lead-lost")
    lead = trace["vehicles"]["lead"]
    assert lead["seen"][0] and not lead["seen"][10]  # lost from view at t = 0.2 s
    tracked = [c for c in trace["cycles"] if 0.2 <= c["t"] <= 2.6]
    assert all(c["hidden_lower"] < 40.0 for c in tracked)  # it is in the belief throughout
    assert trace["config"]["min_gap"] == 2.0
    assert trace["summary"]["min_gap"] >= 2.0
    assert trace["ego"]["v"][-1] < 0.5


class _ForgetfulSession(InprocSession):
    """A planner that loses a vehicle when it leaves the view, as before the fix."""

    def plan(self, obs):
        o = observation_from_dict(obs)
        belief = self.session.observe(o)
        return self.session.planner.plan(o, belief=Belief(belief.lower)).to_dict()


class _ForgetfulTransport(InprocTransport):
    def open_session(self, planner, config, visibility, smoothing):
        p = Planner(
            PlannerConfig.from_dict(config),
            visibility_from_dict(visibility),
            planner,
            smoothing=smoothing,
        )
        return _ForgetfulSession(PlanningSession(p))


def test_audit_flags_a_planner_that_forgets_the_lost_lead_before_it_hits_it():
    trace = run("vmax-lead-lost", transport=_ForgetfulTransport())
    assert trace["summary"]["collision"]
    problems = audit_trace(trace)
    first = float(problems[0].split(":")[0].removeprefix("t="))
    assert "lead (unseen since t=0.00" in problems[0]
    assert first < trace["summary"]["collision_t"] - 1.0


def test_a_lead_driving_away_past_a_corner_is_no_phantom():
    """Case 2: while the lead is seen nothing stands where it was; once it has gone round the
    corner it is where it can be, not standing at the corner: no emergency braking."""
    trace = run("lead-past-corner")
    assert trace["summary"]["min_a"] > -2.0
    assert all(c["hidden_lower"] > 44.0 for c in trace["cycles"])


def test_a_speeder_widens_the_assumptions_and_is_reported():
    """Case 3: the world allows 40 m/s, the planner assumes 20; the lead at 30 m/s is served,
    warned about, tracked at its own speed behind the occluder, and not hit."""
    trace = run("speeder-behind-occluder")
    first = trace["cycles"][0]["warnings"]
    assert [w["code"] for w in first] == ["speed_above_limit"]
    assert "vehicle fast: its speed" in first[0]["message"]
    notes = trace["summary"]["assumptions"]
    assert len(notes) == 1 and "env_limits.v_max" in notes[0] and "optimistic" in notes[0]
    assert not trace["summary"]["collision"]


def test_a_vehicle_faster_than_its_own_world_is_refused_naming_the_field():
    doc = {
        "name": "x",
        "duration": 1.0,
        "ego": {"p": 0.0, "v": 5.0},
        "visibility": {"kind": "range", "r": 50.0},
        "vehicles": [{"id": "a", "p": 30.0, "v": 100.0}],
    }
    with pytest.raises(ScenarioError, match=r"vehicles\.0\.v: .*environment\.v_max"):
        scenario_from_dict(doc)
    with pytest.raises(ScenarioError, match=r"environment\.a_min"):
        scenario_from_dict({**doc, "environment": {"a_min": 1.0}, "vehicles": []})


def test_the_world_keeps_its_own_limits_and_the_trace_says_what_the_planner_assumed():
    """Case 4: the planner assumes the lead brakes at -3 at most; the world's lead brakes at
    -8 all the same. The trace shows it, the tracker reports the motion it did not expect, the
    audit (by the world's limits) flags the cycles before the collision, and with the world's
    limits assumed the same scenario is safe."""
    trace = run("planner-assumes-gentle-braking")
    v = np.asarray(trace["vehicles"]["lead"]["v"])
    assert np.diff(v)[55] == pytest.approx(-8.0 * 0.02)  # t = 1.1 s: braking at -8
    assert trace["environment"]["a_min"] == -8.0 and trace["config"]["env_limits"]["a_min"] == -3.0
    assert any("a_min" in n and "optimistic" in n for n in trace["summary"]["assumptions"])
    assert "implausible_motion" in trace["summary"]["warnings"]
    problems = audit_trace(trace)
    assert problems
    if trace["summary"]["collision"]:
        assert float(problems[0].split(":")[0].removeprefix("t=")) < trace["summary"]["collision_t"]
    doc = load_scenario(str(SCENARIOS / "planner-assumes-gentle-braking.json")).to_dict()
    doc["planner"] = {}
    assert check_trace(simulate(scenario_from_dict(doc), "contingency")) == []


def test_an_initially_unsafe_state_is_served_braking_and_flagged():
    """15 m/s with 10 m of view: nothing can be proven safe; the plan brakes and says so."""
    doc = {
        "name": "unsafe-start",
        "duration": 1.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 15.0},
        "visibility": {"kind": "range", "r": 10.0},
        "vehicles": [],
    }
    trace = simulate(scenario_from_dict(doc), "contingency")
    first = trace["cycles"][0]
    assert first["status"] == "fallback"
    assert "unsafe_state" in [w["code"] for w in first["warnings"]]
    assert trace["ego"]["a"][0] == -5.0


def test_an_ego_outside_its_limits_brakes_and_is_told():
    from planner import EgoState, Observation

    plan = Planner(smoothing=False).plan(Observation(0.0, EgoState(0.0, 18.0, 25.0), fov_end=200.0))
    assert plan.status == "fallback"
    codes = [w.code for w in plan.warnings]
    assert codes.count("ego_outside_limits") == 2


# Randomized families of views that shrink --------------------------------------------------------


# Runs per family, in chunks of CHUNK (so that the test runner spreads them over its cores):
# 200 closed loops of views that shrink, and some worlds of gentle braking.
RUNS = {"plateau": 120, "corner": 80, "gentle": 20}
CHUNK = 20
SEEDS = {"plateau": 12, "corner": 13, "gentle": 14}


@pytest.mark.parametrize(
    ("family", "chunk"), [(f, c) for f, n in RUNS.items() for c in range(n // CHUNK)]
)
def test_views_that_shrink_collide_never_and_fall_back_only_when_something_is_revealed(
    family, chunk, capfd
):
    """Occluder plateaus (leads up to exactly one cycle of v_max short of the occluder, then
    braking at any time; parked vehicles behind it), leads driving away past a corner, and
    worlds whose others brake more gently than the ego: every run is safe, audited clean,
    kinematically consistent and without a phantom fallback; no solver prints anything."""
    rng = np.random.default_rng([SEEDS[family], chunk])
    failures = []
    for i in range(CHUNK):
        scenario = FAMILIES[family](rng)
        problems = check_trace(simulate(scenario, "contingency"))
        if problems:
            failures.append((i, problems[:2], scenario.to_dict()))
    assert failures == []
    out, err = capfd.readouterr()
    assert out == "" and err == ""


# The containment guarantee against the simulator's own vehicles ------------------------------


@st.composite
def shrinking_worlds(draw):
    """A scenario of a family with views that shrink and rise, and an ego that drives on at
    its own pace (not planning: the tracker alone is under test)."""
    family = draw(st.sampled_from(["plateau", "corner", "crest"]))
    scenario = FAMILIES[family](np.random.default_rng(draw(st.integers(0, 2**32 - 1))))
    speeds = draw(st.lists(st.floats(0.0, 15.0), min_size=30, max_size=30))
    return scenario, speeds


@settings(
    max_examples=500, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(shrinking_worlds())
def test_every_vehicle_not_seen_lies_in_the_belief(world):
    """At every cycle every vehicle of the simulator's world that the ego does not see lies in
    the tracker's belief: in the untracked set, or in its own reachable set at a speed of at
    least its lower bound. (An ego that would run into a vehicle stops behind it: the tracker
    assumes participants ahead of the ego.)"""
    scenario, speeds = world
    cfg = PlannerConfig()
    vis = visibility_from_dict(scenario.visibility)
    traffic = Traffic(scenario.vehicles, scenario.environment)
    session = PlanningSession(Planner(cfg, vis, smoothing=False))
    ego, dt = 0.0, scenario.dt
    for k, speed in enumerate(speeds):
        t = k * cfg.t_p
        obs_doc = {"t": t, "ego": {"p": ego, "v": 0.0}, "vehicles": traffic.seen(vis.fov_end(ego))}
        belief = session.observe(observation_from_dict(obs_doc))
        assert belief.warnings == ()
        fov = float(vis.fov_end(ego))
        seen = {v["id"] for v in obs_doc["vehicles"]}
        for vid, (x, u) in traffic.state.items():
            if vid in seen:
                continue
            in_untracked = any(
                iv.lo - 1e-9 <= x <= iv.hi + 1e-9 for iv in session.tracker.intervals
            )
            mine = [b for b in belief.tracked if b.id == vid]
            in_own = (
                bool(mine)
                and mine[0].p_min - 1e-9 <= x <= mine[0].p_max + 1e-9
                and u >= mine[0].v_min - 1e-9
            )
            assert in_untracked or in_own, (vid, t, x, u, fov, session.tracker.to_dict())
            assert x >= belief.nearest - 1e-9
        assert belief.lower >= min(fov - POSITION_SLACK, ego + 1e6)
        for _ in range(round(cfg.t_p / dt)):
            traffic.step(t, dt)
            t += dt
        nearest = min([x for x, _ in traffic.state.values()], default=np.inf)
        ego = max(ego, min(ego + speed * cfg.t_p, nearest - 0.5))
