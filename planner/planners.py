"""The three planners of the paper's comparison, and a session that tracks hidden participants.

- `hope_only`: the tree with feasibility and hope only;
- `safety_filter`: `hope_only`, then the plan's first segment + braking is checked against every
  evolution from now; if it fails the vehicle brakes (status `intervention`);
- `contingency`: the full tree with prepare and first-level safety (status `fallback` when no
  branch survives: the vehicle brakes).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from planner.checks import World
from planner.config import Limits, PlannerConfig
from planner.conflict import fallback_motion
from planner.crossing import (
    EGO_LENGTH,
    Crossing,
    CrossingBelief,
    CrossingTracker,
    CrossingWorld,
    Motion,
    in_zone_order,
)
from planner.crossing_checks import check_first_level as _first_level
from planner.crossing_checks import fallback_now
from planner.errors import ConfigError
from planner.segments import brake_actions
from planner.smoothing import Smoother, SmoothingStatus, not_applied
from planner.state import Ignored, Observation
from planner.tracker import Belief, BeliefWarning, HiddenTracker, TrackedBound
from planner.tree import (
    CONTINGENCY,
    HOPE_ONLY,
    Branch,
    TreeResult,
    build_tree,
)
from planner.visibility import DEFAULT_VISIBILITY, ObservedVisibility, Visibility

SPEED_ROUNDING = 1e-9  # [m/s] a served speed this far below zero is a rounding error


class Variant(enum.StrEnum):
    HOPE_ONLY = "hope_only"
    SAFETY_FILTER = "safety_filter"
    CONTINGENCY = "contingency"


class Status(enum.StrEnum):
    NOMINAL = "nominal"
    FALLBACK = "fallback"
    INTERVENTION = "intervention"


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Sampled plan on a uniform grid: absolute `t` [s], `p, v, a` and forward-difference `j`."""

    dt: float
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @classmethod
    def from_samples(
        cls, dt: float, t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> Trajectory:
        """The samples; speeds a rounding error below zero (a stop) are served as zero, so that
        a simulator following the plan never reports a negative speed."""
        v = np.where((v < 0.0) & (v >= -SPEED_ROUNDING), 0.0, v)
        j = np.zeros_like(a)
        j[:-1] = np.diff(a) / dt
        return cls(dt, t, p, v, a, j)

    def jerk_cost(self) -> float:
        """`∫ j² dt` from the sampled accelerations (jumps included)."""
        return float(np.sum(self.j[:-1] ** 2) * self.dt)

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        """JSON-ready; with `arrays` the samples stay (contiguous) numpy arrays, for encoders
        that write those directly."""
        samples = {"t": self.t, "p": self.p, "v": self.v, "a": self.a, "j": self.j}
        if arrays:
            return {"dt": self.dt, **{k: np.ascontiguousarray(x) for k, x in samples.items()}}
        return {"dt": self.dt, **{k: x.tolist() for k, x in samples.items()}}


@dataclass(slots=True)
class Plan:
    status: Status
    t0: float
    trajectory: Trajectory
    hidden_lower: float
    plan_ms: float
    levels: list[dict[str, int]]
    reason: str = ""
    smoothing: dict[str, Any] = field(
        default_factory=lambda: not_applied(SmoothingStatus.DISABLED, "smoothing is off")
    )
    branch: Branch | None = None
    tracked: tuple[TrackedBound, ...] = ()
    warnings: tuple[BeliefWarning, ...] = ()
    visibility: dict[str, Any] = field(default_factory=dict)
    ignored: tuple[Ignored, ...] = ()
    crossings: tuple[CrossingBelief, ...] = ()

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        """The PLAN document of the public contract (JSON-ready, finite numbers only; with
        `arrays`, the trajectory's samples as numpy arrays). `hidden.lower` is the lowest
        position any participant the ego does not see may occupy; `hidden.tracked` lists those
        it saw before."""
        lower = self.hidden_lower if np.isfinite(self.hidden_lower) else None
        return {
            "status": str(self.status),
            "t0": self.t0,
            "reason": self.reason,
            "trajectory": self.trajectory.to_dict(arrays),
            "smoothing": self.smoothing,
            "hidden": {
                "lower": lower,
                "tracked": [b.to_dict() for b in self.tracked],
                "crossings": [c.to_dict() for c in self.crossings],
            },
            "warnings": [w.to_dict() for w in self.warnings],
            "ignored": [i.to_dict() for i in self.ignored],
            "visibility": self.visibility,
            "stats": {"plan_ms": self.plan_ms, "levels": self.levels},
        }


def output_times(cfg: PlannerConfig) -> np.ndarray:
    """Times of the served samples relative to the plan's start: `0, dt_out, …, horizon`."""
    n = round(cfg.horizon / cfg.dt_out)
    return np.arange(n + 1) * cfg.dt_out


def observed_fov_end(obs: Observation, visibility: Visibility) -> float:
    """Where the view ends for `obs` [m]: its own `fov_end`, else the visibility model's."""
    return float(obs.fov_end if obs.fov_end is not None else visibility.fov_end(obs.ego.p))


def plan_view(visibility: Visibility, obs: Observation) -> tuple[Visibility, dict[str, Any]]:
    """The visibility model a plan from `obs` uses, and how the PLAN describes it: the
    configured model, or — without one (`observed`) — the range seen now, held."""
    fov = observed_fov_end(obs, visibility)
    if isinstance(visibility, ObservedVisibility):
        model = visibility.at(fov, obs.ego.p)
        return model, {"kind": "observed", "r": model.r, "fov_end": fov}
    return visibility, {**visibility.to_dict(), "fov_end": fov}


def braking_plan(
    config: PlannerConfig,
    obs: Observation,
    hidden_lower: float,
    status: Status,
    reason: str,
    t_start: float | None = None,
) -> Plan:
    """Braking at the ego's `a_min` from the observed state over the horizon: the fallback."""
    times = output_times(config)
    ego = obs.ego
    seg = brake_actions(
        np.array([ego.p]), np.array([ego.v]), config.ego_limits.a_min, config.horizon
    )
    p, v, a = (x[0] for x in seg.state_at(times[None, :]))
    traj = Trajectory.from_samples(config.dt_out, obs.t + times, p, v, a)
    plan_ms = 0.0 if t_start is None else (time.perf_counter() - t_start) * 1e3
    return Plan(status, obs.t, traj, float(hidden_lower), plan_ms, [], reason)


def motion_plan(
    config: PlannerConfig,
    obs: Observation,
    motion: Motion,
    hidden_lower: float,
    status: Status,
    reason: str,
    t_start: float,
) -> Plan:
    """A fallback motion from the observed state over the horizon (clearing a crossing)."""
    times = output_times(config)
    p, v, a = (np.asarray(x, dtype=float).reshape(-1) for x in motion.state_at(times))
    traj = Trajectory.from_samples(config.dt_out, obs.t + times, p, v, a)
    plan_ms = (time.perf_counter() - t_start) * 1e3
    return Plan(status, obs.t, traj, float(hidden_lower), plan_ms, [], reason)


class Planner:
    """One planner variant with its configuration and visibility model (stateless per plan)."""

    def __init__(
        self,
        config: PlannerConfig | None = None,
        visibility: Visibility | None = None,
        variant: Variant | str = Variant.CONTINGENCY,
        smoothing: bool = True,
        crossings: tuple[Crossing, ...] = (),
    ) -> None:
        self.config = config or PlannerConfig()
        self.visibility = visibility or DEFAULT_VISIBILITY
        # in the order of their zones along the path (the clearing fallbacks' order)
        self.crossings = in_zone_order(crossings)
        try:
            self.variant = Variant(variant)
        except ValueError:
            raise ConfigError(
                "planner", f"must be one of {[v.value for v in Variant]}, got {variant!r}"
            ) from None
        self.smoothing = smoothing
        self._times = output_times(self.config)
        # The smoothing QP is set up once; it re-checks what each variant checks (the safety
        # filter's first-level check included, so that what is served passes the filter).
        self._smoother = (
            Smoother(
                self.config,
                self.visibility,
                prepare=self.variant is Variant.CONTINGENCY,
                first_level=self.variant is not Variant.HOPE_ONLY,
            )
            if smoothing
            else None
        )

    def fov_end(self, obs: Observation) -> float:
        return observed_fov_end(obs, self.visibility)

    def view(self, obs: Observation) -> tuple[Visibility, dict[str, Any]]:
        return plan_view(self.visibility, obs)

    def world(
        self,
        obs: Observation,
        hidden_lower: float,
        tracked: tuple[TrackedBound, ...] = (),
        crossings: tuple[CrossingBelief, ...] = (),
    ) -> World:
        x = np.array([v.p for v in obs.ahead], dtype=float)
        u = np.array([v.v for v in obs.ahead], dtype=float)
        held = {b.id: b for b in crossings}
        a_max = self.config.env_limits.a_max
        return World(
            x,
            u,
            float(hidden_lower),
            np.array([b.p_min for b in tracked], dtype=float),
            np.array([b.v_min for b in tracked], dtype=float),
            tuple(CrossingWorld.of(c, held[c.id], a_max) for c in self.crossings),
            obs.ego.length if obs.ego.length is not None else EGO_LENGTH,
        )

    def crossing_beliefs(self, obs: Observation) -> tuple[CrossingBelief, ...]:
        """Without a session: each crossing as this observation alone shows it — a tracker's
        first update (nothing hides where the view reaches now; vehicles past the zone have
        left; faster speeds widen the limit)."""
        check_crossing_ids(obs, self.crossings)
        given = {c.id: c for c in obs.crossings}
        a_max = self.config.env_limits.a_max
        return tuple(
            CrossingTracker(c, a_max).update(obs.t, obs.ego.p, given.get(c.id))
            for c in self.crossings
        )

    def _beliefs_of(self, belief: Belief | None, obs: Observation) -> tuple[CrossingBelief, ...]:
        """The crossings' beliefs to plan with: a session's, else the observation's own."""
        if belief is not None and len(belief.crossings) == len(self.crossings):
            return belief.crossings
        return self.crossing_beliefs(obs) if self.crossings else ()

    def plan(
        self, obs: Observation, hidden_lower: float | None = None, belief: Belief | None = None
    ) -> Plan:
        """Plan from an observation and what is believed of the participants not seen: a
        session's `belief` (`SessionTracker.observe`), else `hidden_lower`, the lower end of
        the hidden set (without it, the set starts at the view's end)."""
        t_start = time.perf_counter()
        tracked: tuple[TrackedBound, ...] = ()
        notes: list[BeliefWarning] = []
        if belief is not None:
            h0, tracked, notes = belief.lower, belief.tracked, list(belief.warnings)
        elif hidden_lower is None:  # a view ending behind the ego leaves nothing seen ahead
            h0 = max(self.fov_end(obs), obs.ego.p)
        else:
            h0 = float(hidden_lower)
            if h0 < obs.ego.p:
                raise ConfigError(
                    "hidden_lower",
                    f"must not lie behind the ego front ({h0} < ego.p = {obs.ego.p})",
                )
        crossing_beliefs = self._beliefs_of(belief, obs)
        if belief is None:  # (a session's belief carries them already)
            notes += [BeliefWarning(*w) for b in crossing_beliefs for w in b.warnings]
        world = self.world(obs, h0, tracked, crossing_beliefs)
        nearest = min([h0, *(b.p_min for b in tracked)])
        cfg, ego = self.config, obs.ego
        notes += self._ego_notes(obs)
        vis, view = self.view(obs)
        if obs.contacts:  # nothing to plan: brake, and say why
            notes.append(
                BeliefWarning(
                    "contact",
                    f"vehicle {obs.contacts[0]}: it overlaps the "
                    "ego in its lane (its rear is behind the ego's front, "
                    "its front ahead of the ego's rear)",
                )
            )
            plan = braking_plan(
                cfg,
                obs,
                nearest,
                Status.FALLBACK,
                f"contact with vehicle {', '.join(obs.contacts)}",
                t_start,
            )
            plan.tracked, plan.warnings, plan.visibility = tracked, tuple(notes), view
            plan.ignored, plan.crossings = obs.ignored, crossing_beliefs
            if self._smoother is not None:
                plan.smoothing = not_applied(SmoothingStatus.SKIPPED, "nothing to smooth: contact")
            return plan
        checks = CONTINGENCY if self.variant is Variant.CONTINGENCY else HOPE_ONLY
        result: TreeResult = build_tree(ego.p, ego.v, ego.a, world, cfg, vis, checks)
        status, reason, branch = Status.NOMINAL, "", result.branch
        if branch is None:
            last = result.levels[-1]
            status = Status.FALLBACK
            reason = (
                f"no branch survived level {len(result.levels) - 1}: of "
                f"{last.candidates} candidates {last.feasible} feasible, {last.hope} "
                f"hoped-for, {last.prepared} prepared and safe"
            )
        elif self.variant is Variant.SAFETY_FILTER and not bool(
            _first_level(branch.segments[0], world, cfg)[0]
        ):
            status, reason = (
                Status.INTERVENTION,
                "first segment + braking may collide with a reachable participant",
            )
            branch = None
        smoothing = not_applied(SmoothingStatus.DISABLED, "smoothing is off")
        profile = None
        if self._smoother is not None and branch is not None:
            smoothed = self._smoother.smooth((ego.p, ego.v, ego.a), branch, world, obs.t, vis)
            profile, smoothing = smoothed.profile, smoothed.to_dict()
        elif self._smoother is not None:
            smoothing = not_applied(SmoothingStatus.SKIPPED, f"nothing to smooth: {status}")
        if branch is None:
            clear = status is Status.FALLBACK and self.variant is Variant.CONTINGENCY
            plan, safe = self._fallback(obs, world, nearest, status, reason, t_start, clear)
            notes += plan.warnings if safe else (self._unsafe(),)
            plan.levels = [s.to_dict() for s in result.levels]
            plan.smoothing, plan.tracked, plan.warnings = smoothing, tracked, tuple(notes)
            plan.visibility, plan.ignored = view, obs.ignored
            plan.crossings = crossing_beliefs
            return plan
        if profile is not None:  # checked within 1e-9 of the limits; served within them
            p, v, a = profile.state_at(self._times)
            v = np.clip(v, 0.0, cfg.ego_limits.v_max)
        else:
            p, v, a = branch.sample(self._times)
        traj = Trajectory.from_samples(cfg.dt_out, obs.t + self._times, p, v, a)
        plan_ms = (time.perf_counter() - t_start) * 1e3
        return Plan(
            status,
            obs.t,
            traj,
            nearest,
            plan_ms,
            [s.to_dict() for s in result.levels],
            reason,
            smoothing=smoothing,
            branch=branch,
            tracked=tracked,
            warnings=tuple(notes),
            visibility=view,
            ignored=obs.ignored,
            crossings=crossing_beliefs,
        )

    def _fallback(
        self,
        obs: Observation,
        world: World,
        nearest: float,
        status: Status,
        reason: str,
        t_start: float,
        clear: bool = True,
    ) -> tuple[Plan, bool]:
        """The plan when there is no branch to serve, and whether it is safe: the first
        fallback safe now (`safe_fallback`) — braking, or, where braking would stop inside a
        zone and `clear` allows, clearing it — else braking."""
        cfg, ego = self.config, obs.ego
        way = self.safe_fallback(obs, world)
        if way > 0 and clear:
            motion = fallback_motion(
                np.array([ego.p]),
                np.array([min(ego.v, cfg.ego_limits.v_max)]),
                np.zeros(1),
                0.0,
                way,
                world.crossings,
                world.ego_length,
                cfg,
            )
            reason += f"; clearing crossing {self.crossings[way - 1].id}"
            return motion_plan(cfg, obs, motion, nearest, status, reason, t_start), True
        plan = braking_plan(cfg, obs, nearest, status, reason, t_start)
        if way > 0:  # this planner brakes (the paper's baselines), where clearing was safe
            plan.warnings = (
                BeliefWarning(
                    "unsafe_state",
                    "braking now at ego_limits.a_min may stop inside the zone of crossing "
                    f"{self.crossings[way - 1].id} before crossing traffic could be gone: only "
                    f"clearing it would be safe, and the {self.variant} planner brakes",
                ),
            )
        return plan, way >= 0

    def _unsafe(self) -> BeliefWarning:
        return BeliefWarning(
            "unsafe_state",
            "braking now at ego_limits.a_min may not stay clear of "
            "every participant that can be where the ego cannot see or brake hard "
            "ahead"
            + (" (nor can it clear a crossing in time)" if self.crossings else "")
            + ": the state is unsafe already",
        )

    def abandoned(self, obs: Observation, belief: Belief, reason: str) -> Plan:
        """The plan served when planning is abandoned (a missed deadline, a failed worker):
        as when no branch survives — the fallback that is safe now, braking or clearing a
        crossing — from the observation and the belief, without a tree (a few numpy steps per
        crossing and fallback: under a millisecond for a junction of two crossings)."""
        t_start = time.perf_counter()
        beliefs = self._beliefs_of(belief, obs)
        world = self.world(obs, belief.lower, belief.tracked, beliefs)
        plan, safe = self._fallback(
            obs, world, belief.nearest, Status.FALLBACK, reason, t_start, clear=True
        )
        plan.tracked, plan.ignored, plan.crossings = belief.tracked, obs.ignored, beliefs
        plan.warnings = belief.warnings + (plan.warnings if safe else (self._unsafe(),))
        return plan

    def safe_fallback(self, obs: Observation, world: World) -> int:
        """Which fallback is safe now against every evolution of the world (`fallback_now`):
        0 braking (exactly; without crossings no other motion can be safer), `k` clearing the
        `k`-th crossing, -1 none."""
        return int(
            fallback_now(np.array([obs.ego.p]), np.array([obs.ego.v]), world, self.config)[0]
        )

    def _ego_notes(self, obs: Observation) -> list[BeliefWarning]:
        lim, ego = self.config.ego_limits, obs.ego
        out = []
        if ego.v > lim.v_max + 1e-9:
            out.append(
                BeliefWarning(
                    "ego_outside_limits",
                    f"ego.v = {ego.v} m/s exceeds "
                    f"ego_limits.v_max = {lim.v_max} m/s: only braking is "
                    "planned",
                )
            )
        if not lim.a_min - 1e-9 <= ego.a <= lim.a_max + 1e-9:
            out.append(
                BeliefWarning(
                    "ego_outside_limits",
                    f"ego.a = {ego.a} m/s² is outside "
                    f"ego_limits [{lim.a_min}, {lim.a_max}] m/s²: only braking "
                    "is planned",
                )
            )
        return out


class SessionTracker:
    """What a session keeps between observations: their time order and the belief about the
    participants the ego does not see (`planner.tracker`).

    `observe` advances the tracker to an observation and returns the belief to plan with; an
    observation that is not later than the previous one is refused (`ConfigError` on field
    `t`) and changes nothing.
    """

    def __init__(
        self,
        visibility: Visibility,
        env: Limits,
        entries: tuple[float, ...] = (),
        crossings: tuple[Crossing, ...] = (),
    ) -> None:
        self.visibility = visibility
        self.env = env
        self.entries = entries
        # in the order of their zones, as the planner keeps them
        self.crossings = in_zone_order(crossings)
        self.tracker: HiddenTracker | None = None
        self.crossing_trackers = [CrossingTracker(c, env.a_max) for c in self.crossings]
        self.last_t: float | None = None

    def observe(self, obs: Observation) -> Belief:
        if self.last_t is not None and not obs.t > self.last_t:
            raise ConfigError("t", f"must increase: {obs.t} after {self.last_t}")
        fov = observed_fov_end(obs, self.visibility)
        check_crossing_ids(obs, self.crossings)  # before anything changes
        if self.tracker is None:
            self.tracker = HiddenTracker(self.env, [(obs.ego.p, np.inf)], self.entries, t=obs.t)
        belief = self.tracker.update(
            obs.t, (obs.ego.p, fov), [(v.id, v.p, v.v) for v in obs.ahead], ahead_of=obs.ego.p
        )
        if self.crossing_trackers:
            given = {c.id: c for c in obs.crossings}
            held = tuple(
                tr.update(obs.t, obs.ego.p, given.get(tr.crossing.id))
                for tr in self.crossing_trackers
            )
            notes = tuple(BeliefWarning(code, msg) for c in held for code, msg in c.warnings)
            belief = replace(belief, warnings=belief.warnings + notes, crossings=held)
        self.last_t = obs.t
        return belief


def check_crossing_ids(obs: Observation, crossings: tuple[Crossing, ...]) -> None:
    """Every crossing an observation reports must be one of the session's."""
    known = {c.id for c in crossings}
    for i, c in enumerate(obs.crossings):
        if c.id not in known:
            raise ConfigError(
                f"crossings.{i}.id",
                f"{c.id!r} is not a crossing of this session"
                + (f" (known: {', '.join(sorted(known))})" if known else " (it has none)"),
            )


class PlanningSession(SessionTracker):
    """A planner plus the hidden-participant tracker it keeps between observations."""

    def __init__(self, planner: Planner, entries: tuple[float, ...] = ()) -> None:
        super().__init__(planner.visibility, planner.config.env_limits, entries, planner.crossings)
        self.planner = planner

    def step(self, obs: Observation) -> Plan:
        return self.planner.plan(obs, belief=self.observe(obs))
