"""The simulator's transports to a running service: sessions over REST or Zenoh
(`clients.sim.transport.Transport`), lock-step unless given a deadline."""

from __future__ import annotations

import contextlib
from typing import Any

from clients.client.errors import ServiceError
from clients.client.rest import RestClient
from clients.client.wire import Doc
from clients.client.zenoh_client import ZenohClient


class ServiceSession:
    """A simulator session (clients.sim.transport.Session) on a running service, through its REST
    or its Zenoh client (anything with `session_plan` and `delete_session`)."""

    def __init__(self, client: Any, session_id: str) -> None:
        self.client = client
        self.id = session_id

    def plan(self, obs: Doc) -> Doc:
        return self.client.session_plan(self.id, obs)

    def close(self) -> None:
        with contextlib.suppress(ServiceError):  # gone already, or the service is
            self.client.delete_session(self.id)


class ServiceTransport:
    """The simulator's transport (clients.sim.transport.Transport) to a running service, through a
    client with `create_session`, `session_plan`, `delete_session` and `close`.

    The simulator waits for every plan, so its sessions have no deadline by default
    (`deadline_ms` None: lock-step); give one to drive the service in real time."""

    def __init__(self, client: Any, deadline_ms: float | str | None = None) -> None:
        self.client = client
        self.deadline_ms = deadline_ms

    def open_session(
        self,
        planner: str,
        config: Doc,
        visibility: Doc,
        smoothing: bool,
        entries: tuple[float, ...] = (),
        crossings: tuple[Doc, ...] = (),
    ) -> ServiceSession:
        doc = self.client.create_session(
            planner=planner,
            config=config,
            visibility=visibility,
            smoothing=smoothing,
            deadline_ms=self.deadline_ms,
            entries=list(entries),
            crossings=list(crossings),
        )
        return ServiceSession(self.client, doc["id"])

    def close(self) -> None:
        self.client.close()


class RestTransport(ServiceTransport):
    """The simulator's transport over REST (lock-step unless `deadline_ms` is given)."""

    def __init__(
        self, url: str, timeout: float = 10.0, deadline_ms: float | str | None = None
    ) -> None:
        super().__init__(RestClient(url, timeout), deadline_ms)


class ZenohTransport(ServiceTransport):
    """The simulator's transport over Zenoh queries (lock-step unless `deadline_ms` is
    given)."""

    def __init__(
        self,
        connect_endpoint: str,
        prefix: str = "hopeplan",
        timeout: float = 10.0,
        deadline_ms: float | str | None = None,
    ) -> None:
        super().__init__(ZenohClient(connect_endpoint, prefix, timeout), deadline_ms)
