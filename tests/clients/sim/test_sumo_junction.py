"""The shipped SUMO junction through the bridge: a major road with priority traffic from the
left and the right crosses the ego's road, hidden by buildings at both near corners (SUMO in
process, libsumo)."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from clients.sim.audit import KINEMATIC_TOL, kinematic_error
from clients.sim.sumo import (
    SumoEgo,
    band_overlap,
    run_sumo,
    scenario_crossings,
    scenario_files,
    sumo_binary,
)
from clients.sim.sweep import check_trace

pytest.importorskip("libsumo", reason="the SUMO bridge needs the 'sumo' extra")

ROOT = Path(__file__).resolve().parents[3]


def hopeplan(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """The command line, run from the checkout as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "clients.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )


CFG, _VIS = scenario_files("junction")
assert _VIS is not None
VIS: Path = _VIS
CROSSINGS = scenario_crossings("junction")

_RUNS: dict[str, Any] = {}


def run(planner: str) -> dict[str, Any]:
    """The junction's closed loop with `planner` (each run once per test module)."""
    if planner not in _RUNS:
        _RUNS[planner] = run_sumo(
            CFG, "ego", json.loads(VIS.read_text()), planner=planner, crossings=CROSSINGS
        )
    return _RUNS[planner]


def contingency_against_sumo() -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The contingency planner's run, with what SUMO itself says at every step next to what the
    bridge computed: `(trace, [{t, crossing, vid, d, odometer, x, y} and the ego's
    {t, crossing: None, p, x, y}])`."""
    if "contingency" in _RUNS:
        return _RUNS["contingency"], _RUNS["contingency-sumo"]
    import libsumo as traci

    traci.start([sumo_binary(), "-c", str(CFG), "--no-step-log", "true", "--no-warnings", "true"])
    seen: list[dict[str, Any]] = []
    try:
        ego = SumoEgo(traci, "ego", json.loads(VIS.read_text()), crossings=CROSSINGS)
        own = ego._crossing_traffic

        def recorded(p: float, t: float) -> Any:
            out = own(p, t)
            k = len(ego.rows["t"])  # the row this step is about to append
            for cid, rows in ego.crows.items():
                for vid, vr in rows["vehicles"].items():
                    if vr["d"][k] is not None:
                        x, y = traci.vehicle.getPosition(vid)  # its front bumper
                        seen.append(
                            {
                                "t": t,
                                "crossing": cid,
                                "vid": vid,
                                "d": vr["d"][k],
                                "odometer": traci.vehicle.getDistance(vid),
                                "x": x,
                                "y": y,
                            }
                        )
            x, y = traci.vehicle.getPosition("ego")
            seen.append({"t": t, "crossing": None, "p": p, "x": x, "y": y})
            return out

        ego._crossing_traffic = recorded  # type: ignore[method-assign]
        while not ego.done:
            ego.step()
        trace = ego.trace()
        # What the test holds the bridge to: the lanes' geometry as SUMO gives it.
        lanes = traci.lane
        geometry = {
            ln: (lanes.getShape(ln), lanes.getWidth(ln))
            for ln in (":centre_3_0", ":centre_5_0", ":centre_1_0")
        }
    finally:
        traci.close()
    _RUNS["contingency"], _RUNS["contingency-sumo"] = trace, seen
    _RUNS["geometry"] = geometry
    return trace, seen


def test_contingency_waits_for_the_hidden_traffic_and_crosses_safely():
    trace, _ = contingency_against_sumo()
    s = trace["summary"]
    assert s["sumo"]["collisions"] == 0 and not s["collision"]
    assert not s["zone_conflict"] and s["zone_conflict_t"] is None
    assert s["crossed"]["left"] is not None and s["crossed"]["right"] is not None
    assert s["fallbacks"] == 0 and s["warnings"] == []
    assert check_trace(trace) == []  # some fallback safe at every cycle start, in the lane too
    assert kinematic_error(trace) <= KINEMATIC_TOL
    # Vehicles emerged from behind a corner while the ego approached: hidden one step (beyond
    # the view's reach), seen the next, not yet at the zone, the ego not yet in it.
    p = trace["ego"]["p"]
    emerged = []
    for rows in trace["crossings"].values():
        z_in = rows["zone"][0]
        for vid, vr in rows["vehicles"].items():
            k = vr["seen"].index(True)
            if k > 0 and vr["d"][k - 1] is not None and vr["d"][k] > 0 and p[k] < z_in:
                assert vr["d"][k - 1] > rows["seen"][k - 1]
                emerged.append(vid)
    assert {"left-1", "right-1"} <= set(emerged)
    # It let both pass before it entered their zones.
    t = trace["ego"]["t"]
    for cid, vid in (("left", "left-1"), ("right", "right-1")):
        rows = trace["crossings"][cid]
        vr = rows["vehicles"][vid]
        gone = next(
            t[k] for k, d in enumerate(vr["d"]) if d is not None and d < -(rows["width"] + 4.5)
        )
        entered = next(t[k] for k, x in enumerate(p) if x > rows["zone"][0])
        assert gone <= entered


def test_the_zone_comes_from_the_network_and_d_and_the_zone_are_where_sumo_has_them():
    """The zones are where the lanes' areas overlap; every step, a crossing vehicle's `d` is its
    front's distance to the ego lane's near side (SUMO's own position of its front bumper),
    and falls by what SUMO says it drove (its odometer), across the junction's internal lane;
    the ego enters the zone where its front reaches the crossing lane's side.

    Tolerances: the crossing lanes are straight and SUMO's lane lengths equal their shapes'
    (the bridge measures along lane lengths and positions, the test in plane coordinates), so
    the two agree to rounding: 1e-6 m. The ego's entry is bracketed by the route positions of
    the two steps around it (0.24 m apart at 12 m/s)."""
    trace, sumo = contingency_against_sumo()
    geometry = _RUNS["geometry"]
    left, right = trace["crossings"]["left"], trace["crossings"]["right"]
    # From the network: the ego departs 100 m before the junction's first lane (its
    # departPos 16.8 m on a 112.8 m lane, the crossing band 4 m into the internal lane).
    assert left["zone"] == pytest.approx([100.0, 103.2])
    assert right["zone"] == pytest.approx([103.2, 106.4])
    assert left["width"] == pytest.approx(3.2) and right["width"] == pytest.approx(3.2)
    assert left["v_max"] == right["v_max"] == 14.0  # the major road's speed limit
    assert left["lanes"] == ["west-in_0", ":centre_5_0", "east-out_0"]
    assert right["lanes"] == ["east-in_0", ":centre_1_0", "west-out_0"]
    assert left["visibility"]["points"][0] == pytest.approx([0.0, 4.25])  # -100 m + z_in

    shape, width = geometry[":centre_3_0"]  # the ego's lane through the junction (northward)
    ego_x, ego_half = shape[0][0], width / 2
    near_x = {"left": ego_x - ego_half, "right": ego_x + ego_half}  # the ego lane's sides
    sign = {"left": 1.0, "right": -1.0}  # eastward from the left, westward from the right
    steps = 0
    by_vehicle: dict[str, list[dict[str, Any]]] = {}
    for row in sumo:
        if row["crossing"] is not None:
            by_vehicle.setdefault(row["vid"], []).append(row)
    assert set(by_vehicle) == {"left-0", "left-1", "left-2", "right-0", "right-1"}
    for rows in by_vehicle.values():
        for row in rows:
            c = row["crossing"]
            assert row["d"] == pytest.approx(sign[c] * (near_x[c] - row["x"]), abs=1e-6)
        for a, b in itertools.pairwise(rows):
            assert a["d"] - b["d"] == pytest.approx(b["odometer"] - a["odometer"], abs=1e-6)
            steps += 1
    assert steps > 3000
    # The ego's front reaches each crossing lane's near side between two steps whose route
    # positions bracket the zone's start.
    ego_rows = [r for r in sumo if r["crossing"] is None]
    for cid, lane in (("left", ":centre_5_0"), ("right", ":centre_1_0")):
        shape, width = geometry[lane]
        side = shape[0][1] - width / 2  # the crossing lane's southern side
        k = next(i for i, r in enumerate(ego_rows) if r["y"] >= side)
        z_in = trace["crossings"][cid]["zone"][0]
        assert ego_rows[k - 1]["p"] < z_in <= ego_rows[k]["p"] + 1e-9


def test_hope_only_meets_the_car_from_behind_the_corner_in_the_zone():
    trace = run("hope_only")
    s = trace["summary"]
    assert s["zone_conflict"] and s["sumo"]["collisions"] >= 1 and s["collision"]
    assert s["crossed"] == {"left": None, "right": None}
    left = trace["crossings"]["left"]["vehicles"]["left-1"]
    k = left["seen"].index(True)  # it saw left-1 too late to stop
    assert left["d"][k] > 0 and trace["ego"]["v"][k] > 11.0
    assert s["zone_conflict_t"] <= s["collision_t"] <= s["zone_conflict_t"] + 0.5


def test_the_safety_filter_brakes_and_crosses_without_conflict():
    trace = run("safety_filter")
    s = trace["summary"]
    assert s["sumo"]["collisions"] == 0 and not s["zone_conflict"]
    assert None not in s["crossed"].values()
    assert s["interventions"] > 0
    assert kinematic_error(trace) <= KINEMATIC_TOL


def test_band_overlap_is_the_parallelogram_of_two_straight_lanes():
    """Two straight lanes crossing at 60°: along each, the overlap spans the other's width over
    sin θ plus its own width times |cot θ|; lanes side by side share no area."""
    theta, w1, w2 = math.radians(60.0), 3.2, 3.5
    ego = [([(-50.0, 0.0), (50.0, 0.0)], 10.0, 100.0, w1)]  # along x, route from 10 m
    u = (math.cos(theta), math.sin(theta))
    other = [([(-40.0 * u[0], -40.0 * u[1]), (40.0 * u[0], 40.0 * u[1])], 0.0, 80.0, w2)]
    found = band_overlap(ego, other)
    assert found is not None
    a_lo, a_hi, b_lo, b_hi = found
    assert a_hi - a_lo == pytest.approx((w2 + w1 * abs(math.cos(theta))) / math.sin(theta))
    assert b_hi - b_lo == pytest.approx((w1 + w2 * abs(math.cos(theta))) / math.sin(theta))
    assert (a_lo + a_hi) / 2 == pytest.approx(60.0) and (b_lo + b_hi) / 2 == pytest.approx(40.0)
    beside = [([(-50.0, 3.2), (50.0, 3.2)], 0.0, 100.0, 3.2)]
    assert band_overlap(ego, beside) is None


def test_the_command_drives_the_junction_and_writes_the_trace_and_the_figure(tmp_path):
    out, png = tmp_path / "t.json", tmp_path / "run.png"
    done = hopeplan(
        "sumo", "junction", "--planner", "hope_only", "--out", str(out), "--plot", str(png)
    )
    assert done.returncode == 0, done.stderr
    assert "crossings: left not crossed, right not crossed; zone conflict: at 12." in done.stdout
    assert "SUMO: 1 collisions involving ego" in done.stdout
    trace = json.loads(out.read_text())
    assert set(trace["crossings"]) == {"left", "right"} and trace["ego_length"] == 4.5
    assert trace["summary"]["zone_conflict"]
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("crossings", "needle"),
    [
        (
            [{"id": "x", "lanes": ["nowhere_0"], "view": [[0, 5]]}],
            "crossings.0.lanes: the network ",
        ),
        ([{"id": "x", "lanes": ["west-in_0", "west-out_0"], "view": [[0, 5]]}], "no connection"),
        ([{"id": "x", "lanes": ["west-in_0"], "view": [[0, 5], [0, 6]]}], "crossings.0.view.1.0"),
        ([{"id": "x", "lanes": ["west-in_0"], "view": [[0, 5]], "zone": [1, 2]}], "unknown"),
        ([{"id": "x", "lanes": ["minor-in_0"], "view": [[0, 5]]}], "shares lane"),
        ([{"id": "x", "lanes": ["west-in_0"], "view": [[0, 5]]}], "does not cross"),
    ],
)
def test_a_bad_crossing_is_one_line_naming_it(crossings, needle):
    done = hopeplan(
        "sumo", "junction", "--until", "4.5", "--crossings", json.dumps(crossings), timeout=120
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr
