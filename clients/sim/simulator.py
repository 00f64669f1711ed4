"""The closed-loop simulator: replan every t_p, follow the plan exactly, move the others.

Observations are cut by the visibility model (`x ≤ fov_end(p_ego)` is seen). At every step
the ego is first moved to where the plan it follows has brought it by then (its sample at that
time), and only then observed; so the next plan starts from the previous plan's state at
`t0 + t_p`, and no step is lost at a replan (`clients.sim.audit.kinematic_error` checks this).
Other vehicles follow their piecewise-constant acceleration commands, clipped to the world's
own limits (the scenario's `environment`, never the planner's assumptions), velocity kept in
`[0, v_max]`. The run stops at a collision: contact, the ego's front past another's rear (the
planner's `min_gap` is a margin it keeps, which the audit checks). The trace says what the
world was and what the planner assumed of it (`environment`, `config.env_limits`,
`summary.assumptions`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from clients.sim.scenario import (
    CrossingSpec,
    Scenario,
    VehicleSpec,
    assumption_notes,
    limits_dict,
)
from clients.sim.transport import InprocTransport, Transport
from planner import Limits, PlannerConfig, visibility_from_dict
from planner.crossing import EGO_LENGTH, CrossingView


def advance(p: float, v: float, a: float, dt: float, v_max: float) -> tuple[float, float]:
    """Exact constant-acceleration step with the velocity clipped to `[0, v_max]`."""
    v_new = v + a * dt
    if a < 0 and v_new < 0:
        s = v / -a
        return p + v * s + 0.5 * a * s * s, 0.0
    if a > 0 and v_new > v_max:
        s = max((v_max - v) / a, 0.0)
        return p + v * s + 0.5 * a * s * s + v_max * (dt - s), v_max
    return p + v * dt + 0.5 * a * dt * dt, min(max(v_new, 0.0), v_max)


class Traffic:
    """The world's other vehicles, each following its acceleration command within the world's
    limits `env` (exactly: `advance`); what the simulator observes and the audit checks."""

    def __init__(self, vehicles: Sequence[VehicleSpec], env: Limits) -> None:
        self.env = env
        self.specs = {v.id: v for v in vehicles}
        self.state = {v.id: (v.p, v.v) for v in vehicles}

    def step(self, t: float, dt: float) -> None:
        """From `t` to `t + dt`."""
        env = self.env
        for vid, (x, u) in self.state.items():
            a = min(max(self.specs[vid].accel_at(t), env.a_min), env.a_max)
            self.state[vid] = advance(x, u, a, dt, env.v_max)

    def seen(self, fov_end: float) -> list[dict[str, Any]]:
        """The vehicles a view ending at `fov_end` shows (`x ≤ fov_end`), as in an OBS."""
        return [{"id": vid, "p": x, "v": u} for vid, (x, u) in self.state.items() if x <= fov_end]


class CrossingTraffic:
    """One crossing of the world: its vehicles approach the zone (`d` falls) following their
    commands within the world's accelerations and the crossing's `v_max`, exactly (`advance`
    on the distance travelled); one is seen iff `d ≤ seen(p_ego)` (the crossing's table)."""

    def __init__(self, spec: CrossingSpec, env: Limits) -> None:
        self.spec = spec
        self.env = env
        self.id = spec.id
        self.z_in, self.z_out = (float(z) for z in spec.wire["zone"])
        self.width = float(spec.wire["width"])
        self.v_max = float(spec.wire["v_max"])
        self.view = CrossingView(tuple(tuple(p) for p in spec.wire["visibility"]["points"]))
        self.state = {v.id: (v.d, v.v) for v in spec.vehicles}
        self.lengths = {v.id: v.length for v in spec.vehicles}
        self.specs = {v.id: v for v in spec.vehicles}

    def step(self, t: float, dt: float) -> None:
        env = self.env
        for vid, (d, u) in self.state.items():
            a = min(max(self.specs[vid].accel_at(t), env.a_min), env.a_max)
            run, u_new = advance(0.0, u, a, dt, self.v_max)
            self.state[vid] = (d - run, u_new)

    def seen_now(self, p_ego: float) -> float:
        return float(self.view.seen(p_ego))

    def observed(self, p_ego: float) -> dict[str, Any]:
        """The crossing as an OBS reports it."""
        seen = self.seen_now(p_ego)
        return {
            "id": self.id,
            "seen": seen,
            "vehicles": [
                {"id": vid, "d": d, "v": u, "length": self.lengths[vid]}
                for vid, (d, u) in self.state.items()
                if d <= seen
            ],
        }

    def occupied(self) -> bool:
        """Whether a vehicle is in the zone now (`-(width + length) ≤ d ≤ 0`)."""
        return any(
            -(self.width + self.lengths[vid]) <= d <= 0.0 for vid, (d, _) in self.state.items()
        )


def plan_state(tr: dict[str, Any], tau: float) -> tuple[float, float, float]:
    """The served trajectory's state `tau` seconds after its start: its sample there, or
    (between samples) interpolated."""
    k = round(tau / tr["dt"])
    if abs(k * tr["dt"] - tau) < 1e-9 and k < len(tr["p"]):
        return tr["p"][k], tr["v"][k], tr["a"][k]
    tt = np.asarray(tr["t"]) - tr["t"][0]
    return (
        float(np.interp(tau, tt, tr["p"])),
        float(np.interp(tau, tt, tr["v"])),
        float(np.interp(tau, tt, tr["a"])),
    )


def summarize(
    ego: dict[str, list[float]],
    vehicles: dict[str, dict[str, list[Any]]],
    cycles: list[dict[str, Any]],
    dt: float,
    collision_t: float | None,
    assumptions: list[str],
) -> dict[str, Any]:
    """A trace's summary from its rows (a vehicle's samples may be None where it has no
    position in the ego's lane)."""
    a = np.asarray(ego["a"], dtype=float)
    j = np.diff(a) / dt if a.size > 1 else np.zeros(0)
    p = np.asarray(ego["p"], dtype=float)
    gaps = [
        min(x - pe for x, pe in zip(rows["p"], p, strict=True) if x is not None)
        for rows in vehicles.values()
        if any(x is not None for x in rows["p"])
    ]
    return {
        "collision": collision_t is not None,
        "collision_t": collision_t,
        "min_gap": float(min(gaps)) if gaps else None,
        "min_a": float(a.min()) if a.size else None,
        "jerk_cost": float(np.sum(j**2) * dt),
        "interventions": sum(c["status"] == "intervention" for c in cycles),
        "fallbacks": sum(c["status"] == "fallback" for c in cycles),
        "smoothed_share": (sum(c["smoothed"] for c in cycles) / len(cycles)) if cycles else 0.0,
        "mean_v": float(np.mean(ego["v"])) if ego["v"] else None,
        "plan_ms_p50": float(np.median([c["plan_ms"] for c in cycles])) if cycles else None,
        "assumptions": assumptions,
        "warnings": sorted({w["code"] for c in cycles for w in c["warnings"]}),
    }


def simulate(
    scenario: Scenario,
    planner: str = "contingency",
    smoothing: bool = True,
    transport: Transport | None = None,
    progress: Callable[[float], None] | None = None,
    record_observations: bool = False,
    planner_visibility: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one closed loop; returns the trace document of docs/CONTRACTS.md.

    The planner gets the world's visibility model unless `planner_visibility` says otherwise
    (e.g. `{"kind": "observed"}`: only the view's end each observation brings)."""
    config = scenario.planner_config()
    cfg = PlannerConfig.from_dict(config)
    vis = visibility_from_dict(scenario.visibility)
    env = scenario.environment  # the world's own limits, whatever the planner assumes
    transport = transport or InprocTransport()
    told = planner_visibility if planner_visibility is not None else scenario.visibility
    # (a transport of the lane alone, without `crossings`, still drives scenarios without any)
    if scenario.crossings:
        wire = tuple(c.wire for c in scenario.crossings)
        session = transport.open_session(planner, config, told, smoothing, crossings=wire)
    else:
        session = transport.open_session(planner, config, told, smoothing)
    dt = scenario.dt
    steps_per_cycle = round(cfg.t_p / dt)
    n_steps = round(scenario.duration / dt)
    ego_p, ego_v, ego_a = scenario.ego["p"], scenario.ego["v"], scenario.ego["a"]
    traffic = Traffic(scenario.vehicles, env)
    crossing = [CrossingTraffic(c, env) for c in scenario.crossings]
    length = scenario.ego.get("length")
    ego_length = float(length) if length is not None else EGO_LENGTH
    told_length = length is not None or bool(crossing)
    crows: dict[str, dict[str, Any]] = {
        c.id: {
            "zone": [c.z_in, c.z_out],
            "width": c.width,
            "v_max": c.v_max,
            "visibility": c.spec.wire["visibility"],
            "seen": [],
            "vehicles": {
                vid: {"length": c.lengths[vid], "d": [], "v": [], "seen": []} for vid in c.state
            },
        }
        for c in crossing
    }
    conflict_t: float | None = None
    rows: dict[str, list[float]] = {k: [] for k in ("t", "p", "v", "a", "fov_end")}
    vrows: dict[str, dict[str, list[Any]]] = {
        k: {"p": [], "v": [], "seen": []} for k in traffic.state
    }
    cycles: list[dict[str, Any]] = []
    collision_t: float | None = None
    step = 0
    plan: dict[str, Any] | None = None
    try:
        while True:
            t = step * dt
            if plan is not None:  # where the plan being followed has brought the ego by now
                ego_p, ego_v, ego_a = plan_state(plan["trajectory"], t - plan["t0"])
            fov = max(float(vis.fov_end(ego_p)), ego_p)  # a view cannot end behind the ego
            if collision_t is None and any(ego_p > x for x, _ in traffic.state.values()):
                collision_t = t  # contact: the run ends here, nothing is planned from it
            if conflict_t is None and any(
                c.z_in < ego_p and ego_p - ego_length < c.z_out and c.occupied() for c in crossing
            ):
                conflict_t = t  # the ego and a crossing vehicle share a zone: the run ends
            ended = collision_t is not None or conflict_t is not None
            if step % steps_per_cycle == 0 and step < n_steps and not ended:
                obs: dict[str, Any] = {
                    "t": t,
                    "ego": {"p": ego_p, "v": ego_v, "a": ego_a},
                    "vehicles": traffic.seen(fov),
                    "fov_end": fov,
                }
                if told_length:
                    obs["ego"]["length"] = ego_length
                if crossing:
                    obs["crossings"] = [c.observed(ego_p) for c in crossing]
                plan = session.plan(obs)
                cycles.append(
                    {
                        "t": t,
                        "status": plan["status"],
                        "plan_ms": plan["stats"]["plan_ms"],
                        "smoothed": bool(plan["smoothing"].get("applied", False)),
                        "reason": plan.get("reason", ""),
                        "hidden_lower": plan["hidden"]["lower"],
                        "warnings": plan.get("warnings", []),
                    }
                )
                if record_observations:
                    cycles[-1]["observation"] = obs
                if progress:
                    progress(t / scenario.duration)
                # The new plan starts where the ego is; from now on it applies its acceleration.
                ego_a = plan["trajectory"]["a"][0]
            rows["t"].append(t)
            rows["p"].append(ego_p)
            rows["v"].append(ego_v)
            rows["a"].append(ego_a)
            rows["fov_end"].append(fov)
            for key, (x, u) in traffic.state.items():
                vrows[key]["p"].append(x)
                vrows[key]["v"].append(u)
                vrows[key]["seen"].append(bool(x <= fov))
            for c in crossing:
                rows_c = crows[c.id]
                seen = c.seen_now(ego_p)
                rows_c["seen"].append(seen)
                for vid, (d, u) in c.state.items():
                    rows_c["vehicles"][vid]["d"].append(d)
                    rows_c["vehicles"][vid]["v"].append(u)
                    rows_c["vehicles"][vid]["seen"].append(bool(d <= seen))
            if ended or step == n_steps:
                break
            traffic.step(t, dt)
            for c in crossing:
                c.step(t, dt)
            step += 1
    finally:
        session.close()
    summary = summarize(rows, vrows, cycles, dt, collision_t, assumption_notes(env, cfg))
    if crossing:
        summary.update(crossing_summary(rows, crows, ego_length, conflict_t))
    a_arr = np.asarray(rows["a"])
    j = np.zeros_like(a_arr)
    if a_arr.size > 1:
        j[1:] = np.diff(a_arr) / dt
    return {
        "scenario": scenario.name,
        "planner": planner,
        "smoothing": smoothing,
        "config": cfg.to_dict(),
        "environment": limits_dict(env),
        "visibility": vis.to_dict(),
        "planner_visibility": visibility_from_dict(told).to_dict(),
        "ego": {**rows, "j": j.tolist()},
        "vehicles": vrows,
        "cycles": cycles,
        "summary": summary,
        **({"ego_length": ego_length, "crossings": crows} if crossing else {}),
    }


def crossing_summary(
    ego: dict[str, list[float]],
    crossings: dict[str, dict[str, Any]],
    ego_length: float,
    conflict_t: float | None,
) -> dict[str, Any]:
    """When the ego's rear left each zone (None: never), and whether it shared one with a
    crossing vehicle (the run ends there)."""
    p = np.asarray(ego["p"], dtype=float)
    t = np.asarray(ego["t"], dtype=float)
    crossed: dict[str, float | None] = {}
    for cid, rows in crossings.items():
        out = np.flatnonzero(p - ego_length >= rows["zone"][1])
        crossed[cid] = float(t[out[0]]) if out.size else None
    return {
        "crossed": crossed,
        "zone_conflict": conflict_t is not None,
        "zone_conflict_t": conflict_t,
    }


def finite_json(obj: Any) -> Any:
    """Replace non-finite floats by None so the trace is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj
