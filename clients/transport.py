"""The seam between the closed-loop simulator and a planner, in the public contract's JSON.

A transport opens planning sessions; a session answers one OBS document with one PLAN
document (CONTRACTS.md). The in-process transport calls the planner directly; the REST and
Zenoh transports talk to a running `hopeplan serve`.
"""

from __future__ import annotations

from typing import Any, Protocol

from planner import (
    EgoState,
    Observation,
    Planner,
    PlannerConfig,
    PlanningSession,
    VehicleObs,
    visibility_from_dict,
)


class Session(Protocol):
    def plan(self, obs: dict[str, Any]) -> dict[str, Any]: ...

    def close(self) -> None: ...


class Transport(Protocol):
    def open_session(self, planner: str, config: dict[str, Any], visibility: dict[str, Any],
                     smoothing: bool) -> Session: ...

    def close(self) -> None: ...


def observation_from_dict(obs: dict[str, Any]) -> Observation:
    ego = obs["ego"]
    return Observation(
        t=obs["t"],
        ego=EgoState(ego["p"], ego["v"], ego.get("a", 0.0)),
        vehicles=tuple(VehicleObs(v["id"], v["p"], v["v"]) for v in obs.get("vehicles", [])),
        fov_end=obs.get("fov_end"),
    )


class InprocSession:
    def __init__(self, session: PlanningSession) -> None:
        self.session = session

    def plan(self, obs: dict[str, Any]) -> dict[str, Any]:
        return self.session.step(observation_from_dict(obs)).to_dict()

    def close(self) -> None:
        pass


class InprocTransport:
    """Plans in this process (no service)."""

    def open_session(self, planner: str, config: dict[str, Any], visibility: dict[str, Any],
                     smoothing: bool) -> InprocSession:
        p = Planner(PlannerConfig.from_dict(config), visibility_from_dict(visibility), planner,
                    smoothing=smoothing)
        return InprocSession(PlanningSession(p))

    def close(self) -> None:
        pass
