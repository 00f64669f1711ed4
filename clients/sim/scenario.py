"""Scenario files (see CONTRACTS.md) and the paper's two built-in scenarios."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from clients.sim.errors import ScenarioError
from planner import ENV_DEFAULT, ConfigError, Limits, PlannerConfig, visibility_from_dict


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
            "name": self.name, "duration": self.duration, "dt": self.dt, "ego": dict(self.ego),
            "visibility": dict(self.visibility),
            "environment": limits_dict(self.environment),
            "vehicles": [{"id": v.id, "p": v.p, "v": v.v, "accel": [list(a) for a in v.accel]}
                         for v in self.vehicles],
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
        notes.append(f"planner env_limits.{key} = {planner} but the world's environment.{key} "
                     f"= {world}: " + ("optimistic, the planner's guarantee does not cover the "
                                       "world" if optimistic else "conservative"))
    return notes


def _num(where: str, value: Any, lo: float = -1e7, hi: float = 1e7) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or not lo <= value <= hi:
        raise ScenarioError(f"{where}: must be a finite number in [{lo}, {hi}], got {value!r}")
    return float(value)


def _only(where: str, data: Any, allowed: set[str], required: set[str]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ScenarioError(f"{where or 'scenario'}: must be an object")
    prefix = f"{where}." if where else ""
    for key in sorted(set(data) - allowed):
        raise ScenarioError(f"{prefix}{key}: is not a known field")
    for key in sorted(required - set(data)):
        raise ScenarioError(f"{prefix}{key}: is required")
    return data


def scenario_from_dict(data: Any) -> Scenario:
    """Validate a scenario document; raises ScenarioError naming the first bad field."""
    d = _only("", data, {"name", "duration", "dt", "ego", "visibility", "environment",
                         "vehicles", "planner"}, {"name", "duration", "ego", "visibility"})
    if not isinstance(d["name"], str) or not d["name"]:
        raise ScenarioError("name: must be a non-empty string")
    duration = _num("duration", d["duration"], 0.0, 3600.0)
    dt = _num("dt", d.get("dt", 0.02), 1e-3, 1.0)
    ego = _only("ego", d["ego"], {"p", "v", "a"}, {"p", "v"})
    ego_state = {"p": _num("ego.p", ego["p"]), "v": _num("ego.v", ego["v"], 0.0, 100.0),
                 "a": _num("ego.a", ego.get("a", 0.0), -30.0, 30.0)}
    vis = d["visibility"]  # the world's view: how far the ego sees from where it is
    try:
        if visibility_from_dict(vis).kind == "observed":
            raise ConfigError("visibility.kind", "must describe the world's view (crest, range "
                                                 "or table): 'observed' is a planner's choice")
        cfg = PlannerConfig.from_dict(d.get("planner", {}))
    except ConfigError as exc:
        where = "visibility" if exc.field.startswith("visibility") else "planner"
        field_name = exc.field if where == "visibility" else f"planner.{exc.field}"
        raise ScenarioError(f"{field_name}: {exc.reason}") from None
    env_doc = d.get("environment", {})
    try:
        environment = Limits.from_dict(env_doc, "environment.", ENV_DEFAULT)
    except ConfigError as exc:
        raise ScenarioError(f"{exc.field}: {exc.reason}") from None
    steps = round(cfg.t_p / dt)
    if steps < 1 or abs(steps * dt - cfg.t_p) > 1e-9:
        raise ScenarioError(f"dt: must divide the planning cycle t_p = {cfg.t_p} s, got {dt}")
    raw = d.get("vehicles", [])
    if not isinstance(raw, list) or len(raw) > 64:
        raise ScenarioError("vehicles: must be a list of at most 64 vehicles")
    vehicles = []
    for i, vd in enumerate(raw):
        w = f"vehicles[{i}]"
        vd = _only(w, vd, {"id", "p", "v", "accel"}, {"id", "p", "v"})
        if not isinstance(vd["id"], str) or not vd["id"]:
            raise ScenarioError(f"{w}.id: must be a non-empty string")
        accel = vd.get("accel", [[0.0, 0.0]])
        if not isinstance(accel, list) or not accel:
            raise ScenarioError(f"{w}.accel: must be a non-empty list of [t_start, a]")
        cmds = []
        for k, cmd in enumerate(accel):
            if not isinstance(cmd, list) or len(cmd) != 2:
                raise ScenarioError(f"{w}.accel[{k}]: must be a pair [t_start, a]")
            cmds.append((_num(f"{w}.accel[{k}][0]", cmd[0], 0.0, 3600.0),
                         _num(f"{w}.accel[{k}][1]", cmd[1], -100.0, 100.0)))
        if any(b[0] < a[0] for a, b in itertools.pairwise(cmds)):
            raise ScenarioError(f"{w}.accel: start times must not decrease")
        v0 = _num(f"{w}.v", vd["v"], 0.0, 100.0)
        if v0 > environment.v_max:
            raise ScenarioError(f"{w}.v: {v0} m/s exceeds the world's environment.v_max = "
                                f"{environment.v_max} m/s (raise it to simulate a faster world)")
        vehicles.append(VehicleSpec(vd["id"], _num(f"{w}.p", vd["p"]), v0, tuple(cmds)))
    ids = [v.id for v in vehicles]
    if len(set(ids)) != len(ids):
        raise ScenarioError("vehicles: ids must be unique")
    return Scenario(d["name"], duration, dt, ego_state, dict(vis), tuple(vehicles),
                    dict(d.get("planner", {})), environment)


CREST = {"kind": "crest", "r_max": 50.0, "r_crest": 15.0, "p_crest": 50.0}

# The paper's two scenarios, with the paper's exact planner (no standstill gap: `min_gap` 0).
PAPER_PLANNER = {"v_des": 15.0, "min_gap": 0.0}

BUILTINS: dict[str, dict[str, Any]] = {
    "crest-free": {"name": "crest-free", "duration": 12.0, "dt": 0.02,
                   "ego": {"p": 0.0, "v": 14.0, "a": 0.0}, "visibility": CREST,
                   "vehicles": [], "planner": PAPER_PLANNER},
    "crest-hidden": {"name": "crest-hidden", "duration": 12.0, "dt": 0.02,
                     "ego": {"p": 0.0, "v": 14.0, "a": 0.0}, "visibility": CREST,
                     "vehicles": [{"id": "stopped", "p": 70.0, "v": 0.0,
                                   "accel": [[0.0, 0.0]]}],
                     "planner": PAPER_PLANNER},
}


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name or a path to a scenario JSON file."""
    if name_or_path in BUILTINS:
        return scenario_from_dict(BUILTINS[name_or_path])
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(f"scenario: {name_or_path!r} is neither a built-in "
                            f"({', '.join(BUILTINS)}) nor a file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"scenario: {path.name} is not valid JSON ({exc})") from None
    return scenario_from_dict(data)
