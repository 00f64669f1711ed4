"""States and observations the planner consumes (SI units, positions along the ego lane).

An observation may carry what a simulator naturally has: vehicles behind the ego (followers),
vehicles in other lanes, lengths. The planner plans against the vehicles *ahead in the ego's
lane* (`Observation.ahead`) and lists the others with the reason it leaves them out
(`Observation.ignored`):

- a vehicle whose `lane` is given and differs from the ego's `lane` is in another lane;
- a vehicle whose rear is behind the ego's front is behind the ego — unless the two overlap
  (its front, `p + length`, is ahead of the ego's rear, `p - length`): that is a contact
  (`Observation.contacts`), and the plan brakes and says so.

A length that is not given is taken as zero (a vehicle is its rear; the ego its front), so a
contact is only recognised where a length says it. Lanes are compared as text (`2` and `"2"`
are one lane); a vehicle or ego without a lane is in the ego's lane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from planner.crossing import CrossingObs
from planner.errors import ConfigError
from planner.errors import checked_number as _num

Lane = str | int | None


def _lane(where: str, lane: object) -> str | None:
    if lane is None:
        return None
    if isinstance(lane, bool) or not isinstance(lane, str | int):
        raise ConfigError(where, "must be a lane id (a string or an integer)")
    text = str(lane)
    if not 1 <= len(text) <= 128:
        raise ConfigError(where, "must be 1 to 128 characters")
    return text


def _length(where: str, length: float | None) -> float | None:
    return None if length is None else _num(where, length, 0.0, 100.0)


@dataclass(frozen=True, slots=True)
class EgoState:
    """Ego front position `p` [m], velocity `v` [m/s], acceleration `a` [m/s²]; optionally its
    `lane` and `length` [m]."""

    p: float
    v: float
    a: float = 0.0
    lane: Lane = None
    length: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _num("ego.p", self.p))
        object.__setattr__(self, "v", _num("ego.v", self.v, 0.0, 100.0))
        object.__setattr__(self, "a", _num("ego.a", self.a, -30.0, 30.0))
        object.__setattr__(self, "lane", _lane("ego.lane", self.lane))
        object.__setattr__(self, "length", _length("ego.length", self.length))

    @property
    def rear(self) -> float:
        return self.p - (self.length or 0.0)


@dataclass(frozen=True, slots=True)
class VehicleObs:
    """A seen participant: rear position `p` [m] and velocity `v` [m/s]; optionally its `lane`
    and `length` [m]. Its errors name its own fields (`v`); `vehicle` names them as the `i`-th
    of an observation's list (`vehicles.3.v`)."""

    id: str
    p: float
    v: float
    lane: Lane = None
    length: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not 1 <= len(self.id) <= 128:
            raise ConfigError("id", "must be a string of 1 to 128 characters")
        object.__setattr__(self, "p", _num("p", self.p))
        object.__setattr__(self, "v", _num("v", self.v, 0.0, 100.0))
        object.__setattr__(self, "lane", _lane("lane", self.lane))
        object.__setattr__(self, "length", _length("length", self.length))

    @property
    def front(self) -> float:
        return self.p + (self.length or 0.0)


def vehicle(
    i: int, vid: str, p: float, v: float, lane: Lane = None, length: float | None = None
) -> VehicleObs:
    """The `i`-th vehicle of an observation; a bad field is named `vehicles.{i}.{field}`."""
    try:
        return VehicleObs(vid, p, v, lane, length)
    except ConfigError as exc:
        raise ConfigError(f"vehicles.{i}.{exc.field}", exc.reason) from None


@dataclass(frozen=True, slots=True)
class Ignored:
    """A vehicle of the observation the planner does not plan against, and why."""

    id: str
    reason: str  # "other lane" | "behind"

    def to_dict(self) -> dict[str, str]:
        return {"id": self.id, "reason": self.reason}


@dataclass(frozen=True, slots=True)
class Observation:
    """What the ego knows at time `t` [s]: its state, the seen participants, its view's end,
    and what it sees of each crossing (`planner.crossing`).

    `ahead` are the vehicles the planner plans against, `ignored` the others (see the module
    doc), `contacts` the vehicles that overlap the ego in its lane.
    """

    t: float
    ego: EgoState
    vehicles: tuple[VehicleObs, ...] = field(default_factory=tuple)
    fov_end: float | None = None
    crossings: tuple[CrossingObs, ...] = field(default_factory=tuple)
    ahead: tuple[VehicleObs, ...] = field(init=False, default=())
    ignored: tuple[Ignored, ...] = field(init=False, default=())
    contacts: tuple[str, ...] = field(init=False, default=())

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", _num("t", self.t))
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        object.__setattr__(self, "crossings", tuple(self.crossings))
        cids = [c.id for c in self.crossings]
        if len(set(cids)) != len(cids):
            raise ConfigError("crossings", "ids must be unique")
        if self.fov_end is not None:
            object.__setattr__(self, "fov_end", _num("fov_end", self.fov_end))
            if self.fov_end < self.ego.p:
                raise ConfigError(
                    "fov_end",
                    f"must not lie behind the ego front ({self.fov_end} < ego.p = {self.ego.p})",
                )
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ConfigError("vehicles", "ids must be unique")
        ego = self.ego
        ahead, ignored, contacts = [], [], []
        for v in self.vehicles:
            if v.lane is not None and ego.lane is not None and v.lane != ego.lane:
                ignored.append(Ignored(v.id, "other lane"))
            elif v.p >= ego.p:
                ahead.append(v)
            elif v.front > ego.rear:
                contacts.append(v.id)
            else:
                ignored.append(Ignored(v.id, "behind"))
        object.__setattr__(self, "ahead", tuple(ahead))
        object.__setattr__(self, "ignored", tuple(ignored))
        object.__setattr__(self, "contacts", tuple(contacts))
