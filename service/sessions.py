"""Planning sessions: the hidden-participant tracker lives here, in the service's process.

Each session keeps a `planner.SessionTracker` (the hidden set of its lane and one per crossing,
the crossings in the planner's order): it advances the tracker (and checks that `t` increases)
exactly as `planner.PlanningSession` does in-process, and the plan itself is computed by a
worker from `(spec, observation, belief)`.
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from planner import Belief, ConfigError, Observation, SessionTracker
from planner.crossing import CrossingBelief
from service.convert import PlannerSpec
from service.errors import Conflict, NotFound, Unavailable


@dataclass(frozen=True, slots=True)
class PlanJob:
    """What a worker plans: the observation and the belief about what is not seen."""

    obs: Observation
    belief: Belief


class ServiceSession:
    """One session: its planner spec, its worker, its deadline [s] (None: none), its tracker.

    `clock()` gives the time [s] its last use is measured in (the store's clock).
    """

    def __init__(
        self,
        sid: str,
        spec: PlannerSpec,
        worker: int,
        deadline_s: float | None = None,
        entries: tuple[float, ...] = (),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.id = sid
        self.spec = spec
        self.worker = worker
        self.deadline_s = deadline_s
        self.entries = entries
        self._session = SessionTracker(
            spec.visibility, spec.config.env_limits, entries, spec.crossings
        )
        self._crossings: tuple[CrossingBelief, ...] = ()  # as the last observation left them
        self._lock = threading.Lock()
        self._clock = clock
        self.last_used = clock()

    def advance(self, obs: Observation) -> PlanJob:
        """Update the tracker with `obs`; 409 (nothing changes) unless `t` increases."""
        with self._lock:
            try:
                job = PlanJob(obs, self._session.observe(obs))
            except ConfigError as exc:
                raise Conflict(exc.field, exc.reason) from None
            self._crossings = job.belief.crossings
            self.last_used = self._clock()
        return job

    def describe(self) -> dict[str, Any]:
        """Its spec and deadline, as the session documents show them."""
        ms = None if self.deadline_s is None else self.deadline_s * 1e3
        return {**self.spec.describe(), "deadline_ms": ms, "entries": list(self.entries)}

    def info(self, ttl: float) -> dict[str, Any]:
        with self._lock:
            tracker = self._session.tracker
            hidden = None
            if tracker is not None:
                raw = tracker.to_dict()
                hidden = {
                    "lower": _finite(raw["lower"]),
                    "intervals": [[_finite(a), _finite(b)] for a, b in raw["intervals"]],
                    "tracked": raw["tracked"],
                    "crossings": [c.to_dict() for c in self._crossings],
                    "t": raw["t"],
                }
            return {
                "id": self.id,
                **self.describe(),
                "t": self._session.last_t,
                "hidden": hidden,
                "expires_in": max(0.0, ttl - (self._clock() - self.last_used)),
            }


def _finite(x: Any) -> Any:
    return x if x is None or math.isfinite(x) else None


class SessionStore:
    """Sessions by id, each expiring `ttl` seconds after its last use; at most `capacity`.

    `on_close(session)` is called for every session that is deleted or expires. `clock()` is
    the time [s] lifetimes are measured in: the monotonic clock, or a test's own.
    """

    def __init__(
        self,
        capacity: int,
        ttl: float,
        on_close: Callable[[ServiceSession], None] = lambda s: None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.capacity = capacity
        self.ttl = ttl
        self._on_close = on_close
        self._clock = clock
        self._sessions: dict[str, ServiceSession] = {}
        self._lock = threading.Lock()
        self._last_purge = clock()

    def __len__(self) -> int:
        return len(self._sessions)

    def create(
        self,
        spec: PlannerSpec,
        worker: Callable[[], int],
        sid: str | None = None,
        deadline_s: float | None = None,
        entries: tuple[float, ...] = (),
    ) -> ServiceSession:
        """A new session (id `sid`, else a fresh one) on the worker `worker()` picks, planning
        within `deadline_s` (None: no deadline), with the lane's `entries`."""
        with self._lock:
            expired = self._purge()
            if sid is not None and sid in self._sessions:
                raise Conflict("id", f"session {sid!r} exists already")
            if len(self._sessions) >= self.capacity:
                raise Unavailable(
                    "sessions",
                    f"the maximum of {self.capacity} sessions is "
                    "reached; delete one or wait for one to expire",
                )
            sid = sid or secrets.token_hex(8)
            session = self._sessions[sid] = ServiceSession(
                sid, spec, worker(), deadline_s, entries, self._clock
            )
        for s in expired:
            self._on_close(s)
        return session

    def real_time(self) -> list[ServiceSession]:
        """The sessions that plan against a deadline (not lock-step)."""
        with self._lock:
            return [s for s in self._sessions.values() if s.deadline_s is not None]

    def get(self, sid: str) -> ServiceSession:
        with self._lock:
            # expired sessions (this one included) go at most once a second, so that their
            # planners are freed even when no session is created
            now = self._clock()
            expired = self._purge() if now - self._last_purge > min(1.0, self.ttl) else []
            session = self._sessions.get(sid)
            if session is not None and now - session.last_used > self.ttl:
                expired.append(self._sessions.pop(sid))
                session = None
        for s in expired:
            self._on_close(s)
        if session is None:
            raise NotFound("id", f"no session {sid!r}")
        return session

    def delete(self, sid: str) -> None:
        session = self.get(sid)
        with self._lock:
            removed = self._sessions.pop(sid, None) is session
        if removed:
            self._on_close(session)

    def _purge(self) -> list[ServiceSession]:
        """Remove the expired sessions (lock held); the caller reports them closed."""
        now = self._last_purge = self._clock()
        gone = [k for k, s in self._sessions.items() if now - s.last_used > self.ttl]
        return [self._sessions.pop(k) for k in gone]
