"""Closed loops of the paper's two scenarios, and of the occluded intersections, over REST and
Zenoh equal the in-process ones."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from clients.client.transport import RestTransport, ZenohTransport
from clients.sim.audit import KINEMATIC_TOL, kinematic_error
from clients.sim.scenario import Scenario, load_scenario
from clients.sim.simulator import simulate
from clients.sim.transport import InprocTransport

PLANNERS = ("contingency", "safety_filter", "hope_only")
SCENARIOS = ("crest-free", "crest-hidden")
# (scenario, planner) of the crossings' runs: the hidden car with every planner, the free road
CROSSING_RUNS = [("intersection-hidden", p) for p in PLANNERS] + [
    ("intersection-free", "contingency")
]


def scenario(name: str) -> Scenario:
    """The built-in scenario; the smoothing QP's wall-clock limit is lifted so that its result
    does not depend on how busy the machine is (it is the same on both sides)."""
    sc = load_scenario(name)
    return dataclasses.replace(sc, planner={**sc.planner, "qp_time_limit": 5.0})


_INPROC: dict[tuple[str, str], dict[str, Any]] = {}


def inproc(name: str, planner: str) -> dict[str, Any]:
    if (name, planner) not in _INPROC:
        _INPROC[name, planner] = simulate(scenario(name), planner, True, InprocTransport())
    return _INPROC[name, planner]


def run_over(make_transport: Any, name: str, planner: str) -> dict[str, Any]:
    """A closed loop over a transport: lock-step (the transports' sessions have no deadline),
    so that how busy the machine is cannot change a plan."""
    transport = make_transport()
    try:
        trace = simulate(scenario(name), planner, True, transport)
    finally:
        transport.close()
    assert not [c for c in trace["cycles"] if "deadline" in c.get("reason", "")]
    return trace


def assert_same_run(got: dict[str, Any], want: dict[str, Any]) -> None:
    """The same run, step for step; and, like every trace, kinematically consistent."""
    assert kinematic_error(got) <= KINEMATIC_TOL
    assert [c["status"] for c in got["cycles"]] == [c["status"] for c in want["cycles"]]
    assert [c["t"] for c in got["cycles"]] == [c["t"] for c in want["cycles"]]
    assert [c["hidden_lower"] for c in got["cycles"]] == [c["hidden_lower"] for c in want["cycles"]]
    for k in ("t", "p", "v", "a", "j"):
        np.testing.assert_allclose(got["ego"][k], want["ego"][k], rtol=0, atol=1e-9)
    for key in ("collision", "interventions", "fallbacks"):
        assert got["summary"][key] == want["summary"][key]
    for key in ("crossed", "zone_conflict", "zone_conflict_t"):  # runs with crossings
        assert got["summary"].get(key) == want["summary"].get(key)
    assert got.get("crossings") == want.get("crossings")  # their traffic, seen as it was


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_closed_loop_over_rest_equals_in_process(service, name, planner):
    got = run_over(lambda: RestTransport(service.url), name, planner)
    assert_same_run(got, inproc(name, planner))


@pytest.mark.parametrize("planner", PLANNERS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_closed_loop_over_zenoh_equals_in_process(service, name, planner):
    if not service.zenoh:
        pytest.skip("no Zenoh endpoint (HOPEPLAN_ZENOH) given")
    got = run_over(lambda: ZenohTransport(service.zenoh, service.prefix), name, planner)
    assert_same_run(got, inproc(name, planner))


@pytest.mark.parametrize(("name", "planner"), CROSSING_RUNS)
@pytest.mark.parametrize("transport", ["rest", "zenoh"])
def test_closed_loop_with_crossings_over_the_transports_equals_in_process(
    service, transport, name, planner
):
    """A session with crossings over the service: the hidden sets per crossing live in the
    service, the plans in its workers; the run is the in-process one, plan for plan, with the
    same crossing times."""
    if transport == "zenoh" and not service.zenoh:
        pytest.skip("no Zenoh endpoint (HOPEPLAN_ZENOH) given")

    def make() -> Any:
        if transport == "rest":
            return RestTransport(service.url)
        return ZenohTransport(service.zenoh, service.prefix)

    got = run_over(make, name, planner)
    want = inproc(name, planner)
    assert_same_run(got, want)
    assert got["summary"]["crossed"] == want["summary"]["crossed"]
    if planner == "contingency":  # it never shares a zone with a crossing car, and crosses
        assert not got["summary"]["zone_conflict"]
        assert None not in got["summary"]["crossed"].values()
    if (name, planner) == ("intersection-hidden", "hope_only"):
        assert got["summary"]["zone_conflict"]  # it hopes the hidden road is empty


@pytest.mark.parametrize("transport", ["rest", "zenoh"])
def test_safety_properties_hold_over_the_transports(service, transport):
    """The paper's claims: contingency never collides and needs no braking intervention on
    either scenario; hope-only collides behind the crest; the safety filter intervenes."""
    if transport == "zenoh" and not service.zenoh:
        pytest.skip("no Zenoh endpoint (HOPEPLAN_ZENOH) given")

    def run(name: str, planner: str) -> dict[str, Any]:
        def make() -> Any:
            return (
                RestTransport(service.url)
                if transport == "rest"
                else ZenohTransport(service.zenoh, service.prefix)
            )

        return run_over(make, name, planner)["summary"]

    for name in SCENARIOS:
        summary = run(name, "contingency")
        assert not summary["collision"], name
        assert summary["min_gap"] is None or summary["min_gap"] > 0.0
    assert run("crest-hidden", "hope_only")["collision"]
    filtered = run("crest-hidden", "safety_filter")
    assert not filtered["collision"] and filtered["interventions"] > 0
