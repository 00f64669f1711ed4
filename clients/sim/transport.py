"""The seam between the closed-loop simulator and a planner, in the public contract's JSON.

A transport opens planning sessions; a session answers one OBS document with one PLAN
document (CONTRACTS.md). The in-process transport calls the planner directly; the REST and
Zenoh transports talk to a running `hopeplan serve`.
"""

from __future__ import annotations

from typing import Any, Protocol

from planner import (
    ConfigError,
    EgoState,
    Observation,
    Planner,
    PlannerConfig,
    PlanningSession,
    visibility_from_dict,
)
from planner.crossing import crossing_obs_from_dicts, crossings_from_dicts
from planner.state import vehicle


class Session(Protocol):
    def plan(self, obs: dict[str, Any]) -> dict[str, Any]: ...

    def close(self) -> None: ...


class Transport(Protocol):
    def open_session(
        self,
        planner: str,
        config: dict[str, Any],
        visibility: dict[str, Any],
        smoothing: bool,
        entries: tuple[float, ...] = (),
        crossings: tuple[dict[str, Any], ...] = (),
    ) -> Session: ...

    def close(self) -> None: ...


def observation_from_dict(obs: dict[str, Any]) -> Observation:
    """An OBS document as a planner observation; a missing field is a ConfigError naming it."""

    def need(doc: Any, key: str, where: str) -> Any:
        if not isinstance(doc, dict) or key not in doc:
            raise ConfigError(where + key, "is required")
        return doc[key]

    ego = need(obs, "ego", "")
    vehicles = obs.get("vehicles", []) if isinstance(obs, dict) else []
    return Observation(
        t=need(obs, "t", ""),
        ego=EgoState(
            need(ego, "p", "ego."),
            need(ego, "v", "ego."),
            ego.get("a", 0.0),
            ego.get("lane"),
            ego.get("length"),
        ),
        vehicles=tuple(
            vehicle(
                i,
                need(v, "id", f"vehicles.{i}."),
                need(v, "p", f"vehicles.{i}."),
                need(v, "v", f"vehicles.{i}."),
                v.get("lane"),
                v.get("length"),
            )
            for i, v in enumerate(vehicles)
        ),
        fov_end=obs.get("fov_end"),
        crossings=crossing_obs_from_dicts(obs.get("crossings", [])),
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

    def open_session(
        self,
        planner: str,
        config: dict[str, Any],
        visibility: dict[str, Any],
        smoothing: bool,
        entries: tuple[float, ...] = (),
        crossings: tuple[dict[str, Any], ...] = (),
    ) -> InprocSession:
        p = Planner(
            PlannerConfig.from_dict(config),
            visibility_from_dict(visibility),
            planner,
            smoothing=smoothing,
            crossings=crossings_from_dicts(list(crossings)),
        )
        return InprocSession(PlanningSession(p, tuple(entries)))

    def close(self) -> None:
        pass
