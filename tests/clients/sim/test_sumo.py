"""A real simulator drives the planner: the shipped SUMO scenarios in SUMO (libsumo), in
process and over the service's REST and Zenoh, lock-step."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from clients.client.transport import RestTransport, ZenohTransport
from clients.sim.audit import KINEMATIC_TOL, kinematic_error
from clients.sim.sumo import SCENARIOS, run_sumo, scenario_files
from clients.sim.sweep import check_trace
from clients.testing import RunningService, start_service

pytest.importorskip("libsumo", reason="the SUMO bridge needs the 'sumo' extra")

NAMES = ("crest", "traffic", "merge")
ROOT = Path(__file__).resolve().parents[3]
NETWORKS = Path(__file__).parent / "sumo"  # users' networks that found the bridge's defects
RANGE_50 = {"kind": "range", "r": 50.0}


_RUNS: dict[tuple[str, str], dict[str, Any]] = {}


def run(name: str, planner: str = "contingency", **kw: Any) -> dict[str, Any]:
    """A shipped scenario's closed loop (in process: each one run once per test module)."""
    if kw or (name, planner) not in _RUNS:
        cfg, vis = scenario_files(name)
        trace = run_sumo(cfg, "ego", json.loads(vis.read_text()), planner=planner, **kw)
        if kw:
            return trace
        _RUNS[name, planner] = trace
    return _RUNS[name, planner]


def assert_sound(trace: dict[str, Any]) -> None:
    """SUMO counts no collision of the ego, braking now is safe at every cycle start, every
    step moves as its speeds say, no fallback is unexplained and none is a late plan."""
    s = trace["summary"]
    assert s["sumo"]["collisions"] == 0 and not s["collision"]
    assert check_trace(trace) == []
    assert kinematic_error(trace) <= KINEMATIC_TOL
    assert not [c for c in trace["cycles"] if "deadline" in c["reason"]]
    assert s["min_gap"] is None or s["min_gap"] >= trace["config"]["min_gap"] - 1e-6


@pytest.fixture(scope="module")
def service() -> Iterator[RunningService]:
    with start_service() as svc:
        yield svc


@pytest.mark.parametrize("name", NAMES)
def test_contingency_drives_every_shipped_scenario_safely_in_process(name):
    trace = run(name)
    assert_sound(trace)
    assert trace["ego"]["t"][-1] > 15.0  # it drove, and the run went on
    assert trace["summary"]["fallbacks"] == 0


@pytest.mark.parametrize("transport", ["rest", "zenoh"])
@pytest.mark.parametrize("name", NAMES)
def test_contingency_drives_every_shipped_scenario_safely_over_the_service(
    service, name, transport
):
    link = RestTransport(service.url) if transport == "rest" else ZenohTransport(service.zenoh)
    try:
        assert_sound(run(name, transport=link))
    finally:
        link.close()


@pytest.mark.parametrize("name", NAMES)
def test_the_safety_filter_is_safe_and_hope_only_hits_the_car_behind_the_crest(name):
    assert_sound(run(name, "safety_filter"))
    hope = run(name, "hope_only")
    if name == "crest":
        assert hope["summary"]["sumo"]["collisions"] >= 1  # SUMO's own count
        assert hope["summary"]["collision"]


def test_the_crest_road_is_the_papers_experiment_in_sumo():
    """The stopped car's rear is at 70 m of the ego's route (its front at SUMO lane position
    84.5 m, the ego departing at 10 m); the ego stops behind it with the standstill gap."""
    trace = run("crest")
    rows = trace["vehicles"]["stopped"]
    assert rows["p"][0] == pytest.approx(70.0)
    assert not rows["seen"][0] and any(rows["seen"])  # hidden behind the crest, then seen
    gap = min(x - p for x, p in zip(rows["p"], trace["ego"]["p"], strict=True))
    assert 2.0 - 1e-6 <= gap < 2.5
    assert trace["ego"]["v"][-1] < 0.05


def test_traffic_beside_and_behind_is_taken_and_left_out_and_the_ego_queues():
    trace = run("traffic")
    ignored = {(i["id"].split(".")[0], i["reason"]) for c in trace["cycles"] for i in c["ignored"]}
    assert ("beside-0", "other lane") in ignored and ("behind-0", "behind") in ignored
    assert trace["ego"]["v"][-1] < 0.05  # stopped in the queue
    queue = [vid for vid, rows in trace["vehicles"].items() if vid.startswith("ahead")]
    assert queue  # the vehicles ahead in its lane are in the trace (None while not ahead)


def test_the_junction_is_an_entry_and_the_merging_car_is_followed():
    trace = run("merge")
    (entry,) = trace["summary"]["entries"]
    assert 280.0 < entry < 300.0  # where the junction begins on the ego's lane
    merger = trace["vehicles"]["merger"]
    assert merger["p"][0] is None and any(x is not None for x in merger["p"])
    assert not {w["code"] for c in trace["cycles"] for w in c["warnings"]}


def test_a_user_drives_their_own_sumo_ego_in_ten_lines():
    """The module docstring's example, as a user would write it."""
    import libsumo as traci

    from clients.sim.sumo import SumoEgo, sumo_binary
    from clients.sim.transport import InprocTransport

    cfg, _ = scenario_files("crest")
    traci.start([sumo_binary(), "-c", str(cfg), "--no-step-log", "true"])
    try:
        ego = SumoEgo(
            traci,
            "ego",
            visibility={"kind": "range", "r": 40},
            transport=InprocTransport(),
            until=8.0,
        )
        while not ego.done:
            ego.step()
        trace = ego.trace()
    finally:
        traci.close()
    assert trace["summary"]["sumo"]["collisions"] == 0 and trace["ego"]["t"][-1] >= 7.9
    assert check_trace(trace) == []


def test_the_command_writes_the_trace_and_the_figure(tmp_path):
    out, png = tmp_path / "t.json", tmp_path / "run.png"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "clients.cli",
            "sumo",
            "merge",
            "--until",
            "12",
            "--out",
            str(out),
            "--plot",
            str(png),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "SUMO: 0 collisions involving ego" in done.stdout
    trace = json.loads(out.read_text())
    assert trace["summary"]["sumo"] == {"collisions": 0, "teleports": 0, "arrived": 0}
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["sumo", "no-such-scenario"], "neither a shipped SUMO scenario"),
        (["sumo", str(SCENARIOS / "crest" / "crest.sumocfg")], "--visibility: is required"),
        (["sumo", "crest", "--visibility", '{"kind": "fog"}'], "visibility.kind"),
        (["sumo", "crest", "--visibility", '{"kind": "observed"}'], "must model the world's view"),
        (["sumo", "crest", "--deadline-ms", "50"], "--deadline-ms: only with --transport"),
        (["sumo", "crest", "--ego", "nobody"], "did not depart before the run ended"),
        (
            [
                "sumo",
                str(NETWORKS / "dead-end" / "n.sumocfg"),
                "--visibility",
                json.dumps(RANGE_50),
            ],
            "before its route does",
        ),
    ],
)
def test_bad_sumo_input_is_one_line_naming_it(argv, needle):
    done = subprocess.run(
        [sys.executable, "-m", "clients.cli", *argv],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr


# Networks of users' own: routes over several edges and through junctions ------------------


def drive_against_sumos_leader(cfg: Path, hook: Any = None) -> tuple[dict[str, Any], list]:
    """A closed loop of `cfg` in which, at every step, the bridge's vehicles ahead are held
    against SUMO's own leader of the ego (`getLeader`: its gap plus the ego's minGap is the
    distance from the ego's front to the leader's rear): `(trace, [(t, leader, bridge's
    distance or None, SUMO's)])`."""
    import libsumo as traci

    from clients.sim.sumo import SumoEgo, sumo_binary

    traci.start([sumo_binary(), "-c", str(cfg), "--no-step-log", "true", "--no-warnings", "true"])
    checks = []
    try:
        ego = SumoEgo(traci, "ego", RANGE_50)
        own = ego._others

        def others(p: float, fov: float) -> Any:
            seen, ahead = own(p, fov)
            leader = traci.vehicle.getLeader("ego", 300.0)
            if leader and leader[0]:
                mine = ahead.get(leader[0])
                checks.append(
                    (
                        traci.simulation.getTime(),
                        leader[0],
                        None if mine is None else mine[0] - p,
                        leader[1] + traci.vehicle.getMinGap("ego"),
                    )
                )
            return seen, ahead

        ego._others = others  # type: ignore[method-assign]
        while not ego.done:
            if hook is not None:
                hook(traci)
            ego.step()
        return ego.trace(), checks
    finally:
        traci.close()


@pytest.mark.parametrize("network", ["later-edge", "junction", "left-turn"])
def test_vehicles_ahead_across_edges_and_junctions_are_where_sumo_has_them(network):
    """A car stopped on a later edge of the route, past a junction with a long internal lane,
    behind a 3-lane left turn whose internal lanes differ in length: the bridge sees SUMO's
    leader at every step, within 1 cm of SUMO's distance, and the ego stops behind it."""
    trace, checks = drive_against_sumos_leader(NETWORKS / network / "n.sumocfg")
    assert checks, "SUMO's ego never had a leader"
    missed = [c for c in checks if c[2] is None]
    assert missed == []
    assert max(abs(mine - theirs) for _, _, mine, theirs in checks) < 0.01
    assert_sound(trace)


def test_a_car_stopped_inside_a_junction_is_seen_and_not_hit():
    """A car that stops on the junction's internal lane the ego drives through."""
    stopped = []

    def stop_in_the_junction(traci: Any) -> None:
        if (
            not stopped
            and "blocker" in traci.vehicle.getIDList()
            and traci.vehicle.getLaneID("blocker").startswith(":")
            and traci.vehicle.getLanePosition("blocker") > 15.0
        ):
            traci.vehicle.setSpeedMode("blocker", 0)
            traci.vehicle.setSpeed("blocker", 0.0)
            stopped.append(traci.simulation.getTime())

    trace, checks = drive_against_sumos_leader(
        NETWORKS / "junction" / "j.sumocfg", stop_in_the_junction
    )
    assert stopped and [c for c in checks if c[2] is None] == []
    assert_sound(trace)
    assert trace["ego"]["v"][-1] < 0.05


def test_the_vehicle_and_its_road_limit_the_planner():
    """A vType of maxSpeed 10: the planner's speed limit and desired speed follow, and the
    trace says so."""
    trace = run_sumo(NETWORKS / "later-edge" / "slow.sumocfg", "ego", RANGE_50)
    assert trace["config"]["ego_limits"]["v_max"] == 10.0 and trace["config"]["v_des"] == 10.0
    assert max(trace["ego"]["v"]) <= 10.0 + 1e-9
    assert any("v_max 15 -> 10" in n for n in trace["summary"]["assumptions"])
    assert_sound(trace)
