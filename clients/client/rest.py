"""A synchronous REST client of `hopeplan serve` (docs/CONTRACTS.md).

    with RestClient("http://127.0.0.1:8000") as client:
        plan = client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 40.0})

Errors of the service raise `ServiceError` (its `status` is the HTTP code, `field` names the
offending field).
"""

from __future__ import annotations

import ssl
from collections.abc import Sequence
from typing import Any

import orjson

from clients.client.errors import ServiceError
from clients.client.http import HttpConnection, quote
from clients.client.wire import SERVICE_DEADLINE, Doc, encode, plan_body, session_body


class RestClient:
    """`hopeplan serve`'s REST API (CONTRACTS.md), one keep-alive connection.

    A refused request raises `ServiceError` with the HTTP status; no answer at all (connection
    refused or reset, timeout, a certificate that does not verify) raises it with status 0 and
    field `url`. An https URL's certificate and host name are verified against the system's
    certificates, or as `ssl_context` says (e.g. `ssl.create_default_context(cafile=...)` for
    a private authority; a context that verifies nothing is taken as given).
    """

    def __init__(
        self, url: str, timeout: float = 10.0, ssl_context: ssl.SSLContext | None = None
    ) -> None:
        self.url = url.rstrip("/")
        self._http = HttpConnection(self.url, timeout, ssl_context)

    def __enter__(self) -> RestClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _call(self, method: str, path: str, body: Any = None) -> Any:
        content = None if body is None else encode(body)
        status, data = self._http.request(method, path, content)
        if status >= 400:
            try:
                payload: Any = orjson.loads(data)
            except ValueError:
                payload = data.decode(errors="replace")
            raise ServiceError.from_body(status, payload)
        if status == 204 or not data:
            return None
        try:
            return orjson.loads(data)
        except ValueError:
            raise ServiceError(
                status, f"{path}: the answer is not JSON: {data[:80]!r}", "body"
            ) from None

    def healthz(self) -> Doc:
        return self._call("GET", "/healthz")

    def defaults(self) -> Doc:
        return self._call("GET", "/v1/defaults")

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
        return self._call("POST", "/v1/plan", body)

    def create_session(
        self,
        *,
        planner: str = "contingency",
        config: Doc | None = None,
        visibility: Doc | None = None,
        smoothing: bool = True,
        deadline_ms: float | str | None = SERVICE_DEADLINE,
        entries: Sequence[float] = (),
        crossings: Sequence[Doc] = (),
    ) -> Doc:
        """Opens a session → `{"id", "config", ...}`; `deadline_ms` None: its plans have no
        deadline (lock-step), a number: that one, else the service's; `entries`: positions
        where participants may enter the lane; `crossings`: the crossings of the ego's path
        (the session keeps a hidden set for each)."""
        body = session_body(planner, config, visibility, smoothing, deadline_ms, entries, crossings)
        return self._call("POST", "/v1/sessions", body)

    def session_plan(self, session_id: str, observation: Doc) -> Doc:
        return self._call("POST", f"/v1/sessions/{quote(session_id)}/plan", observation)

    def session(self, session_id: str) -> Doc:
        return self._call("GET", f"/v1/sessions/{quote(session_id)}")

    def delete_session(self, session_id: str) -> None:
        self._call("DELETE", f"/v1/sessions/{quote(session_id)}")
