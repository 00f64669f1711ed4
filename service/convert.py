"""Requests become planner objects here, once, at the edge."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from planner import (
    EgoState,
    HopeplanError,
    Observation,
    Planner,
    PlannerConfig,
    Variant,
    Visibility,
    visibility_from_dict,
)
from planner.crossing import (
    Crossing,
    crossing_obs_from_dicts,
    crossings_from_dicts,
)
from planner.planners import check_crossing_ids
from planner.state import vehicle
from service.errors import InvalidInput, from_planner
from service.schemas import MAX_TRAJECTORY_SAMPLES, MAX_TREE_WORK, ObservationIn


@dataclass(frozen=True, slots=True)
class PlannerSpec:
    """What a planning worker needs to build (and cache) a planner; `key` identifies it.
    `crossings` are in the request's order (the planner orders them by their zones)."""

    config: PlannerConfig
    visibility: Visibility
    variant: str
    smoothing: bool
    key: str
    crossings: tuple[Crossing, ...] = ()

    def build(self) -> Planner:
        return Planner(
            self.config,
            self.visibility,
            self.variant,
            smoothing=self.smoothing,
            crossings=self.crossings,
        )

    def check_crossings(self, obs: Observation, prefix: str = "") -> None:
        """InvalidInput, naming `{prefix}crossings.{i}.id`, for an observation that reports a
        crossing the request (or session) does not have."""
        try:
            check_crossing_ids(obs, self.crossings)
        except HopeplanError as exc:
            raise from_planner(exc, prefix) from None

    def fov_end(self, obs: Observation, prefix: str = "") -> float:
        """Where the view ends for `obs` [m] (its own `fov_end`, else the model's); without a
        model (`observed`) an observation lacking it is InvalidInput naming the field."""
        if obs.fov_end is not None:
            return float(obs.fov_end)
        try:
            return float(self.visibility.fov_end(obs.ego.p))
        except HopeplanError as exc:
            raise from_planner(exc, prefix) from None

    def describe(self) -> dict[str, Any]:
        return {
            "planner": self.variant,
            "config": self.config.to_dict(),
            "visibility": self.visibility.to_dict(),
            "smoothing": self.smoothing,
            "crossings": [c.to_dict() for c in self.crossings],
        }


def planner_spec(
    planner: str,
    config: dict[str, Any],
    visibility: dict[str, Any],
    smoothing: bool,
    crossings: list[dict[str, Any]] | tuple[dict[str, Any], ...] = (),
) -> PlannerSpec:
    """Validated planner parts (`crossings` in their wire form); raises InvalidInput naming
    the field."""
    try:
        cfg = PlannerConfig.from_dict(config)
    except HopeplanError as exc:
        raise from_planner(exc, "config.") from None
    work = cfg.levels * cfg.bins * cfg.samples
    if work > MAX_TREE_WORK:
        raise InvalidInput(
            "config.samples", f"levels × bins × samples = {work} exceeds {MAX_TREE_WORK}"
        )
    n_out = round(cfg.horizon / cfg.dt_out)
    if n_out > MAX_TRAJECTORY_SAMPLES:
        raise InvalidInput(
            "config.dt_out", f"horizon / dt_out = {n_out} samples exceeds {MAX_TRAJECTORY_SAMPLES}"
        )
    try:
        vis = visibility_from_dict(visibility)
        variant = Variant(planner).value
    except HopeplanError as exc:
        raise from_planner(exc) from None
    except ValueError:
        raise InvalidInput("planner", f"must be one of {[v.value for v in Variant]}") from None
    try:
        parsed = crossings_from_dicts(list(crossings))
    except HopeplanError as exc:
        raise from_planner(exc) from None
    parts: list[Any] = [cfg.to_dict(), vis.to_dict(), variant, smoothing]
    if parsed:  # the key of a spec without crossings stays what it was
        parts.append([c.to_dict() for c in parsed])
    key = json.dumps(parts, sort_keys=True)
    return PlannerSpec(cfg, vis, variant, smoothing, key, parsed)


def observation(obs: ObservationIn, prefix: str = "") -> Observation:
    """The planner's Observation; raises InvalidInput naming the field (under `prefix`)."""
    if obs.fov_end is not None and obs.fov_end < obs.ego.p:
        raise InvalidInput(f"{prefix}fov_end", "must not lie behind the ego (ego.p)")
    try:
        return Observation(
            t=obs.t,
            ego=EgoState(obs.ego.p, obs.ego.v, obs.ego.a, obs.ego.lane, obs.ego.length),
            vehicles=tuple(
                vehicle(i, v.id, v.p, v.v, v.lane, v.length) for i, v in enumerate(obs.vehicles)
            ),
            fov_end=obs.fov_end,
            crossings=crossing_obs_from_dicts([c.model_dump() for c in obs.crossings]),
        )
    except HopeplanError as exc:
        raise from_planner(exc, prefix) from None
