"""Crossings the service tests share: a junction 50 m ahead of a crest-model road, two crossing
roads hidden by buildings until the ego is close, and an approach to it (OBS documents)."""

from __future__ import annotations

from typing import Any

from clients.sim.transport import observation_from_dict
from planner import Observation, Planner, PlannerConfig, PlanningSession
from planner.crossing import crossings_from_dicts
from planner.visibility import PAPER_CREST

CORNER = {"kind": "table", "points": [[0.0, 5.0], [40.0, 12.0], [47.0, 60.0], [50.0, 150.0]]}
# Given in this order; the planner orders them by their zones (left, then right).
CROSSINGS: list[dict[str, Any]] = [
    {"id": "right", "zone": [53.5, 57.0], "width": 7.0, "v_max": 14.0, "visibility": CORNER},
    {"id": "left", "zone": [50.0, 53.5], "width": 7.0, "v_max": 14.0, "visibility": CORNER},
]
CAR = {"id": "c1", "d": 8.0, "v": 13.0}


def crossing_obs(t: float, p: float, v: float, *shown: dict[str, Any]) -> dict[str, Any]:
    """An OBS near the junction: the ego (4.5 m long) at `p`, what it sees of the crossings."""
    return {
        "t": t,
        "ego": {"p": p, "v": v, "length": 4.5},
        "fov_end": p + 150.0,
        "crossings": list(shown),
    }


# The left road's car comes into view 8 m from the zone; the view shrinks (4 m) and it is gone.
APPROACH = [
    crossing_obs(0.0, 20.0, 12.0),
    crossing_obs(0.2, 22.4, 12.0, {"id": "left", "vehicles": [CAR]}),
    crossing_obs(0.4, 24.8, 11.6, {"id": "left", "vehicles": [{**CAR, "d": 5.4}]}),
    crossing_obs(0.6, 27.1, 11.0, {"id": "left", "seen": 4.0, "vehicles": []}),
    crossing_obs(0.8, 29.2, 10.4),
]


def observation(doc: dict[str, Any]) -> Observation:
    """The planner's observation of an OBS document (as the simulator's own transport reads
    it, crossings included)."""
    return observation_from_dict(doc)


def planner(config: dict[str, Any], smoothing: bool = False) -> Planner:
    """The in-process planner of a session or plan with `CROSSINGS` and the crest model."""
    return Planner(
        PlannerConfig.from_dict(config),
        PAPER_CREST,
        smoothing=smoothing,
        crossings=crossings_from_dicts(CROSSINGS),
    )


def session(config: dict[str, Any], smoothing: bool = False) -> PlanningSession:
    return PlanningSession(planner(config, smoothing))
