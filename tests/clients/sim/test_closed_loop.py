"""The paper's experiment in closed loop: the claims of PLANNER.md §6, measured from traces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clients.sim.audit import audit_trace
from clients.sim.scenario import load_scenario
from clients.sim.simulator import simulate

V_STAR = math.sqrt(151.0) - 1.0  # 0.2 v + v²/10 = 15, ≈ 11.288


@pytest.fixture(scope="module")
def traces() -> dict[tuple[str, str], dict]:
    return {
        (s, p): simulate(load_scenario(s), p)
        for s in ("crest-free", "crest-hidden")
        for p in ("hope_only", "safety_filter", "contingency")
    }


def test_hope_only_hits_the_revealed_stationary_vehicle(traces):
    assert traces["crest-hidden", "hope_only"]["summary"]["collision"] is True


@pytest.mark.parametrize("planner", ["safety_filter", "contingency"])
@pytest.mark.parametrize("scenario", ["crest-free", "crest-hidden"])
def test_occlusion_aware_planners_never_collide(traces, scenario, planner):
    s = traces[scenario, planner]["summary"]
    assert s["collision"] is False
    if scenario == "crest-hidden":
        assert s["min_gap"] >= 0.0
        # It has shed nearly all its speed and creeps up behind the revealed vehicle.
        assert traces[scenario, planner]["ego"]["v"][-1] < 0.05 * 14.0


@pytest.mark.parametrize("planner", ["safety_filter", "contingency"])
@pytest.mark.parametrize("scenario", ["crest-free", "crest-hidden"])
def test_braking_now_is_safe_at_every_cycle_start(traces, scenario, planner):
    assert audit_trace(traces[scenario, planner]) == []


def test_audit_flags_hope_only_on_the_free_road(traces):
    """The invariant check can fail: the occlusion-blind planner breaks it."""
    assert len(audit_trace(traces["crest-free", "hope_only"])) > 0


def test_contingency_on_free_road_needs_no_intervention_and_brakes_gently(traces):
    tr = traces["crest-free", "contingency"]
    s = tr["summary"]
    assert s["interventions"] == 0
    assert s["fallbacks"] == 0
    assert all(c["status"] == "nominal" for c in tr["cycles"])
    assert s["min_a"] >= -2.5


def test_contingency_cruises_near_the_fastest_always_safe_speed(traces):
    tr = traces["crest-free", "contingency"]
    t = np.asarray(tr["ego"]["t"])
    v = np.asarray(tr["ego"]["v"])
    last = v[t >= t[-1] - 3.0]
    assert last.min() >= 0.97 * V_STAR
    # ... and not faster: v* is the limit when cruising (a = 0); holding a slightly negative
    # acceleration in the fallback's first cycle admits at most millimetres per second more.
    assert last.max() <= V_STAR + 1e-3


def test_safety_filter_intervenes_hard_on_the_free_road(traces):
    tr = traces["crest-free", "safety_filter"]
    assert tr["summary"]["interventions"] >= 1
    assert tr["summary"]["min_a"] == pytest.approx(-5.0)
    t_int = [c["t"] for c in tr["cycles"] if c["status"] == "intervention"]
    t = np.asarray(tr["ego"]["t"])
    k = int(np.argmin(np.abs(t - t_int[0])))
    assert tr["ego"]["a"][k + 1] == pytest.approx(-5.0)


def test_hope_only_keeps_close_to_the_desired_speed_on_the_free_road(traces):
    tr = traces["crest-free", "hope_only"]
    assert tr["summary"]["mean_v"] >= 14.3
    assert tr["summary"]["interventions"] == 0


def test_contingency_slows_down_before_safety_filter_has_to_brake(traces):
    """Proactive: at the safety filter's first intervention the contingency planner is slower."""
    sf = traces["crest-free", "safety_filter"]
    co = traces["crest-free", "contingency"]
    t_int = next(c["t"] for c in sf["cycles"] if c["status"] == "intervention")
    k = int(np.argmin(np.abs(np.asarray(co["ego"]["t"]) - t_int)))
    assert co["ego"]["v"][k] < sf["ego"]["v"][k] - 1.0


def test_trace_rows_share_one_time_base(traces):
    tr = traces["crest-hidden", "contingency"]
    n = len(tr["ego"]["t"])
    assert n == round(12.0 / 0.02) + 1
    for key in ("p", "v", "a", "j", "fov_end"):
        assert len(tr["ego"][key]) == n
    for rows in tr["vehicles"].values():
        assert len(rows["p"]) == len(rows["seen"]) == n
    assert np.allclose(np.diff(tr["ego"]["t"]), 0.02)
    assert len(tr["cycles"]) == 60


def test_a_users_stopped_car_scenario_stops_with_the_standstill_gap():
    """A scenario file without a planner section gets the defaults: the ego stops at least
    2 m behind a stopped car, not millimetres (the paper's built-ins keep their gap of 0)."""
    from clients.sim.scenario import scenario_from_dict

    doc = {
        "name": "stopped-car",
        "duration": 16.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 12.0},
        "visibility": {"kind": "range", "r": 40.0},
        "vehicles": [{"id": "stopped", "p": 80.0, "v": 0.0}],
    }
    trace = simulate(scenario_from_dict(doc), "contingency")
    gap = np.asarray(trace["vehicles"]["stopped"]["p"]) - np.asarray(trace["ego"]["p"])
    assert trace["config"]["min_gap"] == 2.0
    assert 2.0 <= gap.min() < 2.1 and trace["ego"]["v"][-1] < 0.05
    assert load_scenario("crest-free").planner_config()["min_gap"] == 0.0


def test_sensor_only_on_an_open_road_cruises_at_the_desired_speed():
    """No model of the road: only the view's end each observation brings (a 40 m sensor).
    The planner holds the range it sees and cruises at v_des, never falls back, and braking
    now is safe at every cycle start."""
    from clients.sim.scenario import scenario_from_dict
    from clients.sim.sweep import check_trace

    doc = {
        "name": "open-road",
        "duration": 10.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 10.0},
        "visibility": {"kind": "range", "r": 40.0},
        "vehicles": [],
    }
    trace = simulate(
        scenario_from_dict(doc), "contingency", planner_visibility={"kind": "observed"}
    )
    assert trace["planner_visibility"] == {"kind": "observed"}
    assert check_trace(trace) == [] and trace["summary"]["fallbacks"] == 0
    t, v = np.asarray(trace["ego"]["t"]), np.asarray(trace["ego"]["v"])
    assert v[t >= 7.0].min() >= 0.97 * 15.0
