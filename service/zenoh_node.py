"""The Zenoh node of the planning service (eclipse-zenoh 1.x, peer mode), same JSON documents
as REST.

Key expressions under the prefix `P` (default `hopeplan`):

- queryable `P/v1/plan`: stateless plan request → PLAN, or an error reply;
- queryable `P/v1/sessions/{id}`: a session-create payload → `{"id", "config", ...}` (the
  client picks the id); without payload → the session's state; selector `?op=delete` → deletes;
- subscriber `P/v1/sessions/{id}/observation` (OBS) → PLAN published on `P/v1/sessions/{id}/plan`
  (an invalid OBS is answered with an error document on `P/v1/sessions/{id}/error`, with the
  observation's `t` when it has one);
- queryable `P/v1/sessions/{id}/plan`: one OBS → one PLAN;
- liveliness token `P/v1/alive` while the node serves.

Error replies and documents are the REST error documents (`status` is the HTTP code).
Each queryable and the subscriber is drained by its own thread; plans run in the service's
workers and are answered, once done, from a reply thread.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import queue
import re
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from typing import Any

import zenoh
from pydantic import TypeAdapter, ValidationError

from service.core import PlanningService
from service.errors import InvalidInput, PayloadTooLarge, ServiceError, from_validation
from service.schemas import SESSION_ID_PATTERN, ObservationIn, PlanRequest, SessionCreate
from service.settings import Settings

log = logging.getLogger("hopeplan.zenoh")

JSON = zenoh.Encoding.APPLICATION_JSON
_PLAN_REQUEST = TypeAdapter(PlanRequest)
_SESSION_CREATE = TypeAdapter(SessionCreate)
_OBSERVATION = TypeAdapter(ObservationIn)
_ID = re.compile(SESSION_ID_PATTERN)


def zenoh_config(
    listen: Iterable[str] = (), connect: Iterable[str] = (), multicast: bool = False
) -> zenoh.Config:
    """A peer-mode configuration; multicast scouting off unless asked for."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    listen, connect = list(listen), list(connect)
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
        conf.insert_json5(
            "connect/retry",
            json.dumps({"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}),
        )
    return conf


def _error_body(exc: ServiceError, t: float | None = None) -> bytes:
    """The error document; on a session's error key with the observation's `t` (when it has a
    number there), so that a client can tell which observation it answers."""
    doc = exc.to_dict()
    if t is not None:
        doc["t"] = t
    return json.dumps(doc).encode()


def _time_of(payload: bytes) -> float | None:
    try:
        t = json.loads(payload).get("t")
    except (ValueError, AttributeError):
        return None
    ok = isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t)
    return float(t) if ok else None


class ZenohNode:
    def __init__(self, service: PlanningService, settings: Settings) -> None:
        self.service = service
        self.settings = settings
        self.prefix = settings.zenoh_prefix
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._token: zenoh.LivelinessToken | None = None
        # Replies and publications of finished plans leave from a thread of their own: the
        # futures resolve in the service's event loop, which a congested Zenoh peer must not
        # hold up. A reply takes its query's congestion control: with the default (drop) it
        # never waits, but a querier that asked to block and stops reading blocks it (5 s a
        # reply, measured; the GIL is free meanwhile). A plain queue: handing over costs a C
        # call (about 20 µs a reply, measured).
        self._outbox: queue.SimpleQueue[tuple[Callable[..., None], tuple[Any, ...]] | None] = (
            queue.SimpleQueue()
        )
        self._replier: threading.Thread | None = None
        self._closing = False
        self._closing_lock = threading.Lock()

    # Life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        s = self.settings
        connect = [e for e in s.zenoh_connect.split(",") if e]
        self._session = zenoh.open(zenoh_config([s.zenoh_listen], connect, s.zenoh_multicast))
        self._replier = threading.Thread(
            target=self._send_replies, daemon=True, name="hopeplan-zenoh-reply"
        )
        self._replier.start()
        p = self.prefix
        for key, handle, kind in (
            (f"{p}/v1/plan", self._on_plan, "queryable"),
            (f"{p}/v1/sessions/*", self._on_session, "queryable"),
            (f"{p}/v1/sessions/*/plan", self._on_session_plan, "queryable"),
            (f"{p}/v1/sessions/*/observation", self._on_observation, "subscriber"),
        ):
            entity: Any = (
                self._session.declare_queryable(key)
                if kind == "queryable"
                else self._session.declare_subscriber(key)
            )
            self._declared.append(entity)
            thread = threading.Thread(
                target=self._drain,
                args=(entity.handler, handle),
                name=f"hopeplan-zenoh-{key}",
                daemon=True,
            )
            thread.start()
            self._threads.append(thread)
        self._token = self._session.liveliness().declare_token(f"{p}/v1/alive")

    def close(self) -> None:
        """Withdraw the token, undeclare everything, join the handler threads, close."""
        if self._session is None:
            return
        if self._token is not None:
            self._token.undeclare()
        for entity in self._declared:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        for thread in self._threads:
            thread.join(5.0)
        with self._closing_lock:  # nothing is queued after the end mark
            self._closing = True
            self._outbox.put(None)
        if self._replier is not None:
            self._replier.join(5.0)  # a reply stuck on a congested peer does not hold us
        self._session.close()
        for thread in self._threads:
            thread.join(1.0)
        self._declared.clear()
        self._session = None

    def _drain(self, handler: Any, handle: Callable[[Any], None]) -> None:
        for item in handler:
            try:
                handle(item)
            except Exception:
                log.exception("zenoh handler failed")

    # Helpers --------------------------------------------------------------------------------

    def _session_id(self, key: str, suffix: str = "") -> str:
        head = f"{self.prefix}/v1/sessions/"
        sid = key[len(head) : len(key) - len(suffix)] if key.startswith(head) else ""
        if not _ID.match(sid):
            raise InvalidInput("id", f"must match {SESSION_ID_PATTERN}")
        return sid

    def _payload(self, payload: zenoh.ZBytes | None) -> bytes:
        data = b"" if payload is None else payload.to_bytes()
        if len(data) > self.settings.max_body_bytes:
            raise PayloadTooLarge("body", f"is larger than {self.settings.max_body_bytes} bytes")
        return data

    def _answer(self, query: zenoh.Query, work: Callable[[], Future[Any] | bytes]) -> None:
        """Reply to `query` with what `work` gives (now or when its future is done)."""
        key = str(query.key_expr)
        try:
            result = work()
        except ValidationError as exc:
            self._reply_err(query, from_validation(list(exc.errors())))
            return
        except ServiceError as exc:
            self._reply_err(query, exc)
            return
        if isinstance(result, bytes):
            self._reply(query, key, result)
            return
        result.add_done_callback(lambda f: self._later(self._reply_future, query, key, f))

    def _later(self, fn: Callable[..., None], *args: Any) -> None:
        """`fn(*args)` on the reply thread; once the node is closing, a query among `args` is
        dropped instead, so that its querier hears at once that no reply comes."""
        with self._closing_lock:
            if not self._closing:
                self._outbox.put((fn, args))
                return
        for arg in args:
            if isinstance(arg, zenoh.Query):
                arg.drop()

    def _send_replies(self) -> None:
        while (item := self._outbox.get()) is not None:
            fn, args = item
            try:
                fn(*args)
            except Exception:
                log.exception("zenoh reply failed")

    def _reply_future(self, query: zenoh.Query, key: str, future: Future[Any]) -> None:
        try:
            result = future.result()
            body = result if isinstance(result, bytes) else json.dumps(result).encode()
        except ServiceError as exc:
            self._reply_err(query, exc)
            return
        except Exception as exc:
            log.exception("plan failed")
            self._reply_err(query, ServiceError("plan", f"failed: {type(exc).__name__}"))
            return
        self._reply(query, key, body)

    def _reply(self, query: zenoh.Query, key: str, body: bytes) -> None:
        try:
            query.reply(key, body, encoding=JSON)
        except zenoh.ZError:
            log.warning("could not reply on %s", key)
        finally:
            query.drop()

    def _reply_err(self, query: zenoh.Query, exc: ServiceError) -> None:
        try:
            query.reply_err(_error_body(exc), encoding=JSON)
        except zenoh.ZError:
            log.warning("could not send an error reply")
        finally:
            query.drop()

    def _put(self, key: str, body: bytes) -> None:
        session = self._session
        if session is None:
            return
        try:
            session.put(key, body, encoding=JSON)
        except zenoh.ZError:
            log.warning("could not publish on %s", key)

    # Handlers -------------------------------------------------------------------------------

    def _on_plan(self, query: zenoh.Query) -> None:
        self._answer(
            query,
            lambda: self.service.plan(
                _PLAN_REQUEST.validate_json(self._payload(query.payload) or b"null")
            ),
        )

    def _on_session(self, query: zenoh.Query) -> None:
        def work() -> Future[Any] | bytes:
            sid = self._session_id(str(query.key_expr))
            data = self._payload(query.payload)
            if data:
                return self.service.create_session(_SESSION_CREATE.validate_json(data), sid)
            if query.parameters.get("op") == "delete":
                self.service.delete_session(sid)
                return json.dumps({"id": sid, "deleted": True}).encode()
            return json.dumps(self.service.session_info(sid)).encode()

        self._answer(query, work)

    def _on_session_plan(self, query: zenoh.Query) -> None:
        def work() -> Future[bytes]:
            sid = self._session_id(str(query.key_expr), "/plan")
            obs = _OBSERVATION.validate_json(self._payload(query.payload) or b"null")
            return self.service.session_plan(sid, obs)

        self._answer(query, work)

    def _on_observation(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        suffix = "/observation"
        head = key[: -len(suffix)]
        payload = b""
        try:
            sid = self._session_id(key, suffix)
            payload = self._payload(sample.payload)
            obs = _OBSERVATION.validate_json(payload or b"null")
            future = self.service.session_plan(sid, obs)
        except ValidationError as exc:
            self._put(
                f"{head}/error", _error_body(from_validation(list(exc.errors())), _time_of(payload))
            )
            return
        except ServiceError as exc:
            self._put(f"{head}/error", _error_body(exc, _time_of(payload)))
            return
        future.add_done_callback(lambda f: self._later(self._publish_plan, f"{head}/plan", f))

    def _publish_plan(self, key: str, future: Future[bytes]) -> None:
        try:
            body = future.result()
        except Exception:
            log.exception("plan failed")
            return
        self._put(key, body)
