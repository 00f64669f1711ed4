"""What the clients and the simulator's service transports put on the wire, crossings
included, without a service."""

from __future__ import annotations

import json
from typing import Any

import pytest

from clients.client.rest import RestClient
from clients.client.transport import ServiceTransport
from clients.client.wire import SERVICE_DEADLINE, plan_body, session_body
from clients.client.zenoh_client import ZenohClient
from clients.testing import free_port

CROSSING = {
    "id": "left",
    "zone": [100.0, 103.5],
    "width": 7.0,
    "v_max": 14.0,
    "visibility": {"kind": "table", "points": [[0.0, 5.0], [97.0, 60.0]]},
}
OBS = {"t": 0.0, "ego": {"p": 0.0, "v": 12.0}, "crossings": [{"id": "left", "vehicles": []}]}


def test_bodies_carry_crossings_only_when_there_are_some():
    plain = session_body("contingency", None, None, False, None, ())
    assert "crossings" not in plain  # the request of a client without crossings is unchanged
    with_one = session_body("contingency", None, None, False, None, (), (CROSSING,))
    assert with_one["crossings"] == [CROSSING]
    assert with_one == {**plain, "crossings": [CROSSING]}
    stateless = plan_body(OBS, "contingency", None, None, None, True, SERVICE_DEADLINE, [CROSSING])
    assert stateless["crossings"] == [CROSSING] and stateless["observation"] is OBS
    assert "crossings" not in plan_body(OBS, "contingency", None, None, None, True, None)


class FakeClient:
    """A client that answers `create_session` with an id and records what it was asked."""

    def __init__(self) -> None:
        self.created: list[dict[str, Any]] = []
        self.closed = False

    def create_session(self, **kwargs: Any) -> dict[str, Any]:
        self.created.append(kwargs)
        return {"id": f"s{len(self.created)}"}

    def session_plan(self, sid: str, obs: dict[str, Any]) -> dict[str, Any]:
        return {"sid": sid, "t0": obs["t"]}

    def delete_session(self, sid: str) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def test_the_service_transport_opens_sessions_with_their_crossings():
    client = FakeClient()
    transport = ServiceTransport(client)
    session = transport.open_session(
        "contingency", {}, {"kind": "range", "r": 150}, True, (), (CROSSING,)
    )
    assert client.created[-1]["crossings"] == [CROSSING]
    assert client.created[-1]["deadline_ms"] is None  # lock-step by default
    assert session.plan(OBS) == {"sid": "s1", "t0": 0.0}
    transport.open_session("contingency", {}, {"kind": "range", "r": 150}, True)
    assert client.created[-1]["crossings"] == []
    transport.close()
    assert client.closed


@pytest.mark.parametrize("kind", ["rest", "zenoh"])
def test_the_clients_send_crossings_to_session_and_plan(monkeypatch, kind):
    """The REST and Zenoh clients' session and plan requests carry the crossings given (what
    would go out is caught before the transport; no service is there)."""
    sent: list[Any] = []

    def caught(*args: Any, **kwargs: Any) -> dict[str, Any]:
        body = [*args, *kwargs.values()][-1]  # the body (REST) or the payload (Zenoh)
        sent.append(body if isinstance(body, dict) else json.loads(body))
        return {"id": "x"}

    if kind == "rest":
        client: Any = RestClient(f"http://127.0.0.1:{free_port()}", timeout=1.0)
        monkeypatch.setattr(client, "_call", caught)
    else:
        client = ZenohClient(f"tcp/127.0.0.1:{free_port()}", timeout=1.0)
        monkeypatch.setattr(client, "request", caught)
        monkeypatch.setattr(client, "plan_raw", caught)
    try:
        client.create_session(crossings=[CROSSING], deadline_ms=None)
        client.plan(OBS, crossings=[CROSSING], deadline_ms=None)
    finally:
        client.close()
    assert sent[0]["crossings"] == [CROSSING] and sent[0]["deadline_ms"] is None
    assert sent[1]["crossings"] == [CROSSING] and sent[1]["observation"] == OBS
