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

- **Positions** are metres along the ego's route from its front at departure. The ego's front is
  its odometer (`vehicle.getDistance`, 0 at departure). Another vehicle's rear is the ego's front
  plus the driving distance along the ego's route to that vehicle's front
  (`getDrivingDistance`; SUMO's lane position is the front bumper) less its length. Vehicles on
  edges off the ego's route, on internal junction lanes, or behind the ego on its route have no
  such position; they are left out, and the trace holds `null` for them.
- **Lanes**: the ego's lane is its current lane and the lanes it continues on (`getBestLanes`).
  A vehicle on one of those is in the ego's lane; one on the ego's edge in another lane is sent
  with its lane id, and the planner lists it as ignored.
- **The view**: `fov_end` comes from the visibility model at the ego's route position (never
  behind the ego); a vehicle is seen iff its rear is at or before it.
- **Entries**: where another edge joins the ego's route at a junction, a vehicle may enter the
  lane at any time; those junctions are the session's entry points.
- **Control**: at its departure the bridge takes the ego over (speed mode 0, lane-change mode
  0: SUMO's own car-following and lane changes off) and every step sets its speed to the plan's
  at the end of the step (`setSpeed(v_plan(t + dt))`). With SUMO's ballistic update
  (`--step-method.ballistic`, required) the ego then moves `dt (v_t + v_t+dt) / 2` a step,
  within `(a_t - a_t+dt) dt² / 12` of the plan.
- **Clock**: it plans every `t_p` of simulation time from its departure (SUMO's step length must
  divide it), from the ego's state then (its acceleration the plan's at that time); SUMO waits
  for the plan, so the sessions have no deadline unless the transport was given one.

`summary.sumo` holds what SUMO counted: `collisions` involving the ego (with
`--collision.action warn`; `--collision.mingap-factor 0` makes a collision contact, not a
breach of SUMO's own minGap), `teleports` and `arrived` vehicles.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from clients.sim.errors import SumoError
from clients.sim.scenario import limits_dict
from clients.sim.simulator import plan_state, summarize
from clients.sim.transport import InprocTransport, Session, Transport
from planner import PlannerConfig, visibility_from_dict

SCENARIOS = Path(__file__).resolve().parent / "sumo_scenarios"
INVALID = -1e9  # SUMO's driving distance to a place off the route is -2**30
MAX_SENT = 64  # vehicles an observation carries (the service's limit)


class SumoEgo:
    """One SUMO vehicle (`ego_id`) driven by the planner through `transport` (in process by
    default), on SUMO connection `traci` (the `traci` or the `libsumo` module)."""

    def __init__(self, traci: Any, ego_id: str, visibility: dict[str, Any],
                 transport: Transport | None = None, planner: str = "contingency",
                 config: dict[str, Any] | None = None, smoothing: bool = True,
                 planner_visibility: dict[str, Any] | None = None, name: str = "sumo",
                 until: float | None = None) -> None:
        """`until`: the simulation time to stop at (default: the configuration's end, else when
        no vehicle is left)."""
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
            raise SumoError(f"SUMO's step length {self.dt} s must divide the planning cycle "
                            f"t_p = {self.cfg.t_p} s")
        self.session: Session | None = None
        self.done = False
        self.step_index = 0
        self.plan: dict[str, Any] | None = None
        self.rows: dict[str, list[float]] = {k: [] for k in ("t", "p", "v", "a", "fov_end")}
        self.vehicles: dict[str, dict[str, list[Any]]] = {}
        self.cycles: list[dict[str, Any]] = []
        self.sumo = {"collisions": 0, "teleports": 0, "arrived": 0}
        self.collision_t: float | None = None
        self.entries: tuple[float, ...] = ()

    # One step --------------------------------------------------------------------------------

    def step(self) -> None:
        """Observe and (at a cycle start) plan, set the ego's speed, move SUMO one step."""
        if self.done:
            return
        traci = self.traci
        t = float(traci.simulation.getTime())
        if self.until is not None and t >= self.until - 1e-9:  # SUMO's end, or `until`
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
            raise SumoError(f"vehicle {self.ego!r} never departed")
        if self.collision_t is not None or traci.simulation.getMinExpectedNumber() == 0:
            self._finish()

    def _take_over(self) -> None:
        traci = self.traci
        traci.vehicle.setSpeedMode(self.ego, 0)
        traci.vehicle.setLaneChangeMode(self.ego, 0)
        self.entries = self._entries()
        self.session = self.transport.open_session(self.planner, self.config, self.told,
                                                   self.smoothing, self.entries)

    def _control(self, t: float) -> None:
        traci, ego = self.traci, self.ego
        p = float(traci.vehicle.getDistance(ego))
        v = float(traci.vehicle.getSpeed(ego))
        fov = max(float(self.visibility.fov_end(p)), p)
        seen, positions = self._others(p, fov)
        if self.step_index % self.steps_per_cycle == 0:
            a_now = (plan_state(self.plan["trajectory"], t - self.plan["t0"])[2]
                     if self.plan is not None else float(traci.vehicle.getAcceleration(ego)))
            obs = {"t": t, "ego": {"p": p, "v": v, "a": a_now,
                                   "lane": traci.vehicle.getLaneID(ego),
                                   "length": float(traci.vehicle.getLength(ego))},
                   "vehicles": seen, "fov_end": fov}
            assert self.session is not None
            self.plan = self.session.plan(obs)
            self.cycles.append({"t": t, "status": self.plan["status"],
                                "plan_ms": self.plan["stats"]["plan_ms"],
                                "smoothed": bool(self.plan["smoothing"].get("applied", False)),
                                "reason": self.plan.get("reason", ""),
                                "hidden_lower": self.plan["hidden"]["lower"],
                                "warnings": self.plan.get("warnings", []),
                                "ignored": self.plan.get("ignored", [])})
        assert self.plan is not None
        v_next = max(plan_state(self.plan["trajectory"], t + self.dt - self.plan["t0"])[1], 0.0)
        traci.vehicle.setSpeed(ego, v_next)
        # What SUMO applies over this step (ballistic: the mean of the two speeds moves it).
        a_step = (v_next - v) / self.dt
        for key, value in (("t", t), ("p", p), ("v", v), ("a", a_step), ("fov_end", fov)):
            self.rows[key].append(value)
        n = len(self.rows["t"])
        for vid, (x, u) in positions.items():
            rows = self.vehicles.setdefault(vid, {"p": [None] * (n - 1), "v": [None] * (n - 1),
                                                  "seen": [False] * (n - 1)})
            rows["p"].append(x)
            rows["v"].append(u)
            rows["seen"].append(bool(x <= fov))
        for vid, rows in self.vehicles.items():
            if vid not in positions:
                rows["p"].append(None)
                rows["v"].append(None)
                rows["seen"].append(False)
        self.step_index += 1

    def _others(self, p: float, fov: float
                ) -> tuple[list[dict[str, Any]], dict[str, tuple[float, float]]]:
        """The seen vehicles (an OBS's `vehicles`: ahead in the ego's lane up to the view's
        end, and beside or behind it on its edge, which the planner lists as ignored) and
        every vehicle ahead in the ego's lane (rear, speed)."""
        traci, ego = self.traci, self.ego
        lane = traci.vehicle.getLaneID(ego)
        edge = traci.vehicle.getRoadID(ego)
        path = self._lane_path(lane)
        ego_pos = float(traci.vehicle.getLanePosition(ego))
        seen, ahead = [], {}
        for vid in traci.vehicle.getIDList():
            if vid == ego:
                continue
            vlane = traci.vehicle.getLaneID(vid)
            if vlane.startswith(":"):
                continue  # on a junction's internal lane: no usable position
            length = float(traci.vehicle.getLength(vid))
            front_pos = float(traci.vehicle.getLanePosition(vid))
            speed = float(traci.vehicle.getSpeed(vid))
            d = float(traci.vehicle.getDrivingDistance(ego, traci.vehicle.getRoadID(vid),
                                                       front_pos)) if vlane in path else INVALID
            if d > INVALID:  # ahead on the ego's route, in its lane
                rear = p + d - length
                if rear >= p:
                    ahead[vid] = (rear, speed)
            elif traci.vehicle.getRoadID(vid) == edge:  # beside or behind, on the ego's edge
                rear = p + front_pos - ego_pos - length
            else:
                continue
            if rear <= fov:
                seen.append({"id": vid, "p": rear, "v": speed, "lane": vlane, "length": length})
        # At most what an OBS may hold: those ahead in the lane first, then the nearest others.
        seen.sort(key=lambda o: (o["id"] not in ahead, abs(o["p"] - p)))
        return seen[:MAX_SENT], ahead

    def _lane_path(self, lane: str) -> set[str]:
        """The ego's lane and the lanes it continues on."""
        path = {lane}
        for best in self.traci.vehicle.getBestLanes(self.ego):
            if best[0] == lane:
                path.update(best[5])
        return path

    def _entries(self) -> tuple[float, ...]:
        """Route positions where another edge joins the ego's route at a junction."""
        traci, ego = self.traci, self.ego
        route = list(traci.vehicle.getRoute(ego))
        p0 = float(traci.vehicle.getDistance(ego))
        out = []
        for prev, edge in itertools.pairwise(route):
            junction = traci.edge.getFromJunction(edge)
            others = [e for e in traci.junction.getIncomingEdges(junction)
                      if e != prev and not e.startswith(":")]
            if others:
                d = float(traci.vehicle.getDrivingDistance(ego, edge, 0.0))
                if d > INVALID:
                    out.append(p0 + d)
        return tuple(out)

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
        summary = summarize(rows, self.vehicles, self.cycles, self.dt, self.collision_t,
                            assumptions=[])
        summary["sumo"] = dict(self.sumo)
        summary["entries"] = list(self.entries)
        a = np.asarray(rows["a"])
        j = np.zeros_like(a)
        if a.size > 1:
            j[1:] = np.diff(a) / self.dt
        return {
            "scenario": self.name, "planner": self.planner, "smoothing": self.smoothing,
            "config": self.cfg.to_dict(), "environment": limits_dict(self.cfg.env_limits),
            "visibility": self.visibility.to_dict(),
            "planner_visibility": visibility_from_dict(self.told).to_dict(),
            "ego": {**rows, "j": j.tolist()}, "vehicles": self.vehicles, "cycles": self.cycles,
            "summary": summary,
        }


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
    """A shipped scenario's name (`crest`, `traffic`, `merge`) or a .sumocfg path → the
    configuration and, for a shipped one, its `visibility.json`."""
    shipped = SCENARIOS / name_or_cfg
    if shipped.is_dir():
        return next(shipped.glob("*.sumocfg")), shipped / "visibility.json"
    path = Path(name_or_cfg)
    if not path.is_file():
        names = ", ".join(sorted(p.name for p in SCENARIOS.iterdir() if p.is_dir()))
        raise SumoError(f"{name_or_cfg!r} is neither a shipped SUMO scenario ({names}) nor a "
                        "file")
    return path, None


def run_sumo(sumocfg: Path, ego_id: str, visibility: dict[str, Any],
             transport: Transport | None = None, planner: str = "contingency",
             config: dict[str, Any] | None = None, smoothing: bool = True,
             until: float | None = None, libsumo: bool = True,
             progress: Callable[[float], None] | None = None,
             planner_visibility: dict[str, Any] | None = None) -> dict[str, Any]:
    """One closed loop of `sumocfg` with `ego_id` driven by the planner → its trace.
    `libsumo` runs SUMO in this process (fast); else a SUMO process over TraCI."""
    if libsumo:
        import libsumo as traci
    else:
        import traci  # type: ignore[no-redef]
    args = [sumo_binary(), "-c", str(sumocfg), "--no-step-log", "true",
            "--duration-log.disable", "true", "--no-warnings", "true"]
    traci.start(args)
    try:
        method = traci.simulation.getOption("step-method.ballistic") \
            if hasattr(traci.simulation, "getOption") else "true"
        if str(method).lower() not in ("true", "1"):
            raise SumoError("the SUMO configuration must use the ballistic step method "
                            "(--step-method.ballistic true): the plan's speeds are exact there")
        ego = SumoEgo(traci, ego_id, visibility, transport, planner, config, smoothing,
                      planner_visibility, name=Path(sumocfg).stem, until=until)
        end = until if until is not None else float(traci.simulation.getEndTime())
        while not ego.done:
            ego.step()
            if progress and end > 0:
                progress(min(float(traci.simulation.getTime()) / end, 1.0))
        return ego.trace()
    finally:
        traci.close()
        sys.stdout.flush()
