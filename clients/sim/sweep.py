"""Randomized closed loops within the model's assumptions, and the safety properties over them.

Families of scenarios (`FAMILIES`):
- `crest`: random crest geometry and initial speed; hidden stationary or slow vehicles beyond
  the crest that may stop at any time; seen leads that brake at the environment's `a_min` at
  any moment (some fast enough to disappear over the crest first);
- `plateau`: a view that drops to an occluder's plateau while a lead reaches it, up to exactly
  one cycle of `v_max` short of it, then brakes at any time; parked vehicles behind it;
- `corner`: a lead driving away past a corner, braking hard behind it or not;
- `gentle`: a world whose others brake more gently than the ego, a lead braking at any time;
- `intersection`: one or two junctions ahead with crossing roads from the left and the right
  (docs/PLANNER.md §8): random zones, views up the crossing roads (corners opening early or
  late, views that shrink), crossing speeds and vehicles, sometimes a lead in the lane.
Only safe starts are kept: braking at t = 0 must be safe against everything the ego can know
of.

Properties checked on every run (`check_trace`): no collision, no zone conflict, some fallback
is safe at every cycle start (`clients.sim.audit`), the trace is kinematically consistent (the
ego follows its plans), no fallback happens unless an observation broke the planner's
assumptions, and no deadlock: where no vehicle comes and the view at the stop line suffices to
clear from rest, the ego does not stand before the crossing (`WAIT_LIMIT`).
`hopeplan sweep --runs 2000` is the large sweep (`make sweep`; `clients.sim.campaign`).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from clients.sim.audit import KINEMATIC_TOL, audit_trace, kinematic_error, reach_time
from clients.sim.scenario import Scenario, scenario_from_dict
from clients.sim.simulator import simulate
from planner import PlannerConfig, visibility_from_dict
from planner.reach import fallback_clear_of_seen


@dataclass(frozen=True, slots=True)
class Hidden:
    beyond: float  # [m] past the initial field of view
    v: float
    t_stop: float  # brakes at a_min of the environment from this time


@dataclass(frozen=True, slots=True)
class Lead:
    ahead: float  # [m] ahead of the ego front, inside the initial field of view
    v: float
    a: float  # acceleration until it brakes
    t_brake: float


def build_scenario(
    v0: float,
    r_max: float,
    r_crest: float,
    p_crest: float,
    hidden: list[Hidden],
    leads: list[Lead],
    duration: float = 10.0,
) -> Scenario | None:
    """The scenario, or None if braking at t = 0 would not be safe (not a valid start)."""
    cfg = PlannerConfig()
    env = cfg.env_limits
    vis_d = {"kind": "crest", "r_max": r_max, "r_crest": min(r_crest, r_max), "p_crest": p_crest}
    fov0 = float(visibility_from_dict(vis_d).fov_end(0.0))
    if v0 * v0 / (-2 * cfg.ego_limits.a_min) > fov0 - 1e-3:
        return None
    vehicles = []
    for i, h in enumerate(hidden):
        vehicles.append(
            {
                "id": f"hidden-{i}",
                "p": fov0 + h.beyond + 0.01,
                "v": h.v,
                "accel": [[0.0, 0.0], [h.t_stop, env.a_min]],
            }
        )
    for i, lead in enumerate(leads):
        x = lead.ahead
        if x > fov0:
            continue
        ok = fallback_clear_of_seen(
            np.asarray(0.0),
            np.asarray(v0),
            np.asarray(0.0),
            0.0,
            np.asarray(x),
            np.asarray(lead.v),
            cfg.ego_limits.v_max,
            cfg.ego_limits.a_min,
            env.a_min,
            cfg.min_gap,
        )
        if not bool(ok):
            return None
        vehicles.append(
            {
                "id": f"lead-{i}",
                "p": x,
                "v": lead.v,
                "accel": [[0.0, lead.a], [lead.t_brake, env.a_min]],
            }
        )
    return _family_scenario("random", duration, v0, vis_d, vehicles)


def _family_scenario(
    name: str,
    duration: float,
    v0: float,
    visibility: dict[str, Any],
    vehicles: list[Any],
    environment: dict[str, float] | None = None,
    planner: dict[str, Any] | None = None,
) -> Scenario:
    """A family's scenario: the ego at position 0 and `v0`, steps of 0.02 s; the world's
    limits and the planner's configuration the defaults unless given."""
    doc: dict[str, Any] = {
        "name": name,
        "duration": duration,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": v0, "a": 0.0},
        "visibility": visibility,
        "vehicles": vehicles,
        "planner": planner or {},
    }
    if environment is not None:
        doc["environment"] = environment
    return scenario_from_dict(doc)


def random_scenario(rng: np.random.Generator, duration: float = 10.0) -> Scenario:
    while True:
        r_max = rng.uniform(30, 80)
        sc = build_scenario(
            v0=rng.uniform(0, 15),
            r_max=r_max,
            r_crest=rng.uniform(8, min(25, r_max)),
            p_crest=rng.uniform(20, 120),
            hidden=[
                Hidden(
                    rng.uniform(0, 60),
                    rng.choice([0.0, rng.uniform(0, 4)]),
                    rng.uniform(0, duration),
                )
                for _ in range(rng.integers(0, 3))
            ],
            leads=[
                Lead(
                    rng.uniform(5, 60),
                    rng.uniform(0, 20),
                    rng.uniform(-1, 3),
                    rng.uniform(0, duration),
                )
                for _ in range(rng.integers(0, 3))
            ],
            duration=duration,
        )
        if sc is not None:
            return sc


def braking_now_is_safe(
    v0: float, fov0: float, leads: list[tuple[float, float]], cfg: PlannerConfig
) -> bool:
    """A valid start: braking at t = 0 stops behind the view's end and every seen lead
    braking at the environment's `a_min` (`(x, u)`, the ego at 0)."""
    lim, env = cfg.ego_limits, cfg.env_limits
    if v0 * v0 / (-2 * lim.a_min) > fov0 - cfg.min_gap - 1e-3:
        return False
    return all(
        bool(
            fallback_clear_of_seen(
                np.asarray(0.0),
                np.asarray(v0),
                np.asarray(0.0),
                0.0,
                np.asarray(x),
                np.asarray(u),
                lim.v_max,
                lim.a_min,
                env.a_min,
                cfg.min_gap,
            )
        )
        for x, u in leads
    )


def _occluder(rng: np.random.Generator, r0: float, plateau: float) -> tuple[dict, float]:
    """A view of `r0` that drops, soon after the start, to `plateau` (an occluder: a corner, a
    parked truck) and opens again shortly before the ego reaches it. Returns the table and
    where the drop is complete."""
    drop = rng.uniform(0.3, 4.0)
    close = plateau - rng.uniform(3.0, 12.0)
    if close <= drop + 0.5:
        close = drop + 0.5
    opened = close + rng.uniform(0.5, 5.0)
    reach = rng.uniform(15.0, 50.0)
    points = [
        [0.0, r0],
        [drop, plateau],
        [close, plateau],
        [opened, opened + reach],
        [opened + 2000.0, opened + 2000.0 + reach],
    ]
    return {"kind": "table", "points": points}, drop


def plateau_scenario(rng: np.random.Generator, duration: float = 6.0) -> Scenario:
    """A view that drops to an occluder's plateau while a lead reaches it, up to exactly one
    cycle of `v_max` short of it (so that it crosses the view's end at a planning instant,
    within rounding), then brakes at any time; sometimes a parked vehicle stands behind the
    occluder, seen before the view drops."""
    cfg = PlannerConfig()
    env = cfg.env_limits
    while True:
        r0 = rng.uniform(30.0, 80.0)
        plateau = rng.uniform(12.0, min(r0, 50.0))
        vis, _ = _occluder(rng, r0, plateau)
        u = env.v_max if rng.random() < 0.5 else rng.uniform(0.0, env.v_max)
        cycles = int(rng.integers(1, 4)) if rng.random() < 0.6 else rng.uniform(0.0, 1.0)
        x0 = max(plateau - u * cfg.t_p * cycles, 1.0)
        v0 = rng.uniform(4.0, 15.0)
        brake = [[rng.uniform(0.0, 4.0), env.a_min]] if rng.random() < 0.8 else []
        vehicles = [{"id": "lead", "p": x0, "v": u, "accel": [[0.0, 0.0], *brake]}]
        leads = [(x0, u)]
        if rng.random() < 0.4:
            parked = plateau + rng.uniform(5.0, 40.0)
            vehicles.append({"id": "parked", "p": parked, "v": 0.0, "accel": [[0.0, 0.0]]})
            if parked <= r0:
                leads.append((parked, 0.0))
        if braking_now_is_safe(v0, r0, leads, cfg):
            return _family_scenario("plateau", duration, v0, vis, vehicles)


def corner_scenario(rng: np.random.Generator, duration: float = 6.0) -> Scenario:
    """A lead that drives away past a corner: the view reached far, then ends at the corner;
    the lead, seen before it, leaves the view there, and may brake hard behind it."""
    cfg = PlannerConfig()
    env = cfg.env_limits
    while True:
        r0 = rng.uniform(60.0, 120.0)
        plateau = rng.uniform(25.0, 60.0)
        vis, _ = _occluder(rng, r0, plateau)
        u = rng.uniform(8.0, env.v_max)
        x0 = plateau - rng.uniform(2.0, 20.0)
        v0 = rng.uniform(4.0, 15.0)
        accel = [[0.0, rng.uniform(0.0, 2.0)]]
        if rng.random() < 0.7:
            accel.append([rng.uniform(0.5, 5.0), env.a_min])
        if x0 > 1.0 and braking_now_is_safe(v0, r0, [(x0, u)], cfg):
            lead = {"id": "lead", "p": x0, "v": u, "accel": accel}
            return _family_scenario("corner", duration, v0, vis, [lead])


def gentle_scenario(rng: np.random.Generator, duration: float = 8.0) -> Scenario:
    """A world whose others brake more gently than the ego can (its `a_min` between -4.9 and
    -1.5 m/s²): the ego follows a lead closely, which then brakes at any time; the gap between
    two braking vehicles is least in the first tenths of a second, so cycles start tight."""
    while True:
        a_env = rng.uniform(-4.9, -1.5)
        env = {"v_max": 20.0, "a_min": a_env, "a_max": 3.0}
        cfg = PlannerConfig.from_dict(
            {"env_limits": env, "min_gap": float(rng.choice([0.0, 0.5, 2.0]))}
        )
        r = rng.uniform(30.0, 80.0)
        v0, u = rng.uniform(5.0, 15.0), rng.uniform(0.0, 15.0)
        x0 = rng.uniform(5.0, 40.0)
        t_b = rng.uniform(0.0, 5.0)
        if x0 < r and braking_now_is_safe(v0, r, [(x0, u)], cfg):
            lead = {"id": "lead", "p": x0, "v": u, "accel": [[0.0, 0.0], [t_b, a_env]]}
            return _family_scenario(
                "gentle",
                duration,
                v0,
                {"kind": "range", "r": r},
                [lead],
                environment=env,
                planner={"min_gap": cfg.min_gap},
            )


def _crossing_view(rng: np.random.Generator, z_in: float) -> dict[str, Any]:
    """How far up a crossing road the ego sees: little far away, a corner that opens near
    the junction, early or late; sometimes a parked truck that narrows it again first."""
    far = rng.uniform(0.0, 15.0)
    opens = z_in - rng.uniform(0.5, 20.0)  # where the corner has opened
    start = opens - rng.uniform(2.0, 15.0)
    wide = rng.uniform(20.0, 200.0)
    points = [[start - 30.0, far], [start, far + rng.uniform(0.0, 10.0)]]
    if rng.random() < 0.3:  # a view that shrinks before it opens
        points.append([start + 0.5 * (opens - start), rng.uniform(0.0, far + 1.0)])
    points += [[opens, wide], [z_in + 10.0, wide]]
    return {"kind": "table", "points": points}


def intersection_scenario(rng: np.random.Generator, duration: float = 14.0) -> Scenario:
    """One or two junctions ahead, each with one or two crossing roads (left, right) whose
    traffic has priority: random geometry, views up the crossing roads (corners that open
    early or late, views that shrink), crossing speeds, vehicles (none, emerging from behind
    a corner, braking, stopping, several), and sometimes a lead in the ego's lane."""
    cfg = PlannerConfig()
    env = cfg.env_limits
    while True:
        v0 = rng.uniform(4.0, 15.0)
        r = rng.uniform(60.0, 150.0)
        crossings: list[dict[str, Any]] = []
        z = rng.uniform(35.0, 110.0)
        for junction in range(int(rng.integers(1, 3))):
            lanes = int(rng.integers(1, 3))
            for side in ("left", "right")[:lanes]:
                extent = rng.uniform(3.0, 7.0)
                v_max = rng.uniform(8.0, 17.0)
                vehicles = []
                for k in range(int(rng.integers(0, 3))):
                    v = rng.uniform(0.0, v_max)
                    accel = [[0.0, rng.uniform(-1.0, 3.0)]]
                    if rng.random() < 0.4:
                        accel.append([rng.uniform(0.0, duration), env.a_min])
                    vehicles.append(
                        {
                            "id": f"{side}{junction}-{k}",
                            "d": rng.uniform(5.0, 250.0),
                            "v": v,
                            "length": rng.uniform(3.5, 12.0),
                            "accel": accel,
                        }
                    )
                crossings.append(
                    {
                        "id": f"{side}-{junction}",
                        "zone": [z, z + extent],
                        "width": rng.uniform(3.0, 10.0),
                        "v_max": v_max,
                        "visibility": _crossing_view(rng, z),
                        "vehicles": vehicles,
                    }
                )
                z += extent
            z += rng.uniform(30.0, 80.0)
        leads: list[tuple[float, float]] = []
        lead_cmd: list[list[float]] = []
        if rng.random() < 0.3:
            x0, u = rng.uniform(20.0, 60.0), rng.uniform(3.0, 15.0)
            leads = [(x0, u)]
            lead_cmd = [[0.0, 0.0], [rng.uniform(0.0, duration), env.a_min]]
        if not braking_now_is_safe(v0, r, leads, cfg):
            continue
        doc: dict[str, Any] = {
            "name": "intersection",
            "duration": duration,
            "dt": 0.02,
            "ego": {"p": 0.0, "v": v0, "a": 0.0, "length": 4.5},
            "visibility": {"kind": "range", "r": r},
            "vehicles": [{"id": "lead", "p": x, "v": u, "accel": lead_cmd} for x, u in leads],
            "planner": {"v_des": float(rng.choice([12.0, 15.0]))},
            "crossings": crossings,
        }
        return scenario_from_dict(doc)


FAMILIES = {
    "crest": random_scenario,
    "plateau": plateau_scenario,
    "corner": corner_scenario,
    "gentle": gentle_scenario,
    "intersection": intersection_scenario,
}


def junction_of(trace: dict[str, Any], cid: str) -> list[str]:
    """The crossings the ego must clear together with `cid`: the run of zones around it with
    no room to stop between (the next zone begins less than the ego's length plus `min_gap`
    after one ends), in the order of their zones."""
    crossings = trace["crossings"]
    room = trace["ego_length"] + trace["config"]["min_gap"]
    order = sorted(crossings, key=lambda c: tuple(crossings[c]["zone"]))
    runs: list[list[str]] = []
    for c in order:
        if runs and crossings[c]["zone"][0] - crossings[runs[-1][-1]]["zone"][1] < room:
            runs[-1].append(c)
        else:
            runs.append([c])
    return next(r for r in runs if cid in r)


def clearing_view(trace: dict[str, Any], cid: str) -> bool:
    """Whether, stopped at the stop line of its junction (`min_gap` before the first zone of
    `junction_of`), the ego sees far enough up every crossing of the junction to clear each
    from rest — accelerating at its `a_max` up to `v_max` until its rear has left that zone —
    before a vehicle at that crossing's `v_max` from the view's end can reach it (1 m to
    spare)."""
    crossings = trace["crossings"]
    cfg = trace["config"]
    lim = cfg["ego_limits"]
    junction = junction_of(trace, cid)
    stop = crossings[junction[0]]["zone"][0] - cfg["min_gap"]
    for c in junction:
        dist = crossings[c]["zone"][1] + trace["ego_length"] - stop
        t_clear = reach_time(dist, 0.0, lim["a_max"], lim["v_max"])
        xs, ss = zip(*crossings[c]["visibility"]["points"], strict=True)
        if float(np.interp(stop, xs, ss)) < crossings[c]["v_max"] * t_clear + 1.0:
            return False
    return True


def check_trace(trace: dict, audit: list[str] | None = None) -> list[str]:
    """Problems of one closed loop's trace (empty when every property holds): a collision,
    braking now unsafe at a cycle start (`clients.sim.audit`; `audit`: its result, if already
    computed), a trace that is not kinematically consistent, or a fallback that nothing
    explains — the previous cycle's plan promised this one a safe plan, unless an observation
    broke the planner's assumptions (a warning)."""
    problems = list(audit_trace(trace) if audit is None else audit)
    s = trace["summary"]
    if s["collision"]:
        problems.append(f"collision at t={s['collision_t']:.2f}")
    if s.get("zone_conflict"):
        problems.append(f"zone conflict at t={s['zone_conflict_t']:.2f}")
    crossings = trace.get("crossings") or {}
    if crossings and not trace["vehicles"] and all(not r["vehicles"] for r in crossings.values()):
        problems += deadlocks(trace)
    err = kinematic_error(trace)
    if err > KINEMATIC_TOL:
        problems.append(f"the trace is not kinematically consistent: a step is {err:.4f} m off")
    explained = False
    for c in trace["cycles"]:
        explained |= any(
            w["code"] in ("implausible_motion", "unexpected_participant", "speed_above_limit")
            for w in c["warnings"]
        )
        if c["status"] == "fallback" and c["t"] > 0.0 and not explained:
            problems.append(
                f"fallback at t={c['t']:.2f} that no observation explains: {c['reason']}"
            )
    return problems


WAIT_LIMIT = 2.0  # [s] standing this long before a crossing it could clear is a deadlock


def deadlocks(trace: dict[str, Any]) -> list[str]:
    """Where nobody comes: stretches of `WAIT_LIMIT` or more that the ego stands still before
    a crossing it has not crossed whose view at the stop line suffices (`clearing_view`)."""
    t = np.asarray(trace["ego"]["t"])
    v = np.asarray(trace["ego"]["v"])
    rear = np.asarray(trace["ego"]["p"]) - trace["ego_length"]
    out = []
    for cid, rows in trace["crossings"].items():
        if not clearing_view(trace, cid):
            continue
        waiting = (v < 0.05) & (rear < rows["zone"][1])
        start = None
        for k in range(t.size + 1):
            if k < t.size and waiting[k]:
                start = k if start is None else start
                continue
            if start is not None and t[k - 1] - t[start] >= WAIT_LIMIT:
                out.append(
                    f"crossing {cid}: the ego waits {t[k - 1] - t[start]:.1f} s from "
                    f"t={t[start]:.2f} though its view at the stop line suffices and nobody comes"
                )
            start = None
    return out


def check_run(scenario: Scenario, planner: str, smoothing: bool = True) -> list[str]:
    """Problems found in one closed loop (`check_trace`)."""
    return check_trace(simulate(scenario, planner, smoothing=smoothing))


def add_campaign_args(ap: argparse.ArgumentParser, runs: int, seed: int) -> None:
    """`--runs`, `--seed` and `--families`, as every campaign over the families takes them."""
    ap.add_argument("--runs", type=int, default=runs, help="scenarios, spread over the families")
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument(
        "--families",
        default=",".join(FAMILIES),
        help=f"comma-separated, of {', '.join(FAMILIES)} (default: all)",
    )


def campaign_families(ap: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The families asked for; a usage error (exit 2) for an unknown one or `--runs` < 1."""
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown or not families:
        ap.error(
            f"--families: unknown {', '.join(unknown) or '(none given)'}; "
            f"choose from {', '.join(FAMILIES)}"
        )
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    return families


def main(argv: list[str] | None = None) -> int:
    print(
        "the sweep is a command of its own now: hopeplan sweep --runs N --seed S "
        "[--families ...] [--backend local|ray] --out DIR (hopeplan sweep -h)",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
