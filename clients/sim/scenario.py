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
from service.errors import from_validation
from service.schemas import (
    ACCEL_MAX,
    MAX_VEHICLES,
    ConfigIn,
    EnvLimitsIn,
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
        a = 0.0
        for t_start, value in self.accel:
            if t + 1e-12 >= t_start:
                a = value
        return a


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
        cmds = tuple((float(t), float(a)) for t, a in vd.accel)
        for k, (t_start, a) in enumerate(cmds):
            if not (0.0 <= t_start <= 3600.0 and -100.0 <= a <= 100.0):
                raise ScenarioError(
                    f"vehicles.{i}.accel.{k}: must be [t_start in [0, 3600] s, "
                    "a in [-100, 100] m/s²]"
                )
        if any(b[0] < a[0] for a, b in itertools.pairwise(cmds)):
            raise ScenarioError(f"vehicles.{i}.accel: start times must not decrease")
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
    return Scenario(
        doc.name,
        doc.duration,
        doc.dt,
        doc.ego.model_dump(),
        vis,
        tuple(vehicles),
        planner_doc,
        environment,
    )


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
