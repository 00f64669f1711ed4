"""Scenario files (see CONTRACTS.md) and the paper's two built-in scenarios."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError

from clients.sim.errors import ScenarioError
from planner import ENV_DEFAULT, ConfigError, Limits, PlannerConfig, visibility_from_dict
from planner.crossing import MAX_CROSSINGS, VEHICLE_LENGTH, crossings_from_dicts
from service.errors import from_validation
from service.schemas import (
    ACCEL_MAX,
    MAX_VEHICLES,
    ConfigIn,
    CrossingDistance,
    CrossingIn,
    EnvLimitsIn,
    Length,
    Position,
    Speed,
    Strict,
    VisibilityIn,
)


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    id: str
    p: float
    v: float
    accel: tuple[tuple[float, float], ...] = ((0.0, 0.0),)

    def accel_at(self, t: float) -> float:
        return command_at(self.accel, t)


def command_at(accel: tuple[tuple[float, float], ...], t: float) -> float:
    """The acceleration commanded at `t` by piecewise-constant `(t_start, a)` commands."""
    a = 0.0
    for t_start, value in accel:
        if t + 1e-12 >= t_start:
            a = value
    return a


@dataclass(frozen=True, slots=True)
class CrossingVehicleSpec:
    """A crossing vehicle of the world: its front `d` [m] from the zone's near edge, speed,
    length, and acceleration commands (as `VehicleSpec`'s)."""

    id: str
    d: float
    v: float
    length: float = 4.5
    accel: tuple[tuple[float, float], ...] = ((0.0, 0.0),)

    def accel_at(self, t: float) -> float:
        return command_at(self.accel, t)


@dataclass(frozen=True, slots=True)
class CrossingSpec:
    """A crossing of the world: what the planner is told of it (`wire`, the session's
    `crossings` entry: id, zone, width, v_max, visibility) and its vehicles."""

    wire: dict[str, Any]
    vehicles: tuple[CrossingVehicleSpec, ...] = ()

    @property
    def id(self) -> str:
        return str(self.wire["id"])

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.wire,
            "vehicles": [
                {
                    "id": v.id,
                    "d": v.d,
                    "v": v.v,
                    "length": v.length,
                    "accel": [list(a) for a in v.accel],
                }
                for v in self.vehicles
            ],
        }


@dataclass(frozen=True, slots=True)
class Scenario:
    """A closed loop to run. `environment` are the world's own limits (the simulator keeps its
    vehicles within them); `planner` configures the planner, whose `env_limits` are what it
    *assumes* of the world — by default the same as the world's."""

    name: str
    duration: float
    dt: float
    ego: dict[str, float]
    visibility: dict[str, Any]
    vehicles: tuple[VehicleSpec, ...] = ()
    planner: dict[str, Any] = field(default_factory=dict)
    environment: Limits = ENV_DEFAULT
    crossings: tuple[CrossingSpec, ...] = ()

    def planner_config(self) -> dict[str, Any]:
        """The planner's configuration: the `planner` section, its `env_limits` defaulting to
        the world's (field by field)."""
        env = {**limits_dict(self.environment), **self.planner.get("env_limits", {})}
        return {**self.planner, "env_limits": env}

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "duration": self.duration,
            "dt": self.dt,
            "ego": dict(self.ego),
            "visibility": dict(self.visibility),
            "environment": limits_dict(self.environment),
            "vehicles": [
                {"id": v.id, "p": v.p, "v": v.v, "accel": [list(a) for a in v.accel]}
                for v in self.vehicles
            ],
            "planner": dict(self.planner),
            **({"crossings": [c.to_dict() for c in self.crossings]} if self.crossings else {}),
        }


def limits_dict(lim: Limits) -> dict[str, float]:
    return {"v_max": lim.v_max, "a_min": lim.a_min, "a_max": lim.a_max}


def assumption_notes(environment: Limits, cfg: PlannerConfig) -> list[str]:
    """Where the planner's `env_limits` differ from the world's own limits, and whether that
    assumes less of the world than it can do (optimistic: the planner's guarantee does not
    cover it) or more (conservative)."""
    notes = []
    assumed = cfg.env_limits
    for key, looser in (("v_max", "greater"), ("a_min", "less"), ("a_max", "greater")):
        world, planner = getattr(environment, key), getattr(assumed, key)
        if world == planner:
            continue
        optimistic = world > planner if looser == "greater" else world < planner
        notes.append(
            f"planner env_limits.{key} = {planner} but the world's environment.{key} "
            f"= {world}: "
            + (
                "optimistic, the planner's guarantee does not cover the world"
                if optimistic
                else "conservative"
            )
        )
    return notes


class ScenarioEgoIn(Strict):
    p: Position = Field(description="front position [m]")
    v: Speed = Field(description="speed [m/s]")
    a: Annotated[float, Field(ge=-ACCEL_MAX, le=ACCEL_MAX)] = Field(
        0.0, description="acceleration [m/s²]"
    )
    length: Length | None = Field(None, description="[m]; with crossings 4.5 if not given")


Command = Annotated[
    list[float],
    Field(min_length=2, max_length=2, description="[t_start (s, 0 to 3600), a (m/s², ±100)]"),
]


class ScenarioVehicleIn(Strict):
    id: Annotated[str, Field(min_length=1, max_length=128)]
    p: Position = Field(description="rear position [m]")
    v: Speed = Field(description="speed [m/s]")
    accel: Annotated[list[Command], Field(min_length=1, max_length=1000)] = Field(
        default_factory=lambda: [[0.0, 0.0]],
        description="piecewise-constant acceleration commands, clipped to the environment",
    )


class ScenarioCrossingVehicleIn(Strict):
    id: Annotated[str, Field(min_length=1, max_length=128)]
    d: CrossingDistance = Field(description="front distance to the zone's near edge [m]")
    v: Speed = Field(description="speed toward the zone [m/s], at most the crossing's v_max")
    length: Length = Field(VEHICLE_LENGTH, description="[m]")
    accel: Annotated[list[Command], Field(min_length=1, max_length=1000)] = Field(
        default_factory=lambda: [[0.0, 0.0]],
        description="piecewise-constant acceleration commands, clipped to the environment",
    )


class ScenarioCrossingIn(CrossingIn):
    """A crossing as the session is told of it, and the world's vehicles on it."""

    vehicles: Annotated[list[ScenarioCrossingVehicleIn], Field(max_length=MAX_VEHICLES)] = Field(
        default_factory=list
    )


class ScenarioIn(Strict):
    """A scenario file (docs/CONTRACTS.md): the wire's own models for its visibility, its
    environment and its planner section, so that both are checked alike."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    duration: float = Field(gt=0.0, le=3600.0, description="[s]")
    dt: float = Field(0.02, ge=1e-3, le=1.0, description="simulation step [s]")
    ego: ScenarioEgoIn
    visibility: VisibilityIn
    environment: EnvLimitsIn = Field(default_factory=EnvLimitsIn)
    vehicles: Annotated[list[ScenarioVehicleIn], Field(max_length=MAX_VEHICLES)] = Field(
        default_factory=list
    )
    planner: ConfigIn = Field(default_factory=ConfigIn)
    crossings: Annotated[list[ScenarioCrossingIn], Field(max_length=MAX_CROSSINGS)] = Field(
        default_factory=list
    )


def _refused(exc: ValidationError) -> ScenarioError:
    """Every offending field in one line (the wire's field paths)."""
    errors = from_validation(list(exc.errors())).errors
    return ScenarioError("; ".join(f"{e['field']}: {e['message']}" for e in errors))


def scenario_from_dict(data: Any) -> Scenario:
    """Validate a scenario document; raises ScenarioError naming every bad field (and, of what
    ties fields together, the first that does not hold)."""
    try:
        doc = ScenarioIn.model_validate(data)
    except ValidationError as exc:
        raise _refused(exc) from None
    vis = doc.visibility.model_dump()
    planner_doc = doc.planner.model_dump(exclude_unset=True)
    try:
        if visibility_from_dict(vis).kind == "observed":
            raise ConfigError(
                "visibility.kind",
                "must describe the world's view (crest, range "
                "or table): 'observed' is a planner's choice",
            )
    except ConfigError as exc:
        raise ScenarioError(f"{exc.field}: {exc.reason}") from None
    try:
        cfg = PlannerConfig.from_dict(planner_doc)
    except ConfigError as exc:
        raise ScenarioError(f"planner.{exc.field}: {exc.reason}") from None
    environment = Limits(**doc.environment.model_dump())
    steps = round(cfg.t_p / doc.dt)
    if steps < 1 or abs(steps * doc.dt - cfg.t_p) > 1e-9:
        raise ScenarioError(f"dt: must divide the planning cycle t_p = {cfg.t_p} s, got {doc.dt}")
    vehicles = []
    for i, vd in enumerate(doc.vehicles):
        cmds = _commands(f"vehicles.{i}", vd.accel)
        if vd.v > environment.v_max:
            raise ScenarioError(
                f"vehicles.{i}.v: {vd.v} m/s exceeds the world's "
                f"environment.v_max = {environment.v_max} m/s (raise it to "
                "simulate a faster world)"
            )
        vehicles.append(VehicleSpec(vd.id, vd.p, vd.v, cmds))
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise ScenarioError("vehicles: ids must be unique")
    crossings = _crossings(doc, environment)
    return Scenario(
        doc.name,
        doc.duration,
        doc.dt,
        doc.ego.model_dump(),
        vis,
        tuple(vehicles),
        planner_doc,
        environment,
        crossings,
    )


def _commands(where: str, accel: list[list[float]]) -> tuple[tuple[float, float], ...]:
    cmds = tuple((float(t), float(a)) for t, a in accel)
    for k, (t_start, a) in enumerate(cmds):
        if not (0.0 <= t_start <= 3600.0 and -100.0 <= a <= 100.0):
            raise ScenarioError(
                f"{where}.accel.{k}: must be [t_start in [0, 3600] s, a in [-100, 100] m/s²]"
            )
    if any(b[0] < a[0] for a, b in itertools.pairwise(cmds)):
        raise ScenarioError(f"{where}.accel: start times must not decrease")
    return cmds


def _crossings(doc: ScenarioIn, environment: Limits) -> tuple[CrossingSpec, ...]:
    """The scenario's crossings, checked as the session will check them (and their vehicles
    within the crossing's limit)."""
    out = []
    for i, cd in enumerate(doc.crossings):
        wire = cd.model_dump(exclude={"vehicles"})
        try:
            crossings_from_dicts([wire])
        except ConfigError as exc:
            raise ScenarioError(
                f"crossings.{i}.{exc.field.split('.', 2)[-1]}: {exc.reason}"
            ) from None
        vehicles = []
        for k, vd in enumerate(cd.vehicles):
            where = f"crossings.{i}.vehicles.{k}"
            if vd.v > cd.v_max:
                raise ScenarioError(
                    f"{where}.v: {vd.v} m/s exceeds the crossing's v_max = {cd.v_max} m/s"
                )
            vehicles.append(
                CrossingVehicleSpec(vd.id, vd.d, vd.v, vd.length, _commands(where, vd.accel))
            )
        if len({v.id for v in vehicles}) != len(vehicles):
            raise ScenarioError(f"crossings.{i}.vehicles: ids must be unique")
        out.append(CrossingSpec(wire, tuple(vehicles)))
    if len({c.id for c in out}) != len(out):
        raise ScenarioError("crossings: ids must be unique")
    return tuple(out)


CREST = {"kind": "crest", "r_max": 50.0, "r_crest": 15.0, "p_crest": 50.0}

# The paper's two scenarios, with the paper's exact planner (no standstill gap: `min_gap` 0).
PAPER_PLANNER = {"v_des": 15.0, "min_gap": 0.0}

BUILTINS: dict[str, dict[str, Any]] = {
    "crest-free": {
        "name": "crest-free",
        "duration": 12.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 14.0, "a": 0.0},
        "visibility": CREST,
        "vehicles": [],
        "planner": PAPER_PLANNER,
    },
    "crest-hidden": {
        "name": "crest-hidden",
        "duration": 12.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 14.0, "a": 0.0},
        "visibility": CREST,
        "vehicles": [{"id": "stopped", "p": 70.0, "v": 0.0, "accel": [[0.0, 0.0]]}],
        "planner": PAPER_PLANNER,
    },
}


# Occluded intersections (docs/PLANNER.md §8): a crossing road from the left and one from the
# right share the junction 100 m ahead; buildings hide both until the ego is close.
CORNER_VIEW = {"kind": "table", "points": [[0.0, 5.0], [90.0, 12.0], [97.0, 60.0], [100.0, 150.0]]}
TOWN_PLANNER = {"v_des": 12.0}


def _junction(name: str, left_vehicles: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "name": name,
        "duration": 16.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 12.0, "a": 0.0, "length": 4.5},
        "visibility": {"kind": "range", "r": 150.0},
        "vehicles": [],
        "planner": TOWN_PLANNER,
        "crossings": [
            {
                "id": "left",
                "zone": [100.0, 103.5],
                "width": 7.0,
                "v_max": 14.0,
                "visibility": CORNER_VIEW,
                "vehicles": left_vehicles,
            },
            {
                "id": "right",
                "zone": [103.5, 107.0],
                "width": 7.0,
                "v_max": 14.0,
                "visibility": CORNER_VIEW,
                "vehicles": [],
            },
        ],
    }


BUILTINS["intersection-free"] = _junction("intersection-free", [])
BUILTINS["intersection-hidden"] = _junction(
    "intersection-hidden",
    [{"id": "c1", "d": 110.0, "v": 13.0, "length": 4.5, "accel": [[0.0, 0.0]]}],
)


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name or a path to a scenario JSON file."""
    if name_or_path in BUILTINS:
        return scenario_from_dict(BUILTINS[name_or_path])
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(
            f"scenario: {name_or_path!r} is neither a built-in ({', '.join(BUILTINS)}) nor a file"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"scenario: {path.name} is not valid JSON ({exc})") from None
    return scenario_from_dict(data)
