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
from planner.state import vehicle
from service.errors import InvalidInput, from_planner
from service.schemas import MAX_TRAJECTORY_SAMPLES, MAX_TREE_WORK, ObservationIn


@dataclass(frozen=True, slots=True)
class PlannerSpec:
    """What a planning worker needs to build (and cache) a planner; `key` identifies it."""

    config: PlannerConfig
    visibility: Visibility
    variant: str
    smoothing: bool
    key: str

    def build(self) -> Planner:
        return Planner(self.config, self.visibility, self.variant, smoothing=self.smoothing)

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
        }


def planner_spec(
    planner: str, config: dict[str, Any], visibility: dict[str, Any], smoothing: bool
) -> PlannerSpec:
    """Validated planner parts; raises InvalidInput naming the field."""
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
    key = json.dumps([cfg.to_dict(), vis.to_dict(), variant, smoothing], sort_keys=True)
    return PlannerSpec(cfg, vis, variant, smoothing, key)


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
        )
    except HopeplanError as exc:
        raise from_planner(exc, prefix) from None
