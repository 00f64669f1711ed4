"""The planning service behind both transports: sessions, planning workers, deadlines.

REST (`service.app`) and Zenoh (`service.zenoh_node`) both call this with validated request
models and get PLAN documents as JSON bytes (futures that resolve by the deadline).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from planner import Belief, Observation
from service.convert import PlannerSpec, observation, planner_spec
from service.errors import InvalidInput, ServiceError, Unavailable
from service.fallback import braking_plan
from service.schemas import ObservationIn, PlanRequest, SessionCreate
from service.sessions import ServiceSession, SessionStore
from service.settings import Settings
from service.workers import PlanPool, encode

_WARM_UP_OBS = {
    "t": 0.0,
    "ego": {"p": 0.0, "v": 14.0, "a": 0.0},
    "vehicles": [{"id": "warm-up", "p": 40.0, "v": 5.0}],
    "fov_end": 50.0,
}


class PlanningService:
    """`clock()` measures the sessions' lifetimes (the monotonic clock unless a test's own)."""

    def __init__(self, settings: Settings, clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.deadline_s = settings.deadline_ms / 1e3
        self.pool = PlanPool(settings.workers, settings.worker_niceness)
        self._spec = _SpecCache()
        # Admission counts the sessions held, then adds one: one create at a time, or two at
        # once (REST and Zenoh, or two REST requests) could both pass a limit that fits one.
        self._admission = threading.Lock()
        self.sessions = SessionStore(
            settings.max_sessions,
            settings.session_ttl_s,
            lambda s: self.pool.close_session(s.id, s.worker),
            clock,
        )

    def start(self) -> None:
        # The spec of a session or plan that sets nothing: the first measure of a plan's cost
        # (what admission counts until real plans are measured) is of what most will ask.
        spec = self._spec(SessionCreate())
        self.pool.start(warm_up=(spec, observation(ObservationIn.model_validate(_WARM_UP_OBS))))

    def close(self) -> None:
        self.pool.close()

    # Requests -------------------------------------------------------------------------------

    def plan(self, req: PlanRequest) -> Future[bytes]:
        """A stateless plan (validated: raises InvalidInput naming the field)."""
        spec = self._spec(req)
        obs = observation(req.observation, "observation.")
        spec.check_crossings(obs, "observation.")
        fov = spec.fov_end(obs, "observation.")
        if req.hidden_lower is not None and req.hidden_lower < obs.ego.p:
            raise InvalidInput(
                "hidden_lower",
                f"must not lie behind the ego front ({req.hidden_lower} < "
                f"observation.ego.p = {obs.ego.p})",
            )
        lower = fov if req.hidden_lower is None else req.hidden_lower
        return self._submit(spec, obs, req.hidden_lower, lower, self._deadline(req))

    def create_session(self, req: SessionCreate, sid: str | None = None) -> Future[dict[str, Any]]:
        """A session; the future resolves once its planner is built on its worker (or raises
        InvalidInput if the planner refuses the configuration, and the session is gone)."""
        spec, deadline = self._spec(req), self._deadline(req)
        with self._admission:
            if deadline is not None:
                self._admit(spec)
            session = self.sessions.create(spec, self.pool.pin, sid, deadline, tuple(req.entries))
        out: Future[dict[str, Any]] = Future()

        def built(f: Future[None]) -> None:
            exc = f.exception()
            if exc is None:
                out.set_result({"id": session.id, **session.describe()})
                return
            with contextlib.suppress(ServiceError):
                self.sessions.delete(session.id)
            out.set_exception(exc)

        self.pool.open_session(
            session.id, session.spec, session.worker, self.settings.session_setup_s
        ).add_done_callback(built)
        return out

    def session_plan(self, sid: str, obs_in: ObservationIn) -> Future[bytes]:
        """One observation of a session: 404 unknown, 422 invalid, 409 not newer."""
        session = self.sessions.get(sid)
        obs = observation(obs_in)
        session.spec.fov_end(obs)  # 422 before the tracker moves, if the view's end is missing
        session.spec.check_crossings(obs)  # and if it names a crossing the session lacks
        job = session.advance(obs)
        return self._submit(
            session.spec,
            job.obs,
            job.belief,
            job.belief,
            session.deadline_s,
            (session.id, session.worker),
        )

    def _admit(self, spec: PlannerSpec) -> None:
        """Admission control: a real-time session is refused (503, Retry-After) if its plans
        and those of the real-time sessions held, one per cycle at the measured cost, would
        take more than `admit_utilisation` of the workers' time. Lock-step sessions wait for
        their plans and are not counted (nor refused)."""
        limit = self.settings.admit_utilisation
        cost = self.pool.costs.expected
        new = cost(spec.key) / spec.config.t_p
        if limit <= 0.0 or new <= 0.0:
            return
        held, load = self._real_time_load()
        capacity = limit * max(self.pool.n_workers, 1)
        if load + new > capacity:
            raise Unavailable(
                "session",
                f"at capacity: the {len(held)} real-time sessions held take {load:.2f} of the "
                f"{capacity:.2f} workers' time the service admits (a plan of this "
                f"configuration takes ~{cost(spec.key) * 1e3:.0f} ms here); try again later, "
                "or plan lock-step (deadline_ms null)",
                retry_after=ADMIT_RETRY_S,
            )

    def _real_time_load(self) -> tuple[list[ServiceSession], float]:
        """The real-time sessions held, and the workers' time their plans take (one per
        cycle at the measured cost; 1.0 is one worker's whole time)."""
        cost = self.pool.costs.expected
        held = self.sessions.real_time()
        return held, sum(cost(s.spec.key) / s.spec.config.t_p for s in held)

    def status(self) -> dict[str, Any]:
        """The service's load: sessions held, the share of the workers' time its real-time
        sessions take (what admission counts) and the planning pool's `status`."""
        held, load = self._real_time_load()
        return {
            "sessions": len(self.sessions),
            "real_time_sessions": len(held),
            "admitted_load": round(load / max(self.pool.n_workers, 1), 3),
            "admit_utilisation": self.settings.admit_utilisation,
            **self.pool.status(),
        }

    def session_info(self, sid: str) -> dict[str, Any]:
        return self.sessions.get(sid).info(self.sessions.ttl)

    def delete_session(self, sid: str) -> None:
        self.sessions.delete(sid)

    def _deadline(self, req: PlanRequest | SessionCreate) -> float | None:
        """A request's deadline [s]: its own (`null`: none), else the service's."""
        if "deadline_ms" not in req.model_fields_set:
            return self.deadline_s
        return None if req.deadline_ms is None else req.deadline_ms / 1e3

    def _submit(
        self,
        spec: PlannerSpec,
        obs: Observation,
        hidden: float | Belief | None,
        fallback_hidden: float | Belief,
        deadline_s: float | None,
        session: tuple[str, int] | None = None,
    ) -> Future[bytes]:
        start = time.perf_counter()

        def fallback(reason: str) -> bytes:
            elapsed = (time.perf_counter() - start) * 1e3
            return encode(
                braking_plan(
                    spec.config,
                    obs,
                    fallback_hidden,
                    f"{reason}; "
                    + ("the fallback safe now" if spec.crossings else "braking at a_min"),
                    elapsed,
                    spec.visibility,
                    spec.crossings,
                )
            )

        return self.pool.plan(spec, obs, hidden, deadline_s, fallback, session)


ADMIT_RETRY_S = 5.0  # [s] the Retry-After of a session refused at capacity

_SPEC_FIELDS = {"planner", "config", "visibility", "smoothing", "crossings"}
SPEC_CACHE = 256


class _SpecCache:
    """Validated planner parts by the request's JSON (stateless clients repeat them)."""

    def __init__(self, size: int = SPEC_CACHE) -> None:
        self._size = size
        self._specs: OrderedDict[bytes, PlannerSpec] = OrderedDict()
        self._lock = threading.Lock()

    def __call__(self, req: PlanRequest | SessionCreate) -> PlannerSpec:
        key = req.__pydantic_serializer__.to_json(req, include=_SPEC_FIELDS, exclude_unset=True)
        with self._lock:
            spec = self._specs.get(key)
            if spec is not None:
                self._specs.move_to_end(key)
                return spec
        spec = planner_spec(
            req.planner,
            req.config.model_dump(exclude_unset=True),
            req.visibility.model_dump(),
            req.smoothing,
            [c.model_dump() for c in req.crossings],
        )
        with self._lock:
            self._specs[key] = spec
            while len(self._specs) > self._size:
                self._specs.popitem(last=False)
        return spec
