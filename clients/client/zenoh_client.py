"""A synchronous Zenoh client of `hopeplan serve` and its simulator transport.

    with ZenohClient("tcp/127.0.0.1:7447") as client:
        plan = client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 14.0}})

Peer mode, multicast scouting off, connecting explicitly to the service's endpoint. Error
replies raise `clients.client.errors.ServiceError` with the same `status`/`field` as over REST.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
import uuid
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import orjson
import zenoh

from clients.client.errors import ServiceError
from clients.client.wire import SERVICE_DEADLINE, Doc, encode, plan_body, session_body

__all__ = ["PlanStream", "Subscription", "ZenohClient", "open_peer", "wait_alive"]

log = logging.getLogger("hopeplan.zenoh_client")

# Runs at interpreter exit before non-daemon threads are joined (see ZenohClient); private,
# but stable since Python 3.9 and what concurrent.futures registers its own cleanup with.
_register_early_exit: Callable[[Callable[[], None]], None] = threading._register_atexit  # type: ignore[attr-defined]

JSON = zenoh.Encoding.APPLICATION_JSON
_KEY_SYNTAX = set("/*$?#")  # what would make a session id address other keys than its own


def open_peer(connect: str) -> zenoh.Session:
    """A peer that connects to `connect` only (no listening, no multicast scouting)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(conf)


def wait_alive(connect: str, prefix: str = "hopeplan", timeout: float = 10.0) -> bool:
    """True once the service's liveliness token `{prefix}/v1/alive` is seen."""
    end = time.monotonic() + timeout
    with open_peer(connect) as session:
        while time.monotonic() < end:
            replies = session.liveliness().get(f"{prefix}/v1/alive", timeout=1.0)
            if any(r.ok is not None for r in replies):
                return True
            time.sleep(0.05)
    return False


class Subscription:
    """A subscriber handing each sample to `callback` (on Zenoh's own thread). `undeclare`
    stops it; its client's `close` does too."""

    def __init__(
        self, session: zenoh.Session, key: str, callback: Callable[[zenoh.Sample], None]
    ) -> None:
        self.key_expr = key

        def guarded(sample: zenoh.Sample) -> None:
            try:
                callback(sample)
            except Exception:
                log.exception("a subscription callback failed on %s", key)

        self._sub = session.declare_subscriber(key, guarded)
        self._open = True

    def undeclare(self) -> None:
        if self._open:
            self._open = False
            with contextlib.suppress(zenoh.ZError):  # the session is closed already
                self._sub.undeclare()


class PlanStream:
    """The streaming path of one session, one observation at a time: `step(OBS)` publishes it
    and returns its PLAN (the one whose `t0` is the observation's `t`), or raises the
    ServiceError the service published for it. Plans and errors of earlier observations (a
    step that timed out) are skipped. Use it as a context manager, or `close` it."""

    def __init__(self, client: ZenohClient, session_id: str) -> None:
        self.client = client
        self.session_id = session_id
        self._inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
        key = client._session_key(session_id, "")
        self._subs = [
            client._subscribe(f"{key}/{kind}", self._arrival(kind)) for kind in ("plan", "error")
        ]

    def _arrival(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def arrived(sample: zenoh.Sample) -> None:
            self._inbox.put((kind, sample.payload.to_bytes()))

        return arrived

    def __enter__(self) -> PlanStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def step(self, observation: Doc, timeout: float | None = None) -> Doc:
        t = observation.get("t") if isinstance(observation, dict) else None
        self.client.publish_observation(self.session_id, observation)
        wait = self.client.timeout if timeout is None else timeout
        end = time.monotonic() + wait
        while True:
            left = end - time.monotonic()
            try:
                kind, body = self._inbox.get(timeout=max(left, 0.0))
            except queue.Empty:
                raise ServiceError(
                    504, f"session {self.session_id}: no plan for t = {t} within {wait} s", "zenoh"
                ) from None
            doc = orjson.loads(body)
            if kind == "plan" and doc.get("t0") == t:
                return doc
            if kind == "error" and doc.get("t", t) == t:
                raise ServiceError.from_body(int(doc.get("status", 500)), doc)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


class ZenohClient:
    """`hopeplan serve`'s Zenoh API (docs/CONTRACTS.md) over one Zenoh session.

    Close it (or use it as a context manager); one left open is closed when the process exits,
    subscriptions included, so that it never keeps the process alive."""

    def __init__(self, connect: str, prefix: str = "hopeplan", timeout: float = 10.0) -> None:
        self.connect = connect
        self.prefix = prefix
        self.timeout = timeout
        self.zenoh = open_peer(connect)
        self._subs: list[Subscription] = []
        self._closed = False
        self._plan_querier = self.zenoh.declare_querier(
            f"{prefix}/v1/plan", timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
        )
        # A callback subscriber runs a non-daemon thread until it is undeclared, and Python
        # joins those before `atexit` handlers run: a client left open would hang the
        # process's exit. `threading._register_atexit` (what concurrent.futures uses) runs
        # before that join.
        ref = weakref.ref(self)

        def close_at_exit() -> None:
            client = ref()
            if client is not None:
                client.close()

        _register_early_exit(close_at_exit)

    def __enter__(self) -> ZenohClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sub in self._subs:
            sub.undeclare()
        self.zenoh.close()

    def _subscribe(self, key: str, callback: Callable[[zenoh.Sample], None]) -> Subscription:
        sub = Subscription(self.zenoh, key, callback)
        self._subs.append(sub)
        return sub

    def alive(self, timeout: float = 1.0) -> bool:
        replies = self.zenoh.liveliness().get(f"{self.prefix}/v1/alive", timeout=timeout)
        return any(r.ok is not None for r in replies)

    def request(self, selector: str, payload: bytes | None = None) -> Doc:
        """One query → the first reply's document; an error reply raises ServiceError (status 0
        when the query could not be sent)."""
        return _first(
            lambda: self.zenoh.get(
                selector,
                payload=payload,
                encoding=JSON if payload is not None else None,
                timeout=self.timeout,
                consolidation=zenoh.ConsolidationMode.NONE,
            ),
            selector,
            self.timeout,
        )

    def plan(
        self,
        observation: Doc,
        *,
        planner: str = "contingency",
        config: Doc | None = None,
        visibility: Doc | None = None,
        hidden_lower: float | None = None,
        smoothing: bool = True,
        deadline_ms: float | str | None = SERVICE_DEADLINE,
        crossings: Sequence[Doc] = (),
    ) -> Doc:
        """A stateless plan → PLAN (`deadline_ms`: None for none, else the service's;
        `crossings`: the crossings of the ego's path, which the observation's refer to)."""
        body = plan_body(
            observation,
            planner,
            config,
            visibility,
            hidden_lower,
            smoothing,
            deadline_ms,
            crossings,
        )
        return self.plan_raw(encode(body))

    def plan_raw(self, payload: bytes) -> Doc:
        return _first(
            lambda: self._plan_querier.get(payload=payload, encoding=JSON),
            f"{self.prefix}/v1/plan",
            self.timeout,
        )

    def create_session(
        self,
        session_id: str | None = None,
        *,
        planner: str = "contingency",
        config: Doc | None = None,
        visibility: Doc | None = None,
        smoothing: bool = True,
        deadline_ms: float | str | None = SERVICE_DEADLINE,
        entries: Sequence[float] = (),
        crossings: Sequence[Doc] = (),
    ) -> Doc:
        """Opens a session under `session_id` (a fresh one if None) → `{"id", "config", ...}`;
        `deadline_ms` None: its plans have no deadline (lock-step), a number: that one, else
        the service's; `entries`: positions where participants may enter the lane;
        `crossings`: the crossings of the ego's path (the session keeps a hidden set for
        each)."""
        body = session_body(planner, config, visibility, smoothing, deadline_ms, entries, crossings)
        return self.request(self._session_key(session_id or uuid.uuid4().hex), encode(body))

    def session_plan(self, session_id: str, observation: Doc) -> Doc:
        """One OBS → one PLAN (the queryable on the session's plan key)."""
        return self.request(self._session_key(session_id, "/plan"), encode(observation))

    def session(self, session_id: str) -> Doc:
        return self.request(self._session_key(session_id))

    def delete_session(self, session_id: str) -> None:
        self.request(self._session_key(session_id, "?op=delete"))

    def _session_key(self, session_id: str, suffix: str = "") -> str:
        """The key (selector) of a session's resource; raises ValueError for an id that would
        address other keys (one with '/', a wildcard, '$', '?' or '#', or none at all). The
        service decides which of the others it accepts."""
        if not isinstance(session_id, str) or not session_id or _KEY_SYNTAX & set(session_id):
            raise ValueError(f"session_id: {session_id!r} is not a single key chunk")
        return f"{self.prefix}/v1/sessions/{session_id}{suffix}"

    def publish_observation(self, session_id: str, observation: Doc) -> None:
        """Publish OBS; the PLAN follows on the session's plan key (see `subscribe_plans`)."""
        self.zenoh.put(
            self._session_key(session_id, "/observation"), encode(observation), encoding=JSON
        )

    def subscribe_plans(self, session_id: str, callback: Callable[[Doc], None]) -> Subscription:
        """Calls `callback(PLAN)` for each plan published for `session_id` ('*' for all);
        undeclare the returned subscription when done (closing the client does too)."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(orjson.loads(sample.payload.to_bytes()))

        key = (
            f"{self.prefix}/v1/sessions/*/plan"
            if session_id == "*"
            else self._session_key(session_id, "/plan")
        )
        return self._subscribe(key, on_sample)

    def stream(self, session_id: str) -> PlanStream:
        """The session's streaming path with a blocking `step(OBS) -> PLAN` (`PlanStream`)."""
        return PlanStream(self, session_id)


def _first(query: Callable[[], Any], selector: str, timeout: float) -> Doc:
    """The first reply of `query()` as a document; an error reply raises ServiceError, and so
    does a query that cannot be sent (status 0: e.g. the session is closed)."""
    try:
        replies = query()
    except zenoh.ZError as exc:
        raise ServiceError(0, f"{selector}: {exc}", "zenoh") from exc
    for reply in replies:
        if reply.ok is not None:
            return orjson.loads(reply.ok.payload.to_bytes())
        body = reply.err.payload.to_bytes()
        try:
            doc = json.loads(body)
        except ValueError:
            raise ServiceError(500, body.decode(errors="replace")) from None
        raise ServiceError.from_body(
            int(doc.get("status", 500)) if isinstance(doc, dict) else 500, doc
        )
    raise ServiceError(504, f"{selector}: no reply within {timeout} s", "zenoh")
