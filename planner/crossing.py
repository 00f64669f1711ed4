"""Crossings: conflict zones on the ego's path whose crossing traffic has priority.

A crossing has a conflict zone `[z_in, z_out]` on the ego's path (positions along it). The ego
occupies the zone while its front is past `z_in` and its rear (front minus `length`) before
`z_out`. A crossing vehicle is described by `d`, the distance of its front to the zone's near
edge along the crossing road (it approaches: `d` falls), its speed `v ∈ [0, v_max]` and its
`length`; it occupies the zone while `-(width + length) ≤ d ≤ 0`. Once past the zone
(`d < -(width + length)`) it never returns.

**View.** How far up the crossing road the ego sees is a function of its own position
(`CrossingView`, a table): a crossing vehicle is seen iff `d ≤ seen(p_ego)`; the zone and what
lies beyond it are in sight.

**Hidden set** (`CrossingTracker`). Up the road beyond what is seen a vehicle may hide at any
speed up to `v_max`; what the ego knows is the near edge `h` of where one can be:
`h ← max(h − v_max Δt, seen)` at every observation (`advance_hidden`) — it advances toward the
zone while unseen, never behind what is seen now. A vehicle that was seen and is not seen now
(the view shrank) keeps its own reachable set (`CrossingTracked`): beyond the view's end, no
nearer than it can have come, no faster than it can have become.

**Fallbacks.** From any state the ego has two ways out of a crossing, and the planner needs one
of them safe for every crossing at once (`motion_*`): *stop* — hold the acceleration one
cycle, then brake at `a_min` — and *clear through crossing k* — hold one cycle, accelerate at
`a_max` (to `v_max`) until the rear has left crossing `k`'s zone, then brake. A motion is safe
for crossing `j` (`planner.conflict.crossings_clear`) when it comes to rest with its front
`min_gap` before `z_in`, or its rear is past `z_out` by the earliest time any crossing vehicle
can reach the zone (`arrival_time`: a hidden one at `v_max` from `h`, a seen one accelerating
at `a_max` from its state; one in the zone now, at once). A vehicle may stop anywhere, also in
the zone, so no later time is safe. Both motions are held to the ego-lane checks as the stop
alone was.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from planner.errors import ConfigError
from planner.errors import checked_number as _num
from planner.margins import POSITION_SLACK, TIME_SLACK
from planner.reach import MARGIN, hold_time

EGO_LENGTH = 4.5  # [m] the ego's length when the observation does not give one
VEHICLE_LENGTH = 4.5  # [m] a crossing vehicle's length when not given
MAX_CROSSINGS = 8
D_MAX = 1e4  # [m] the largest distance along a crossing road
SPEED_ROOM = 1e-9  # [m/s] a speed this close to v_max accelerates no more (for a rounding)


@dataclass(frozen=True)
class CrossingView:
    """How far up the crossing road the ego sees [m from the zone's near edge], piecewise
    linear in the ego's front position through `points` (`[p_ego, seen]`), held beyond its
    ends."""

    points: tuple[tuple[float, float], ...]
    _xp: np.ndarray = field(init=False, repr=False, compare=False)
    _fp: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = self.points
        if not isinstance(pts, list | tuple) or not 1 <= len(pts) <= 10000:
            raise ConfigError("visibility.points", "must be a list of 1 to 10000 [p_ego, seen]")
        clean: list[tuple[float, float]] = []
        for i, pt in enumerate(pts):
            if not isinstance(pt, list | tuple) or len(pt) != 2:
                raise ConfigError(f"visibility.points.{i}", "must be a pair [p_ego, seen]")
            p = _num(f"visibility.points.{i}.0", pt[0], -1e6, 1e6)
            s = _num(f"visibility.points.{i}.1", pt[1], 0.0, D_MAX)
            if clean and p <= clean[-1][0]:
                raise ConfigError(f"visibility.points.{i}.0", "p_ego must increase strictly")
            clean.append((p, s))
        object.__setattr__(self, "points", tuple(clean))
        object.__setattr__(self, "_xp", np.array([q[0] for q in clean]))
        object.__setattr__(self, "_fp", np.array([q[1] for q in clean]))

    def seen(self, p: Any) -> Any:
        out = np.interp(p, self._xp, self._fp)
        return out if np.ndim(p) else float(out)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "table", "points": [list(q) for q in self.points]}


@dataclass(frozen=True)
class Crossing:
    """A crossing's geometry and view, fixed for a session (see the module doc)."""

    id: str
    z_in: float
    z_out: float
    width: float
    v_max: float
    view: CrossingView

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not 1 <= len(self.id) <= 128:
            raise ConfigError("id", "must be a string of 1 to 128 characters")
        object.__setattr__(self, "z_in", _num("zone.0", self.z_in, -1e6, 1e6))
        object.__setattr__(self, "z_out", _num("zone.1", self.z_out, -1e6, 1e6))
        if not self.z_out > self.z_in:
            raise ConfigError("zone", f"must be [z_in, z_out] with z_out > z_in, got {self.zone}")
        object.__setattr__(self, "width", _num("width", self.width, 0.0, 1000.0))
        object.__setattr__(self, "v_max", _num("v_max", self.v_max, 0.01, 100.0))

    @property
    def zone(self) -> list[float]:
        return [self.z_in, self.z_out]

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "zone": self.zone,
            "width": self.width,
            "v_max": self.v_max,
            "visibility": self.view.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Crossing:
        """From the wire's form (`docs/CONTRACTS.md`): `id, zone, width, v_max, visibility`."""
        vis = data.get("visibility")
        if not isinstance(vis, dict) or vis.get("kind") != "table":
            raise ConfigError("visibility", "must be a table: {'kind': 'table', 'points': [...]}")
        zone = data.get("zone")
        if not isinstance(zone, list | tuple) or len(zone) != 2:
            raise ConfigError("zone", "must be [z_in, z_out]")
        return cls(
            data.get("id"),  # type: ignore[arg-type]
            zone[0],
            zone[1],
            data.get("width", 0.0),
            data.get("v_max"),  # type: ignore[arg-type]
            CrossingView(vis.get("points")),  # type: ignore[arg-type]
        )


def in_zone_order(crossings: tuple[Crossing, ...]) -> tuple[Crossing, ...]:
    """The crossings in the order of their zones along the path: the order of the clearing
    fallbacks, and the one planners, trackers and the wire keep."""
    return tuple(sorted(crossings, key=lambda c: (c.z_out, c.z_in)))


def crossings_from_dicts(items: Any) -> tuple[Crossing, ...]:
    """A session's crossings; a bad field is named `crossings.{i}.{field}`."""
    if items is None:
        return ()
    if not isinstance(items, list | tuple) or len(items) > MAX_CROSSINGS:
        raise ConfigError("crossings", f"must be a list of at most {MAX_CROSSINGS} crossings")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ConfigError(f"crossings.{i}", "must be an object")
        try:
            out.append(Crossing.from_dict(item))
        except ConfigError as exc:
            raise ConfigError(f"crossings.{i}.{exc.field}", exc.reason) from None
    ids = [c.id for c in out]
    if len(set(ids)) != len(ids):
        raise ConfigError("crossings", "ids must be unique")
    return tuple(out)


@dataclass(frozen=True, slots=True)
class CrossingVehicle:
    """A seen crossing vehicle: front distance `d` to the zone's near edge [m], speed `v`,
    `length` [m]."""

    id: str
    d: float
    v: float
    length: float = VEHICLE_LENGTH

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not 1 <= len(self.id) <= 128:
            raise ConfigError("id", "must be a string of 1 to 128 characters")
        object.__setattr__(self, "d", _num("d", self.d, -D_MAX, D_MAX))
        object.__setattr__(self, "v", _num("v", self.v, 0.0, 100.0))
        object.__setattr__(self, "length", _num("length", self.length, 0.0, 100.0))

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "d": self.d, "v": self.v, "length": self.length}


@dataclass(frozen=True, slots=True)
class CrossingObs:
    """What one observation shows of a crossing: the vehicles seen on it and, optionally, how
    far up its road the view reaches now (`seen`; else the crossing's view model says)."""

    id: str
    vehicles: tuple[CrossingVehicle, ...] = ()
    seen: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not 1 <= len(self.id) <= 128:
            raise ConfigError("id", "must be a string of 1 to 128 characters")
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        if self.seen is not None:
            object.__setattr__(self, "seen", _num("seen", self.seen, 0.0, D_MAX))
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ConfigError("vehicles", "ids must be unique")


def crossing_obs_from_dicts(items: Any) -> tuple[CrossingObs, ...]:
    """An observation's `crossings` (`[{id, seen?, vehicles: [{id, d, v, length?}]}]`); a bad
    field is named `crossings.{i}.{field}`."""
    if items is None:
        return ()
    if not isinstance(items, list | tuple) or len(items) > MAX_CROSSINGS:
        raise ConfigError("crossings", f"must be a list of at most {MAX_CROSSINGS}")
    out = []
    for i, item in enumerate(items):
        where = f"crossings.{i}"
        if not isinstance(item, dict):
            raise ConfigError(where, "must be an object")
        vehicles = []
        listed = item.get("vehicles", [])
        if not isinstance(listed, list | tuple):
            raise ConfigError(f"{where}.vehicles", "must be a list of vehicles")
        for k, vd in enumerate(listed):
            try:
                vehicles.append(
                    CrossingVehicle(
                        vd.get("id"), vd.get("d"), vd.get("v"), vd.get("length", VEHICLE_LENGTH)
                    )
                )
            except (ConfigError, AttributeError) as exc:
                reason = exc.reason if isinstance(exc, ConfigError) else "must be an object"
                name = exc.field if isinstance(exc, ConfigError) else ""
                raise ConfigError(f"{where}.vehicles.{k}.{name}".rstrip("."), reason) from None
        try:
            out.append(CrossingObs(item.get("id", ""), tuple(vehicles), item.get("seen")))
        except ConfigError as exc:
            raise ConfigError(f"{where}.{exc.field}", exc.reason) from None
    return tuple(out)


# The hidden set ------------------------------------------------------------------------------


def advance_hidden(h: Any, dt: Any, seen: Any, v_max: float) -> Any:
    """The hidden set's near edge after `dt` unseen, then a view reaching `seen`: it advances
    toward the zone at `v_max`, and what is seen now is empty (up to `POSITION_SLACK`). The
    tree's hoped-for world advances the edge by the same rule
    (`planner.crossing_checks.hidden_along`, unrolled over a segment's instants), so that a
    branch's prediction of the edge is what the next cycle's tracker will hold, to rounding."""
    return np.maximum(h - v_max * dt, seen - POSITION_SLACK)


def nearest_reach(d: float, v: float, tau: float, a_max: float, v_cap: float) -> float:
    """The least `d` a crossing vehicle seen at `(d, v)` can have after `tau`: accelerating at
    `a_max` up to `v_cap` toward the zone."""
    v = min(v, v_cap)
    s = min(tau, max(v_cap - v, 0.0) / a_max)
    return d - (v * s + 0.5 * a_max * s * s + v_cap * (tau - s))


@dataclass(frozen=True, slots=True)
class CrossingTracked:
    """A crossing vehicle seen before and hidden now (the view shrank): its front is at `d_min`
    or beyond and at most at `d_max` (where it was last seen: it never reverses), at a speed of
    at most `v_max` [m, m/s]; last seen at `t_seen` [s]."""

    id: str
    d_min: float
    v_max: float
    d_max: float
    t_seen: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class CrossingBelief:
    """What the tracker holds of one crossing: the hidden set's near edge `hidden` [m], the
    speed limit it assumes (`v_max`, widened to every faster speed seen), the seen vehicles
    that have not left the zone, the vehicles seen before and hidden now (`tracked`), and what
    did not fit (`warnings`: `(code, message)`, the codes of `planner.tracker`'s warnings)."""

    id: str
    hidden: float
    v_max: float
    vehicles: tuple[CrossingVehicle, ...] = ()
    warnings: tuple[tuple[str, str], ...] = ()
    tracked: tuple[CrossingTracked, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "hidden": self.hidden,
            "v_max": self.v_max,
            "vehicles": [v.to_dict() for v in self.vehicles],
            "tracked": [v.to_dict() for v in self.tracked],
        }


class CrossingTracker:
    """The hidden set of one crossing between observations (see the module doc), and the
    vehicles it saw that are hidden now.

    A vehicle seen at `(d, v)` and not seen since keeps its own reachable set
    (`CrossingTracked`): it is no nearer than `d_min`, which approaches the zone as fast as it
    can (accelerating at `a_max` up to the speed limit from its bound `v_max`, which grows as
    well), is raised to the view's end at every observation that does not show it, and no
    farther than where it was seen. It leaves the belief when it is seen again, when the view
    reaches past `d_max` (it showed every place the vehicle could be: it has passed the zone),
    or when the hidden set's edge reaches `d_min` (the hidden set, at any speed up to the
    limit, holds it already). Folding it into the hidden set at once would forget its speed: a
    vehicle waiting behind a corner that hides it again would become one arriving at the speed
    limit from there, earlier than any plan could have prepared for.

    **Guarantee.** If every crossing vehicle moves toward the zone at a speed of at most the
    tracker's `v_max` (the crossing's, widened to every faster speed seen) and accelerates at
    most `a_max`, keeps its id, and perception is perfect up to `seen`, then after every update
    every vehicle on the crossing road that is not seen now and has not passed the zone has its
    front at `d ≥ hidden`, or is a `tracked` one within its bounds.
    (`tests/planner/test_crossing.py` checks it over random worlds with views that shrink.)
    """

    def __init__(self, crossing: Crossing, a_max: float) -> None:
        self.crossing = crossing
        self.a_max = a_max
        self.v_cap = crossing.v_max
        self.hidden = math.inf
        self.t: float | None = None
        self.last: dict[str, tuple[float, float]] = {}  # id -> (d, v) at self.t
        self.tracked: dict[str, CrossingTracked] = {}

    def update(self, t: float, p_ego: float, obs: CrossingObs | None) -> CrossingBelief:
        c = self.crossing
        seen = float(c.view.seen(p_ego)) if obs is None or obs.seen is None else obs.seen
        # A vehicle past the zone has left for good: nothing to track or check of it.
        vehicles = tuple(
            v for v in (() if obs is None else obs.vehicles) if v.d >= -(c.width + v.length)
        )
        notes: list[tuple[str, str]] = []
        for veh in vehicles:
            if veh.v > self.v_cap:
                notes.append(
                    (
                        "speed_above_limit",
                        f"crossing {c.id}: vehicle {veh.id} at {veh.v} m/s exceeds v_max = "
                        f"{self.v_cap} m/s; assumed possible from now on",
                    )
                )
                self.v_cap = veh.v
        now = {v.id for v in vehicles}
        if self.t is None:
            hidden = seen - POSITION_SLACK
        else:
            # What may have happened since, over the time elapsed: the stamps' difference, and
            # each stamp may be off by TIME_SLACK (as in planner.tracker).
            dt = t - self.t
            grow = dt + 2.0 * TIME_SLACK if dt > 0 else 0.0
            hidden = float(advance_hidden(self.hidden, grow, seen, self.v_cap))
            self._follow(grow, self.t, seen, now, hidden)
            for veh in vehicles:
                notes += self._check(veh, grow)
        for vid in now:
            self.tracked.pop(vid, None)
        self.hidden, self.t = hidden, t
        self.last = {v.id: (v.d, v.v) for v in vehicles}
        return CrossingBelief(
            c.id, hidden, self.v_cap, vehicles, tuple(notes), tuple(self.tracked.values())
        )

    def _follow(self, dt: float, t_last: float, seen: float, now: set[str], hidden: float) -> None:
        """Advance the hidden vehicles' bounds by `dt` (those that vanished just now from their
        observation at `t_last`), raise them to the view's end `seen`, and drop what has left."""
        moved: dict[str, CrossingTracked] = {}
        starts = [
            CrossingTracked(vid, d, v, d, t_last)
            for vid, (d, v) in self.last.items()
            if vid not in now
        ]
        for b in [*self.tracked.values(), *starts]:
            d_min = nearest_reach(b.d_min, b.v_max, dt, self.a_max, self.v_cap)
            v_up = min(b.v_max + self.a_max * dt, self.v_cap)
            if b.id in now:  # seen again: kept until its observation is checked against it
                moved[b.id] = CrossingTracked(b.id, d_min, v_up, b.d_max, b.t_seen)
                continue
            d_min = max(d_min, seen - POSITION_SLACK)  # it is beyond the view's end
            if seen - POSITION_SLACK > b.d_max + POSITION_SLACK:
                continue  # the view showed every place it could be: it has passed the zone
            if hidden <= d_min:
                continue  # the hidden set holds it (any speed up to the limit)
            moved[b.id] = CrossingTracked(b.id, d_min, v_up, b.d_max, b.t_seen)
        self.tracked = moved

    def _check(self, veh: CrossingVehicle, dt: float) -> list[tuple[str, str]]:
        """A seen vehicle against what it could have done since the last observation."""
        c = self.crossing
        before = self.last.get(veh.id)
        if before is not None:
            d0, v0 = before
            far_end = d0
        elif veh.id in self.tracked:  # seen again: within its (just advanced) bounds
            b = self.tracked[veh.id]
            d0, v0, far_end = b.d_min, b.v_max, b.d_max
        else:
            if veh.d < self.hidden - self.v_cap * dt - POSITION_SLACK:
                return [
                    (
                        "unexpected_participant",
                        f"crossing {c.id}: vehicle {veh.id} appeared at d = {veh.d} m, "
                        "where nothing could hide",
                    )
                ]
            return []
        # (a tracked vehicle's bound is advanced to now already)
        near = nearest_reach(d0, v0, dt, self.a_max, self.v_cap) if before is not None else d0
        if veh.d < near - POSITION_SLACK or veh.d > far_end + POSITION_SLACK:
            return [
                (
                    "implausible_motion",
                    f"crossing {c.id}: vehicle {veh.id} seen at d = {veh.d} m, outside "
                    f"what it could reach from d = {d0} m",
                )
            ]
        return []


# The tree's view of a crossing -----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CrossingWorld:
    """One crossing as the tree plans against it, at the tree's root time: its geometry and
    view, the hidden set's edge `h0` now, the seen vehicles (`d, v, length`), the limits the
    crossing's traffic is assumed to keep (`v_max`, `a_max`)."""

    z_in: float
    z_out: float
    width: float
    v_max: float
    a_max: float
    view: CrossingView
    h0: float
    d: np.ndarray
    v: np.ndarray
    length: np.ndarray
    tracked_d: np.ndarray = field(default_factory=lambda: np.zeros(0))  # their d_min [m]
    tracked_v: np.ndarray = field(default_factory=lambda: np.zeros(0))  # their v_max [m/s]

    @classmethod
    def of(cls, crossing: Crossing, belief: CrossingBelief, a_max: float) -> CrossingWorld:
        return cls(
            crossing.z_in,
            crossing.z_out,
            crossing.width,
            belief.v_max,
            a_max,
            crossing.view,
            belief.hidden,
            np.array([v.d for v in belief.vehicles], dtype=float),
            np.array([v.v for v in belief.vehicles], dtype=float),
            np.array([v.length for v in belief.vehicles], dtype=float),
            np.array([b.d_min for b in belief.tracked], dtype=float),
            np.array([b.v_max for b in belief.tracked], dtype=float),
        )

    def stop_line(self, gap: float) -> float:
        """The farthest the ego's front may come to rest and still rest `gap` before the zone
        (the one rule of the fallbacks, the tree's shortcuts and the QP's bounds)."""
        return self.z_in - gap - MARGIN

    def exit(self, ego_length: float) -> float:
        """Where the ego's front is once its rear has left the zone: the clearing target."""
        return self.z_out + ego_length + MARGIN

    def windows(self) -> tuple[np.ndarray, np.ndarray]:
        """Each seen vehicle's zone occupancy `[t_a, t_b]` at constant speed (relative to the
        root; empty, `t_a > t_b`, if it never occupies the zone)."""
        far = -(self.width + self.length)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t_a = np.where(self.v > 0, self.d / self.v, np.where(self.d <= 0, -np.inf, np.inf))
            t_b = np.where(
                self.v > 0, (self.d - far) / self.v, np.where(self.d >= far, np.inf, -np.inf)
            )
        return t_a, t_b

    def arrival(self, tau: Any, h: Any, t_p: float | None = None) -> Any:
        """The earliest time after relative time `tau` (array) that any crossing vehicle of the
        hoped-for world can reach the zone: the hidden edge `h` (same shape) at `v_max`, the
        seen ones from their constant-speed prediction at `tau`, accelerating, the tracked ones
        from their bounds as the tracker will advance them by then (observing once a cycle
        `t_p`, if given, it allows `2 TIME_SLACK` more a cycle)."""
        out = np.maximum(h, 0.0) / self.v_max
        grown = tau if t_p is None else np.asarray(tau) * (1.0 + 2.0 * TIME_SLACK / t_p)
        for d, v, ln in zip(self.d.tolist(), self.v.tolist(), self.length.tolist(), strict=True):
            out = np.minimum(
                out, arrival_time(d - v * tau, v, self.v_max, self.a_max, self.width + ln)
            )
        # Hidden vehicles seen before: from their own bounds now, however the branch goes on
        # (hope says nothing of them).
        for d, v in zip(self.tracked_d.tolist(), self.tracked_v.tolist(), strict=True):
            t_now = arrival_time(d, v, self.v_max, self.a_max, np.inf)
            out = np.minimum(out, np.maximum(t_now - grown, 0.0))
        return out

    def arrival_floor(self, h: np.ndarray, start: float, T: float, t_p: float) -> np.ndarray:
        """A lower bound on the absolute time `t + arrival(t)` over every planning instant `t`
        of `(start, start + T]`, for branches whose hidden edge is `h` (rows) at `start`, in
        the hoped-for world (the edges `planner.crossing_checks.hidden_along` advances,
        observing once a cycle `t_p`). The earliest arrival only recedes as a branch goes on, up
        to the time allowance:

        - the hidden edge advances at most `v_max` per second allowed for, so
          `t + h(t) / v_max ≥ start + h / v_max - (stretch - 1) (t - start)`;
        - a seen vehicle keeps its speed, and the earliest arrival from a later point of its
          own path is no earlier than from the start's;
        - a tracked one arrives `max(t_now - t stretch, 0)` after `t`, no earlier than
          `t_now - (stretch - 1) t`.

        (`1e-9` s less, for rounding.)"""
        slack = 2.0 * TIME_SLACK / t_p  # the stretch, less 1
        out = start + np.asarray(h, dtype=float) / self.v_max - slack * T
        for d, v, ln in zip(self.d.tolist(), self.v.tolist(), self.length.tolist(), strict=True):
            first = arrival_time(d - v * start, v, self.v_max, self.a_max, self.width + ln)
            out = np.minimum(out, start + float(first))
        for d, v in zip(self.tracked_d.tolist(), self.tracked_v.tolist(), strict=True):
            t_now = float(arrival_time(d, v, self.v_max, self.a_max, np.inf))
            out = np.minimum(out, t_now - slack * (start + T))
        return out - 1e-9


def arrival_time(d: Any, v: float, v_max: float, a_max: float, extent: float) -> Any:
    """The earliest time a crossing vehicle at `(d, v)` can have its front at the zone,
    accelerating at `a_max` up to `max(v_max, v)`: 0 if it is in the zone already, never
    (inf) once past it (`d < -extent`)."""
    d = np.asarray(d, dtype=float)
    out = time_to_cover(np.maximum(d, 0.0), v, a_max, max(v_max, v))
    return np.where(d < -extent, np.inf, out)


def accelerated(v: Any, s: Any, a_max: float, v_cap: float) -> tuple[Any, Any]:
    """Distance and speed after `s ≥ 0` of accelerating at `a_max` up to `v_cap` from the
    speed `v ≤ v_cap` (`time_to_cover`'s inverse)."""
    s1 = np.minimum(s, (v_cap - v) / a_max)
    return v * s1 + 0.5 * a_max * s1 * s1 + v_cap * (s - s1), np.minimum(v + a_max * s, v_cap)


def time_to_cover(d: Any, v: Any, a_max: float, v_cap: float) -> Any:
    """How long covering the distance `d ≥ 0` takes from the speed `v ≤ v_cap`, accelerating
    at `a_max` up to `v_cap` (crossing vehicles to the zone, the ego to a clearing target)."""
    t1 = (v_cap - v) / a_max
    d1 = v * t1 + 0.5 * a_max * t1 * t1
    return np.where(d <= d1, (np.sqrt(v * v + 2.0 * a_max * d) - v) / a_max, t1 + (d - d1) / v_cap)


def hope_conflict(
    position_at: Any, start: float, T: float, cw: CrossingWorld, ego_length: float
) -> np.ndarray:
    """Rows whose motion over relative times `[start, start + T]` (`position_at(local)`, rows ×
    times; positions never decrease) occupies the zone while a seen vehicle at constant speed
    does: exactly, as the positions over an interval fill `[p(first), p(last)]`."""
    bad: np.ndarray | None = None
    t_a, t_b = cw.windows()
    for a, b in zip(t_a.tolist(), t_b.tolist(), strict=True):
        lo, hi = max(a - start, 0.0), min(b - start, T)
        if lo > hi:
            continue
        p = position_at(np.array([lo, hi]))
        here = (p[:, 1] > cw.z_in - MARGIN) & (p[:, 0] < cw.z_out + ego_length + MARGIN)
        bad = here if bad is None else bad | here
    return bad if bad is not None else np.zeros(0, dtype=bool)


# The fallback motions ------------------------------------------------------------------------


def held(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, t_hold: float, v_max: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Holding `a` for `t_hold` from `(p, v)`, the speed kept in `[0, v_max]`: how long the
    acceleration lasts (`hold_time`), where that leaves the front, the speed from then on and
    where the hold ends, `(t_a, p_a, v_h, p_h)`."""
    t_a = hold_time(v, a, t_hold, v_max)
    v_h = np.clip(v + a * t_a, 0.0, v_max)
    p_a = p + t_a * (v + 0.5 * a * t_a)
    return t_a, p_a, v_h, p_a + v_h * (t_hold - t_a)


@dataclass(frozen=True, slots=True)
class Motion:
    """A fallback from `(p, v, a)` (arrays): hold `a` for `t_hold` (speed kept in
    `[0, v_max]`), accelerate at `a_max` up to `v_max` until the first multiple of `step`
    (after the hold) at which the front has reached `x_clear`, then brake at `a_min` to rest.
    `x_clear = -inf` is the stop fallback (it brakes right after the hold).

    Braking begins on the cycle grid so that the plan of the next cycle, one `step` later,
    continues the same motion: one cycle of accelerating (the tree's accelerate action) and
    the same fallback from there, or the brake action once it is due. Where the hold ends and
    braking begins is worked out once, on construction (the checks ask for both many times)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    t_hold: float
    x_clear: float
    v_max: float
    a_min: float
    a_max: float
    step: float
    _hold: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False)
    _brake: tuple[np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t_a, p_a, v_h, p_h = held(self.p, self.v, self.a, self.t_hold, self.v_max)
        # (a frozen dataclass sets its derived fields once, here)
        object.__setattr__(self, "_hold", (t_a, p_a, v_h))
        if not math.isfinite(self.x_clear):
            brake = (np.full_like(p_h, self.t_hold), p_h, v_h)
        else:
            s = time_to_cover(np.maximum(self.x_clear - p_h, 0.0), v_h, self.a_max, self.v_max)
            s = np.ceil(s / self.step - 1e-9) * self.step
            dist, v_b = self._accel(v_h, s)
            brake = (self.t_hold + s, p_h + dist, v_b)
        object.__setattr__(self, "_brake", brake)

    def _accel(self, v_h: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance and speed after `s` of accelerating at `a_max` up to `v_max` from `v_h`."""
        return accelerated(v_h, s, self.a_max, self.v_max)

    def brake_start(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(τ_b, p_b, v_b)`: when (after the start), where and how fast braking begins."""
        return self._brake

    def rest(self) -> np.ndarray:
        _, p_b, v_b = self._brake
        return p_b + v_b * v_b / (-2.0 * self.a_min)

    def state_at(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(p, v, a)` at time `tau` after the start (broadcast against the state arrays)."""
        t_a, _, v_h = self._hold
        tau = np.asarray(tau, dtype=float)
        t_b, _, v_b = self._brake
        in_a = tau < t_a
        v_hold = np.where(in_a, self.v + self.a * np.minimum(tau, t_a), v_h)
        a_hold = np.where(in_a, self.a, 0.0)
        _, v_acc = self._accel(v_h, np.clip(tau - self.t_hold, 0.0, t_b - self.t_hold))
        a_acc = np.where(v_acc < self.v_max - SPEED_ROOM, self.a_max, 0.0)
        sb = np.minimum(np.maximum(tau - t_b, 0.0), v_b / -self.a_min)
        v_brk = np.maximum(v_b + self.a_min * sb, 0.0)
        a_brk = np.where(tau - t_b < v_b / -self.a_min, self.a_min, 0.0)  # (not v: rounding)
        hold, acc = tau < self.t_hold, tau < t_b
        pick = lambda x, y, z: np.where(hold, x, np.where(acc, y, z))  # noqa: E731
        return self.position_at(tau), pick(v_hold, v_acc, v_brk), pick(a_hold, a_acc, a_brk)

    def position_at(self, tau: np.ndarray) -> np.ndarray:
        """The front position at `tau` after the start (`state_at`'s, without the rest): the
        start plus what each phase has covered by then, without branches (the hot path of the
        crossing checks: some 20 000 states a plan)."""
        t_a, _, v_h = self._hold
        tau = np.asarray(tau, dtype=float)
        t_b, _, v_b = self._brake
        s0 = np.minimum(tau, t_a)
        held = np.minimum(np.maximum(tau, t_a), self.t_hold) - t_a
        pos = self.p + s0 * (self.v + 0.5 * self.a * s0) + v_h * held
        if math.isfinite(self.x_clear):  # the stop does not accelerate
            s = np.minimum(np.maximum(tau - self.t_hold, 0.0), t_b - self.t_hold)
            pos = pos + self._accel(v_h, s)[0]
        sb = np.minimum(np.maximum(tau - t_b, 0.0), v_b / -self.a_min)
        return pos + sb * (v_b + 0.5 * self.a_min * sb)
