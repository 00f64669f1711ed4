"""The SUMO bridge: a SUMO vehicle driven by the planner, lock-step with SUMO's clock.

    import libsumo as traci                      # or: import traci (a SUMO of its own)
    from clients.sim.sumo import SumoEgo
    from clients.sim.transport import InprocTransport

    traci.start(["sumo", "-c", "my.sumocfg"])
    ego = SumoEgo(traci, "ego", visibility={"kind": "range", "r": 40}, transport=InprocTransport())
    while not ego.done:
        ego.step()                                # plans every t_p, moves SUMO one step
    trace = ego.trace()                          # the project's trace format
    traci.close()

How SUMO's world becomes the planner's (one lane, positions along the ego's route):

- **Lanes**: with lane changes off, the ego drives through a fixed sequence of lanes: its
  current lane, the lanes it continues on (`getBestLanes`) and the internal lanes of the
  junctions between them (`lane.getLinks`: each connection's `via`). A vehicle on one of those
  is in the ego's lane and is sent with the ego's lane id; one beside or behind the ego on its
  edge is sent with its own, and the planner lists it as ignored; any other (another road,
  crossing a junction) is left out. An ego whose lane sequence ends before its route does is
  refused: without lane changes it would drive to the lane's end.
- **Positions** are metres along that lane sequence from the ego's front at departure. The
  ego's front is its odometer (`vehicle.getDistance`, 0 at departure); another vehicle's rear
  is the ego's front plus the lengths of the lanes between them (junctions' internal lanes
  included: SUMO's own driving distance measures a junction along another connection's
  length) plus its lane position (the front bumper) less its length. The trace holds `null`
  for a vehicle while it is not ahead in the ego's lane.
- **The view**: `fov_end` comes from the visibility model at the ego's route position (never
  behind the ego); a vehicle is seen iff its rear is at or before it.
- **Entries**: where another edge joins the ego's route at a junction, a vehicle may enter the
  lane at any time: the start of each such junction on the ego's lanes is an entry point.
- **Limits**: the planner's `ego_limits` and `v_des` are kept within what the vehicle and its
  road allow (the vType's maxSpeed, accel and decel; the lowest speed limit of the lanes
  ahead), unless its configuration says otherwise; the trace's `summary.assumptions` says what
  was changed.
- **Control**: at its departure the bridge takes the ego over (speed mode 0, lane-change mode
  0: SUMO's own car-following and lane changes off) and every step sets its speed to the plan's
  at the end of the step (`setSpeed(v_plan(t + dt))`). With SUMO's ballistic update
  (`--step-method.ballistic`, required) the ego then moves `dt (v_t + v_t+dt) / 2` a step; the
  trace's `a` is the acceleration SUMO applied over each step (`"acceleration": "step"`).
- **Clock**: it plans every `t_p` of simulation time from its departure (SUMO's step length must
  divide it), from the ego's state then (its acceleration the plan's at that time); SUMO waits
  for the plan, so the sessions have no deadline unless the transport was given one.

**Crossings** (the crossing model of `planner/crossing.py`; `crossings=`, a shipped scenario's
`crossings.json`): roads across the ego's route whose traffic has priority, each described by
its lanes, the ego's view up it and optionally its speed limit (`CrossingRoad`). What comes
from where:

- **From the scenario**: the crossing's `lanes` (normal lanes in driving order, one lane of
  traffic a crossing), its `view` — how far up the road the ego sees from the zone's near
  edge, a table over the ego's front position *relative to that edge* (negative before it),
  so that it does not depend on where the ego departs; the buildings that hide the road are
  in that table and nowhere else — and `v_max` if given.
- **From the network** (`SumoEgo._resolve`, at the ego's departure): the junctions' internal
  lanes between the crossing's lanes (each connection's `via`, as for the ego); the **zone**
  `[z_in, z_out]` on the ego's route and where it begins and ends along the crossing lanes
  (`near`, `width`): where the areas of the two lane sequences overlap, each lane the band of
  its width (`lane.getWidth`) around its shape (`band_overlap`: the overlap's corners
  projected on each lane). For lanes that cross at right angles that is the crossing lane's
  width on the ego's route and the ego lane's width on the crossing road; a body that keeps
  within its lane is in the other's lane exactly while it is in the zone. `v_max` defaults to
  the highest speed limit of the crossing's lanes. The session is told each crossing's zone,
  width, `v_max` and its view shifted to route coordinates.
- **From SUMO, every step**: a vehicle on a crossing's lanes (junction included) has
  `d = near - (start of its lane along the crossing's lanes + its lane position)` — lane
  lengths, never another edge's coordinates; its front is its lane position — and its speed
  and length; `seen` is the table at the ego's route position and a vehicle is seen iff
  `d <= seen`. One past the zone (`d < -(width + length)`) drops out of the observation; the
  trace keeps its `d` while it is on the crossing's lanes (null before and after).
- **Zone conflict** (`summary.zone_conflict`, `zone_conflict_t`), from the same geometry: the
  ego's front past `z_in` and its rear (front less its length) before `z_out` while a crossing
  vehicle has `-(width + length) <= d <= 0`. Unlike the simulator's, the run goes on after one:
  SUMO says whether the bodies touch, and a collision ends the run as before. SUMO counts a
  collision inside a junction only with `--collision.check-junctions true` (the shipped
  junction has it; without it the trace says so).
- **Trace**: `ego_length`, `crossings` (per crossing: `zone`, `width`, `v_max`, the view in
  route coordinates, its `lanes`, `seen` per step and each vehicle's `d`, `v`, `seen` per step
  and `length`), and `summary.crossed` (when the ego's rear left each zone), as the
  simulator's traces have them.

`summary.sumo` holds what SUMO counted: `collisions` involving the ego (with
`--collision.action warn`; `--collision.mingap-factor 0` makes a collision contact, not a
breach of SUMO's own minGap), `teleports` and `arrived` vehicles.
"""

from __future__ import annotations

import contextlib
import inspect
import itertools
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from clients.sim.errors import SumoError
from clients.sim.scenario import limits_dict
from clients.sim.simulator import crossing_summary, plan_state, summarize
from clients.sim.transport import InprocTransport, Session, Transport
from planner import ConfigError, PlannerConfig, visibility_from_dict
from planner.crossing import CrossingView

SCENARIOS = Path(__file__).resolve().parent / "sumo_scenarios"
MAX_SENT = 64  # vehicles an observation carries (the service's limit)
LOOKAHEAD = 2900.0  # [m] SUMO's best lanes look about 3 km ahead


Point = tuple[float, float]
LaneGeometry = tuple[Sequence[Point], float, float, float]  # shape, start, length, width
AREA_TOL = 1e-6  # [m²] lanes that only touch (side by side) share no area


@dataclass(frozen=True, slots=True)
class CrossingRoad:
    """A crossing road as a scenario describes it (`crossings.json`): its `lanes` in driving
    order (normal lanes; the junctions' internal lanes between them are found), the ego's
    view up it (`view`: `[s, seen]`, `s` the ego's front past the zone's near edge — negative
    before it — and `seen` how far up the road it sees from that edge, both metres) and
    optionally its traffic's speed limit `v_max` (default: the highest of its lanes')."""

    id: str
    lanes: tuple[str, ...]
    view: tuple[tuple[float, float], ...]
    v_max: float | None = None


def crossing_roads(items: Any) -> tuple[CrossingRoad, ...]:
    """A scenario's crossing roads from their JSON form; a bad field is a SumoError naming
    it (`crossings.{i}.{field}`). `CrossingRoad`s are taken as they are."""
    if items is None:
        return ()
    if not isinstance(items, list | tuple):
        raise SumoError("crossings: must be a list of {id, lanes, view[, v_max]}")
    out = []
    for i, item in enumerate(items):
        where = f"crossings.{i}"
        if isinstance(item, CrossingRoad):
            out.append(item)
            continue
        if not isinstance(item, dict):
            raise SumoError(f"{where}: must be an object {{id, lanes, view[, v_max]}}")
        extra = sorted(set(item) - {"id", "lanes", "view", "v_max"})
        if extra:
            raise SumoError(f"{where}.{extra[0]}: unknown field (id, lanes, view, v_max)")
        cid, lanes, view = item.get("id"), item.get("lanes"), item.get("view")
        if not isinstance(cid, str) or not 1 <= len(cid) <= 128:
            raise SumoError(f"{where}.id: must be a string of 1 to 128 characters")
        if (
            not isinstance(lanes, list)
            or not lanes
            or not all(isinstance(ln, str) and ln for ln in lanes)
        ):
            raise SumoError(f"{where}.lanes: must be a non-empty list of SUMO lane ids")
        try:
            points = CrossingView(view).points  # type: ignore[arg-type]
        except ConfigError as exc:
            field = exc.field.replace("visibility.points", "view")
            raise SumoError(f"{where}.{field}: {exc.reason}") from None
        v_max = item.get("v_max")
        if v_max is not None and (
            isinstance(v_max, bool)
            or not isinstance(v_max, int | float)
            or not 0.01 <= v_max <= 100.0
        ):
            raise SumoError(f"{where}.v_max: must be a speed in [0.01, 100] m/s")
        out.append(CrossingRoad(cid, tuple(lanes), points, None if v_max is None else float(v_max)))
    if len({c.id for c in out}) != len(out):
        raise SumoError("crossings: ids must be unique")
    return tuple(out)


@dataclass(frozen=True)
class SumoCrossing:
    """A crossing road resolved against the network and the ego's route: the lanes its
    traffic drives through (`starts`: each lane's start along them), the conflict zone
    `[z_in, z_out]` on the ego's route, where it begins along the crossing lanes (`near`)
    and its extent there (`width`), the speed limit and the view in route coordinates."""

    id: str
    starts: dict[str, float]
    z_in: float
    z_out: float
    near: float
    width: float
    v_max: float
    view: CrossingView

    def d(self, lane: str, front_pos: float) -> float:
        """A vehicle's `d`: its front's distance to the zone's near edge along the lanes."""
        return self.near - (self.starts[lane] + front_pos)

    def wire(self) -> dict[str, Any]:
        """The session's `crossings` entry."""
        return {
            "id": self.id,
            "zone": [self.z_in, self.z_out],
            "width": self.width,
            "v_max": self.v_max,
            "visibility": self.view.to_dict(),
        }


def _segments(
    lanes: Sequence[LaneGeometry],
) -> list[tuple[np.ndarray, np.ndarray, float, float, float]]:
    """Lanes' centre lines as segments `(a, b, s_a, s_b, half width)`, `s` along the lanes
    (a lane's own positions: its shape's arc scaled to its length, as SUMO measures it)."""
    out = []
    for shape, start, length, width in lanes:
        pts = [np.asarray(q, dtype=float) for q in shape]
        arcs = [0.0]
        for a, b in itertools.pairwise(pts):
            arcs.append(arcs[-1] + float(np.hypot(*(b - a))))
        scale = length / arcs[-1] if arcs[-1] > 0 else 0.0
        for k, (a, b) in enumerate(itertools.pairwise(pts)):
            if arcs[k + 1] > arcs[k]:
                out.append((a, b, start + arcs[k] * scale, start + arcs[k + 1] * scale, width / 2))
    return out


def _rectangle(a: np.ndarray, b: np.ndarray, half: float) -> list[np.ndarray]:
    """The band of half width `half` around segment `a b`, counter-clockwise."""
    u = (b - a) / float(np.hypot(*(b - a)))
    n = np.array([-u[1], u[0]]) * half
    return [a - n, b - n, b + n, a + n]


def _cross(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    return float((p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0]))


def _clip(subject: list[np.ndarray], window: list[np.ndarray]) -> list[np.ndarray]:
    """The part of convex polygon `subject` inside convex polygon `window` (both
    counter-clockwise; Sutherland–Hodgman)."""
    out = subject
    for e0, e1 in zip(window, window[1:] + window[:1], strict=True):
        if not out:
            return out
        pts, out = out, []
        for p, q in zip(pts, pts[1:] + pts[:1], strict=True):
            cp, cq = _cross(e0, e1, p), _cross(e0, e1, q)
            if cp >= 0:
                out.append(p)
            if (cp >= 0) != (cq >= 0):
                out.append(p + (q - p) * (cp / (cp - cq)))
    return out


def _area(poly: list[np.ndarray]) -> float:
    return 0.5 * abs(
        sum(_cross(np.zeros(2), p, q) for p, q in zip(poly, poly[1:] + poly[:1], strict=True))
    )


def band_overlap(
    ego: Sequence[LaneGeometry], other: Sequence[LaneGeometry]
) -> tuple[float, float, float, float] | None:
    """Where two lane sequences' areas overlap (each lane its centre line's band of the
    lane's width): `(a_lo, a_hi, b_lo, b_hi)`, the overlap's extent along each sequence
    (its corners projected on the segment they overlap), or None if they share no area. A
    body that covers its lane's width overlaps the other's area exactly while it overlaps
    `[lo, hi]` along its own lanes."""
    found: list[tuple[float, float, float, float]] = []
    for a0, a1, sa0, sa1, ha in _segments(ego):
        rect_a = _rectangle(a0, a1, ha)
        for b0, b1, sb0, sb1, hb in _segments(other):
            poly = _clip(rect_a, _rectangle(b0, b1, hb))
            if len(poly) < 3 or _area(poly) <= AREA_TOL:
                continue
            ta = [_along(q, a0, a1) for q in poly]
            tb = [_along(q, b0, b1) for q in poly]
            found.append(
                (
                    sa0 + min(ta) * (sa1 - sa0),
                    sa0 + max(ta) * (sa1 - sa0),
                    sb0 + min(tb) * (sb1 - sb0),
                    sb0 + max(tb) * (sb1 - sb0),
                )
            )
    if not found:
        return None
    lo_a, hi_a, lo_b, hi_b = zip(*found, strict=True)
    return min(lo_a), max(hi_a), min(lo_b), max(hi_b)


def _along(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Where `q` projects on segment `a b`, as a fraction of it (within [0, 1])."""
    ab = b - a
    return min(max(float(np.dot(q - a, ab) / np.dot(ab, ab)), 0.0), 1.0)


def lane_chain(traci: Any, lanes: Sequence[str], where: str = "lanes") -> list[str]:
    """`lanes` (normal lanes in driving order) with the junctions' internal lanes between
    them (each connection's `via`, and the internal lanes that follow it)."""
    known = set(traci.lane.getIDList())
    for ln in lanes:
        if ln not in known:
            raise SumoError(f"{where}: the network has no lane {ln!r}")
    chain = [lanes[0]]
    for nxt in lanes[1:]:
        cur = chain[-1]
        link = next((lk for lk in traci.lane.getLinks(cur) if lk[0] == nxt), None)
        if link is None:
            raise SumoError(f"{where}: no connection from {cur!r} to {nxt!r}")
        via = link[4]
        while via and via != nxt and len(chain) < 64:
            chain.append(via)
            links = traci.lane.getLinks(via)
            via = links[0][4] if links and links[0][0] == nxt else ""
        chain.append(nxt)
    return chain


class SumoEgo:
    """One SUMO vehicle (`ego_id`) driven by the planner through `transport` (in process by
    default), on SUMO connection `traci` (the `traci` or the `libsumo` module)."""

    def __init__(
        self,
        traci: Any,
        ego_id: str,
        visibility: dict[str, Any],
        transport: Transport | None = None,
        planner: str = "contingency",
        config: dict[str, Any] | None = None,
        smoothing: bool = True,
        planner_visibility: dict[str, Any] | None = None,
        name: str = "sumo",
        until: float | None = None,
        crossings: Any = None,
    ) -> None:
        """`until`: the simulation time to stop at (default: the configuration's end, else when
        no vehicle is left). `crossings`: the crossing roads of the ego's route whose traffic
        has priority (`crossing_roads`' JSON form, or `CrossingRoad`s)."""
        self.traci = traci
        self.ego = ego_id
        self.visibility = visibility_from_dict(visibility)
        self.told = planner_visibility if planner_visibility is not None else visibility
        self.transport = transport or InprocTransport()
        self.planner = planner
        self.config = dict(config or {})
        self.cfg = PlannerConfig.from_dict(self.config)
        self.smoothing = smoothing
        self.name = name
        end = float(traci.simulation.getEndTime())
        self.until = until if until is not None else (end if end >= 0 else None)
        self.dt = float(traci.simulation.getDeltaT())
        self.steps_per_cycle = round(self.cfg.t_p / self.dt)
        if self.steps_per_cycle < 1 or abs(self.steps_per_cycle * self.dt - self.cfg.t_p) > 1e-9:
            raise SumoError(
                f"SUMO's step length {self.dt} s must divide the planning cycle "
                f"t_p = {self.cfg.t_p} s"
            )
        self.session: Session | None = None
        self.done = False
        self.step_index = 0
        self.plan: dict[str, Any] | None = None
        self.rows: dict[str, list[float]] = {k: [] for k in ("t", "p", "v", "a", "fov_end")}
        self.vehicles: dict[str, dict[str, list[Any]]] = {}
        self.cycles: list[dict[str, Any]] = []
        self.sumo: dict[str, Any] = {"collisions": 0, "teleports": 0, "arrived": 0}
        with contextlib.suppress(Exception):  # SUMO < 1.19 cannot tell
            if str(traci.simulation.getOption("collision.action")).lower() == "none":
                self.sumo["counts_collisions"] = False
        self.collision_t: float | None = None
        self.entries: tuple[float, ...] = ()
        self._starts: dict[str, dict[str, float]] = {}
        self.notes: list[str] = []
        self.roads = crossing_roads(crossings)
        self.crossings: tuple[SumoCrossing, ...] = ()
        self.ego_length = 0.0
        self.crows: dict[str, dict[str, Any]] = {}
        self.conflict_t: float | None = None
        if (
            self.roads
            and "crossings" not in inspect.signature(self.transport.open_session).parameters
        ):
            raise SumoError(
                f"the {type(self.transport).__name__} does not carry crossings to the "
                "planner: drive a junction scenario in process"
            )

    # One step --------------------------------------------------------------------------------

    def step(self) -> None:
        """Observe and (at a cycle start) plan, set the ego's speed, move SUMO one step."""
        if self.done:
            return
        traci = self.traci
        t = float(traci.simulation.getTime())
        if self.until is not None and t >= self.until - 1e-9:  # SUMO's end, or `until`
            if self.session is None:
                raise SumoError(
                    f"vehicle {self.ego!r} did not depart before the run ended "
                    f"(t = {t:g} s): is it in the routes, and departing in time?"
                )
            self._finish()
            return
        present = self.ego in traci.vehicle.getIDList()
        if self.session is None and present:
            self._take_over()
        if self.session is not None:
            if not present:  # arrived (left the network)
                self._finish()
                return
            self._control(t)
        traci.simulationStep()
        self._count()
        if self.session is None and traci.simulation.getMinExpectedNumber() == 0:
            raise SumoError(f"vehicle {self.ego!r} never departed: is it in the routes?")
        if self.collision_t is not None or traci.simulation.getMinExpectedNumber() == 0:
            self._finish()

    def _take_over(self) -> None:
        traci = self.traci
        traci.vehicle.setSpeedMode(self.ego, 0)
        traci.vehicle.setLaneChangeMode(self.ego, 0)
        self._check_lane()
        self.entries = self._entries()
        self.config, self.notes = vehicle_limits(self.config, self._vehicle())
        self.cfg = PlannerConfig.from_dict(self.config)
        self.ego_length = float(traci.vehicle.getLength(self.ego))
        self.crossings = tuple(self._resolve(i, road) for i, road in enumerate(self.roads))
        with contextlib.suppress(Exception):  # SUMO < 1.19 cannot tell
            junctions = str(traci.simulation.getOption("collision.check-junctions")).lower()
            if self.crossings and junctions not in ("true", "1"):
                self.sumo["checks_junctions"] = False
                self.notes.append(
                    "SUMO's collision.check-junctions is off: it counts no collision inside "
                    "a junction, where crossing traffic meets the ego"
                )
        owner: dict[str, str] = {}
        for c in self.crossings:
            for ln in c.starts:
                if ln in owner:
                    raise SumoError(
                        f"crossings: {c.id!r} and {owner[ln]!r} share lane {ln!r} (a lane "
                        "belongs to one crossing)"
                    )
                owner[ln] = c.id
        self.crows = {
            c.id: {
                "zone": [c.z_in, c.z_out],
                "width": c.width,
                "v_max": c.v_max,
                "visibility": c.view.to_dict(),
                "lanes": list(c.starts),
                "seen": [],
                "vehicles": {},
            }
            for c in self.crossings
        }
        if self.crossings:
            self.session = self.transport.open_session(
                self.planner,
                self.config,
                self.told,
                self.smoothing,
                self.entries,
                crossings=tuple(c.wire() for c in self.crossings),
            )
        else:
            self.session = self.transport.open_session(
                self.planner, self.config, self.told, self.smoothing, self.entries
            )

    def _resolve(self, i: int, road: CrossingRoad) -> SumoCrossing:
        """A crossing road against the network and the ego's route: its lanes with the
        junctions' internal lanes between them, the zone where their area overlaps the area
        of the ego's lanes (`band_overlap`), its speed limit and its view in route
        coordinates."""
        traci, ego = self.traci, self.ego
        where = f"crossings.{i}"
        chain = lane_chain(traci, road.lanes, f"{where}.lanes")
        starts: dict[str, float] = {}
        d = 0.0
        for ln in chain:
            starts[ln] = d
            d += float(traci.lane.getLength(ln))
        lane = traci.vehicle.getLaneID(ego)
        mine = self._lane_starts(lane)
        shared = next((ln for ln in chain if ln in mine), None)
        if shared is not None:
            raise SumoError(
                f"{where}.lanes: crossing {road.id!r} shares lane {shared!r} with the lanes "
                f"{ego!r} drives through: a crossing road crosses the route, it does not join it"
            )
        p0 = float(traci.vehicle.getDistance(ego)) - float(traci.vehicle.getLanePosition(ego))
        found = band_overlap(
            [self._geometry(ln, p0 + s) for ln, s in mine.items()],
            [self._geometry(ln, s) for ln, s in starts.items()],
        )
        if found is None:
            raise SumoError(
                f"{where}.lanes: crossing {road.id!r} does not cross the lanes "
                f"{ego!r} drives through"
            )
        z_in, z_out, near, far = found
        v_max = road.v_max
        if v_max is None:
            v_max = max(float(traci.lane.getMaxSpeed(ln)) for ln in road.lanes)
        view = CrossingView(tuple((z_in + s, seen) for s, seen in road.view))
        return SumoCrossing(road.id, starts, z_in, z_out, near, far - near, v_max, view)

    def _geometry(self, lane: str, start: float) -> LaneGeometry:
        lanes = self.traci.lane
        return (
            [tuple(q) for q in lanes.getShape(lane)],
            start,
            float(lanes.getLength(lane)),
            float(lanes.getWidth(lane)),
        )

    def _vehicle(self) -> dict[str, float]:
        """What SUMO says the ego and its road allow: its maxSpeed, accel and decel, and the
        lowest speed limit of the lanes ahead of it."""
        traci, ego = self.traci, self.ego
        lanes = [
            ln for ln in self._lane_starts(traci.vehicle.getLaneID(ego)) if not ln.startswith(":")
        ]
        return {
            "max_speed": float(traci.vehicle.getMaxSpeed(ego)),
            "accel": float(traci.vehicle.getAccel(ego)),
            "decel": float(traci.vehicle.getDecel(ego)),
            "road_speed": min(float(traci.lane.getMaxSpeed(ln)) for ln in lanes),
        }

    def _control(self, t: float) -> None:
        traci, ego = self.traci, self.ego
        p = float(traci.vehicle.getDistance(ego))
        v = float(traci.vehicle.getSpeed(ego))
        fov = max(float(self.visibility.fov_end(p)), p)
        seen, positions = self._others(p, fov)
        crossing_obs = self._crossing_traffic(p, t) if self.crossings else []
        if self.step_index % self.steps_per_cycle == 0:
            a_now = (
                plan_state(self.plan["trajectory"], t - self.plan["t0"])[2]
                if self.plan is not None
                else float(traci.vehicle.getAcceleration(ego))
            )
            obs = {
                "t": t,
                "ego": {
                    "p": p,
                    "v": v,
                    "a": a_now,
                    "lane": traci.vehicle.getLaneID(ego),
                    "length": float(traci.vehicle.getLength(ego)),
                },
                "vehicles": seen,
                "fov_end": fov,
            }
            if self.crossings:
                obs["crossings"] = crossing_obs
            assert self.session is not None
            self.plan = self.session.plan(obs)
            self.cycles.append(
                {
                    "t": t,
                    "status": self.plan["status"],
                    "plan_ms": self.plan["stats"]["plan_ms"],
                    "smoothed": bool(self.plan["smoothing"].get("applied", False)),
                    "reason": self.plan.get("reason", ""),
                    "hidden_lower": self.plan["hidden"]["lower"],
                    "warnings": self.plan.get("warnings", []),
                    "ignored": self.plan.get("ignored", []),
                }
            )
        assert self.plan is not None
        v_next = max(plan_state(self.plan["trajectory"], t + self.dt - self.plan["t0"])[1], 0.0)
        traci.vehicle.setSpeed(ego, v_next)
        # What SUMO applies over this step (ballistic: the mean of the two speeds moves it).
        a_step = (v_next - v) / self.dt
        for key, value in (("t", t), ("p", p), ("v", v), ("a", a_step), ("fov_end", fov)):
            self.rows[key].append(value)
        n = len(self.rows["t"])
        for vid, (x, u) in positions.items():
            rows = self.vehicles.setdefault(
                vid, {"p": [None] * (n - 1), "v": [None] * (n - 1), "seen": [False] * (n - 1)}
            )
            rows["p"].append(x)
            rows["v"].append(u)
            rows["seen"].append(bool(x <= fov))
        for vid, rows in self.vehicles.items():
            if vid not in positions:
                rows["p"].append(None)
                rows["v"].append(None)
                rows["seen"].append(False)
        self.step_index += 1

    def _crossing_traffic(self, p: float, t: float) -> list[dict[str, Any]]:
        """Each crossing as an OBS reports it (its view's reach at route position `p`, and the
        vehicles on its lanes within it that have not passed the zone), its trace rows for
        this step, and whether the ego and a crossing vehicle share a zone now."""
        traci = self.traci
        n = len(self.rows["t"])  # this step's row is appended after this
        on: dict[str, list[tuple[str, float, float, float]]] = {c.id: [] for c in self.crossings}
        lanes = {ln: c for c in self.crossings for ln in c.starts}
        for vid in traci.vehicle.getIDList():
            if vid == self.ego:
                continue
            c = lanes.get(traci.vehicle.getLaneID(vid))
            if c is None:
                continue
            d = c.d(traci.vehicle.getLaneID(vid), float(traci.vehicle.getLanePosition(vid)))
            on[c.id].append(
                (vid, d, float(traci.vehicle.getSpeed(vid)), float(traci.vehicle.getLength(vid)))
            )
        ego_in = lambda c: c.z_in < p and p - self.ego_length < c.z_out  # noqa: E731
        out = []
        for c in self.crossings:
            seen = float(c.view.seen(p))
            rows = self.crows[c.id]
            rows["seen"].append(seen)
            sent: list[dict[str, Any]] = []
            for vid, d, v, length in on[c.id]:
                vr = rows["vehicles"].setdefault(
                    vid, {"d": [None] * n, "v": [None] * n, "seen": [False] * n, "length": length}
                )
                vr["d"].append(d)
                vr["v"].append(v)
                vr["seen"].append(bool(d <= seen))
                inside = -(c.width + length) <= d <= 0.0
                if inside and ego_in(c) and self.conflict_t is None:
                    self.conflict_t = t
                if d <= seen and d >= -(c.width + length):  # passed ones drop out
                    sent.append({"id": vid, "d": d, "v": v, "length": length})
            here = {vid for vid, *_ in on[c.id]}
            for vid, vr in rows["vehicles"].items():
                if vid not in here:
                    vr["d"].append(None)
                    vr["v"].append(None)
                    vr["seen"].append(False)
            sent.sort(key=lambda veh: float(veh["d"]))  # the nearest first, if they are many
            out.append({"id": c.id, "seen": seen, "vehicles": sent[:MAX_SENT]})
        return out

    def _others(
        self, p: float, fov: float
    ) -> tuple[list[dict[str, Any]], dict[str, tuple[float, float]]]:
        """The seen vehicles (an OBS's `vehicles`: ahead in the ego's lane up to the view's
        end, sent with the ego's lane; beside or behind it on its edge, with their own, which
        the planner lists as ignored) and every vehicle ahead in the ego's lane (rear, speed)."""
        traci, ego = self.traci, self.ego
        lane = traci.vehicle.getLaneID(ego)
        edge = traci.vehicle.getRoadID(ego)
        ego_pos = float(traci.vehicle.getLanePosition(ego))
        starts = self._lane_starts(lane)  # lane -> route distance of its start from the ego's
        seen, ahead = [], {}
        for vid in traci.vehicle.getIDList():
            if vid == ego:
                continue
            vlane = traci.vehicle.getLaneID(vid)
            length = float(traci.vehicle.getLength(vid))
            front_pos = float(traci.vehicle.getLanePosition(vid))
            speed = float(traci.vehicle.getSpeed(vid))
            if vlane in starts:  # on the lanes the ego drives through, junctions included
                rear = p + starts[vlane] - ego_pos + front_pos - length
                sent_lane = lane
                if rear >= p:
                    ahead[vid] = (rear, speed)
            elif traci.vehicle.getRoadID(vid) == edge:  # beside or behind, on the ego's edge
                rear, sent_lane = p + front_pos - ego_pos - length, vlane
            else:
                continue  # elsewhere (another road, crossing a junction): not in one lane
            if rear <= fov:
                seen.append({"id": vid, "p": rear, "v": speed, "lane": sent_lane, "length": length})
        # At most what an OBS may hold: those ahead in the lane first, then the nearest others.
        seen.sort(key=lambda o: (o["id"] not in ahead, abs(o["p"] - p)))
        return seen[:MAX_SENT], ahead

    def _lane_starts(self, lane: str) -> dict[str, float]:
        """The lanes the ego drives through from `lane` on — its normal lanes (its best lanes'
        continuation) and the internal lanes of the junctions between them — each with the
        distance of its start from `lane`'s start, along those very lanes (SUMO's driving
        distance measures a junction along another connection's length). Cached per lane:
        with lane changes off the sequence is fixed."""
        if lane in self._starts:
            return self._starts[lane]
        traci = self.traci
        seq = [lane]
        cur = lane
        while cur.startswith(":") and len(seq) < 16:  # out of the junction the ego is in
            links = traci.lane.getLinks(cur)
            if not links:
                break
            cur = links[0][4] or links[0][0]
            seq.append(cur)
        normal = next(
            (list(best[5]) for best in traci.vehicle.getBestLanes(self.ego) if best[0] == cur),
            [cur],
        )
        for nxt in normal[normal.index(cur) + 1 if cur in normal else 1 :]:
            seq += [*self._via(seq[-1], nxt), nxt]
        starts: dict[str, float] = {}
        d = 0.0
        for item in seq:
            starts.setdefault(item, d)
            d += float(traci.lane.getLength(item))
        self._starts[lane] = starts
        return starts

    def _via(self, lane: str, to: str) -> list[str]:
        """The internal lanes from the end of `lane` to the start of `to`."""
        out: list[str] = []
        cur = lane
        while len(out) < 16:
            link = next((ln for ln in self.traci.lane.getLinks(cur) if ln[0] == to), None)
            if link is None and cur.startswith(":"):
                link = self.traci.lane.getLinks(cur)[0] if self.traci.lane.getLinks(cur) else None
            if link is None or not link[4] or link[4] == to:
                return out
            out.append(link[4])
            cur = link[4]
        return out

    def _entries(self) -> tuple[float, ...]:
        """Route positions where another edge joins the ego's route at a junction: the start
        of the junction on the ego's lanes."""
        traci, ego = self.traci, self.ego
        lane = traci.vehicle.getLaneID(ego)
        starts = self._lane_starts(lane)
        p0 = float(traci.vehicle.getDistance(ego)) - float(traci.vehicle.getLanePosition(ego))
        route = list(traci.vehicle.getRoute(ego))
        out = []
        for prev, edge in itertools.pairwise(route):
            junction = traci.edge.getFromJunction(edge)
            others = [
                e
                for e in traci.junction.getIncomingEdges(junction)
                if e != prev and not e.startswith(":")
            ]
            end_of_prev = [
                starts[ln] + float(traci.lane.getLength(ln))
                for ln in starts
                if not ln.startswith(":") and traci.lane.getEdgeID(ln) == prev
            ]
            if others and end_of_prev:
                out.append(p0 + end_of_prev[0])
        return tuple(out)

    def _check_lane(self) -> None:
        """With lane changes off the ego stays in its lane: that lane must continue on its
        route, or the ego would drive to its end."""
        traci = self.traci
        lane = traci.vehicle.getLaneID(self.ego)
        last_edge = traci.vehicle.getRoute(self.ego)[-1]
        for best in traci.vehicle.getBestLanes(self.ego):
            if best[0] != lane:
                continue
            end = traci.lane.getEdgeID(best[5][-1]) if best[5] else ""
            # SUMO looks ahead some 3 km: a sequence that long may end short of the route.
            if not best[4] or (end != last_edge and best[1] < LOOKAHEAD):
                raise SumoError(
                    f"the lanes {self.ego!r} would follow from {lane!r} without "
                    f"changing lanes end on {end!r}, before its route does (the "
                    "bridge turns SUMO's lane changes off): let it depart on a "
                    "lane that continues (departLane), or shorten its route"
                )

    def _count(self) -> None:
        sim = self.traci.simulation
        for c in sim.getCollisions():
            if self.ego in (c.collider, c.victim):
                self.sumo["collisions"] += 1
                if self.collision_t is None:
                    self.collision_t = float(sim.getTime())
        self.sumo["teleports"] += int(sim.getStartingTeleportNumber())
        self.sumo["arrived"] += int(sim.getArrivedNumber())

    def _finish(self) -> None:
        if not self.done and self.session is not None:
            self.session.close()
        self.done = True

    # The trace ------------------------------------------------------------------------------

    def trace(self) -> dict[str, Any]:
        """The run so far in the project's trace format (docs/CONTRACTS.md), with
        `summary.sumo`."""
        rows = {k: list(v) for k, v in self.rows.items()}
        if rows["a"]:  # the last step's acceleration was never applied: hold the one before
            rows["a"][-1] = rows["a"][-2] if len(rows["a"]) > 1 else 0.0
        summary = summarize(
            rows,
            self.vehicles,
            self.cycles,
            self.dt,
            self.collision_t,
            assumptions=list(self.notes),
        )
        summary["sumo"] = dict(self.sumo)
        summary["entries"] = list(self.entries)
        if self.crossings:
            summary.update(crossing_summary(rows, self.crows, self.ego_length, self.conflict_t))
        a = np.asarray(rows["a"])
        j = np.zeros_like(a)
        if a.size > 1:
            j[1:] = np.diff(a) / self.dt
        return {
            "scenario": self.name,
            "planner": self.planner,
            "smoothing": self.smoothing,
            "acceleration": "step",  # `a` is what SUMO applied over each step (ballistic)
            "config": self.cfg.to_dict(),
            "environment": limits_dict(self.cfg.env_limits),
            "visibility": self.visibility.to_dict(),
            "planner_visibility": visibility_from_dict(self.told).to_dict(),
            "ego": {**rows, "j": j.tolist()},
            "vehicles": self.vehicles,
            "cycles": self.cycles,
            "summary": summary,
            **({"ego_length": self.ego_length, "crossings": self.crows} if self.crossings else {}),
        }


def vehicle_limits(
    config: dict[str, Any], vehicle: dict[str, float]
) -> tuple[dict[str, Any], list[str]]:
    """The planner's configuration within what the SUMO vehicle and its road allow: its speed
    limit no higher than the vType's maxSpeed and the lowest speed limit of the lanes ahead,
    its desired speed no higher than that, its accelerations within the vType's accel and
    decel. Fields the configuration gives stay as given; what was changed is said."""
    base = PlannerConfig.from_dict(config)
    lim = base.ego_limits
    given = config.get("ego_limits", {}) if isinstance(config.get("ego_limits"), dict) else {}
    cap = min(vehicle["max_speed"], vehicle["road_speed"])
    changes: dict[str, float] = {}
    if "v_max" not in given and cap < lim.v_max:
        changes["v_max"] = cap
    if "a_max" not in given and 0.0 < vehicle["accel"] < lim.a_max:
        changes["a_max"] = vehicle["accel"]
    if "a_min" not in given and 0.0 < vehicle["decel"] < -lim.a_min:
        changes["a_min"] = -vehicle["decel"]
    notes = [
        f"ego_limits.{k} {getattr(lim, k):g} -> {v:g}: what the SUMO vehicle and its road allow"
        for k, v in changes.items()
    ]
    out = {**config, "ego_limits": {**given, **changes}} if changes else dict(config)
    v_max = changes.get("v_max", lim.v_max)
    if "v_des" not in config and base.v_des > v_max:
        out["v_des"] = v_max
        notes.append(f"v_des {base.v_des:g} -> {v_max:g}: the speed limit")
    return out, notes


def sumo_binary() -> str:
    """The `sumo` program of the installed eclipse-sumo (else the one on the PATH)."""
    try:
        import sumo  # the eclipse-sumo wheel

        path = Path(sumo.SUMO_HOME) / "bin" / "sumo"
        if path.exists():
            return str(path)
    except ImportError:
        pass
    return "sumo"


def scenario_files(name_or_cfg: str) -> tuple[Path, Path | None]:
    """A shipped scenario's name (`crest`, `traffic`, `merge`, `junction`) or a .sumocfg
    path → the configuration and, for a shipped one, its `visibility.json`."""
    shipped = SCENARIOS / name_or_cfg
    if shipped.is_dir():
        return next(shipped.glob("*.sumocfg")), shipped / "visibility.json"
    path = Path(name_or_cfg)
    if not path.is_file():
        names = ", ".join(sorted(p.name for p in SCENARIOS.iterdir() if p.is_dir()))
        raise SumoError(f"{name_or_cfg!r} is neither a shipped SUMO scenario ({names}) nor a file")
    return path, None


def scenario_crossings(name_or_cfg: str) -> list[dict[str, Any]] | None:
    """A shipped scenario's crossing roads (its `crossings.json`), else None."""
    path = SCENARIOS / name_or_cfg / "crossings.json"
    if not (SCENARIOS / name_or_cfg).is_dir() or not path.is_file():
        return None
    data: list[dict[str, Any]] = json.loads(path.read_text(encoding="utf-8"))
    return data


def run_sumo(
    sumocfg: Path,
    ego_id: str,
    visibility: dict[str, Any],
    transport: Transport | None = None,
    planner: str = "contingency",
    config: dict[str, Any] | None = None,
    smoothing: bool = True,
    until: float | None = None,
    libsumo: bool = True,
    progress: Callable[[float], None] | None = None,
    planner_visibility: dict[str, Any] | None = None,
    crossings: Any = None,
) -> dict[str, Any]:
    """One closed loop of `sumocfg` with `ego_id` driven by the planner → its trace.
    `libsumo` runs SUMO in this process (fast); else a SUMO process over TraCI. `crossings`:
    the crossing roads with priority traffic (`crossing_roads`), e.g. a shipped scenario's
    (`scenario_crossings`)."""
    roads = crossing_roads(crossings)  # refused before SUMO starts
    if libsumo:
        import libsumo as traci
    else:
        import traci
    args = [
        sumo_binary(),
        "-c",
        str(sumocfg),
        "--no-step-log",
        "true",
        "--duration-log.disable",
        "true",
        "--no-warnings",
        "true",
    ]
    traci.start(args)
    try:
        method = (
            traci.simulation.getOption("step-method.ballistic")
            if hasattr(traci.simulation, "getOption")
            else "true"
        )
        if str(method).lower() not in ("true", "1"):
            raise SumoError(
                "the SUMO configuration must use the ballistic step method "
                "(--step-method.ballistic true): the plan's speeds are exact there"
            )
        ego = SumoEgo(
            traci,
            ego_id,
            visibility,
            transport,
            planner,
            config,
            smoothing,
            planner_visibility,
            name=Path(sumocfg).stem,
            until=until,
            crossings=roads,
        )
        end = until if until is not None else float(traci.simulation.getEndTime())
        while not ego.done:
            ego.step()
            if progress and end > 0:
                progress(min(float(traci.simulation.getTime()) / end, 1.0))
        return ego.trace()
    finally:
        traci.close()
        sys.stdout.flush()
