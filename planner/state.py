"""States and observations the planner consumes (SI units, positions along the ego lane)."""

from __future__ import annotations

from dataclasses import dataclass, field

from planner.errors import ConfigError
from planner.errors import checked_number as _num


@dataclass(frozen=True, slots=True)
class EgoState:
    """Ego front position `p` [m], velocity `v` [m/s], acceleration `a` [m/s²]."""

    p: float
    v: float
    a: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _num("ego.p", self.p))
        object.__setattr__(self, "v", _num("ego.v", self.v, 0.0, 100.0))
        object.__setattr__(self, "a", _num("ego.a", self.a, -30.0, 30.0))


@dataclass(frozen=True, slots=True)
class VehicleObs:
    """A seen participant: rear position `p` [m] and velocity `v` [m/s]."""

    id: str
    p: float
    v: float

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not 1 <= len(self.id) <= 128:
            raise ConfigError("vehicles.id", "must be a string of 1 to 128 characters")
        object.__setattr__(self, "p", _num(f"vehicles[{self.id}].p", self.p))
        object.__setattr__(self, "v", _num(f"vehicles[{self.id}].v", self.v, 0.0, 100.0))


@dataclass(frozen=True, slots=True)
class Observation:
    """What the ego knows at time `t` [s]: its state, the seen participants, its view's end."""

    t: float
    ego: EgoState
    vehicles: tuple[VehicleObs, ...] = field(default_factory=tuple)
    fov_end: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", _num("t", self.t))
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        if self.fov_end is not None:
            object.__setattr__(self, "fov_end", _num("fov_end", self.fov_end))
            if self.fov_end < self.ego.p:
                raise ConfigError("fov_end", f"must not lie behind the ego front "
                                  f"({self.fov_end} < ego.p = {self.ego.p})")
        for i, v in enumerate(self.vehicles):
            if v.p < self.ego.p:
                raise ConfigError(f"vehicles[{i}].p", f"must not lie behind the ego front "
                                  f"({v.p} < ego.p = {self.ego.p}): participants are ahead")
        ids = [v.id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ConfigError("vehicles", "ids must be unique")
