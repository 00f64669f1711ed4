"""The Zenoh client's errors without a service: a query that cannot be sent, a session id
that would address other keys."""

from __future__ import annotations

import pytest

from clients.client.errors import ServiceError
from clients.client.zenoh_client import ZenohClient
from clients.testing import free_port


@pytest.mark.parametrize("call", ["plan", "request"])
def test_a_query_that_cannot_be_sent_raises_service_error_with_status_0(call):
    # Both query paths (the stateless plan's querier and plain gets) map Zenoh's own error.
    client = ZenohClient(f"tcp/127.0.0.1:{free_port()}", timeout=1.0)
    client.close()
    with pytest.raises(ServiceError) as err:
        if call == "plan":
            client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 1.0}})
        else:
            client.request("hopeplan/v1/sessions/abc")
    assert err.value.status == 0 and err.value.field == "zenoh"


@pytest.fixture(scope="module")
def lone_client():
    """A client with no service behind it: nothing it sends can be answered."""
    client = ZenohClient(f"tcp/127.0.0.1:{free_port()}", timeout=1.0)
    yield client
    client.close()


CALLS = [
    "create_session",
    "session",
    "session_plan",
    "delete_session",
    "publish_observation",
    "subscribe_plans",
]
BAD_IDS = ["other/plan", "*", "**", "a$*b", "x?op=delete", "", "#"]
# Not refused, by design: '*' subscribes to every session's plans; no id asks for a fresh one.
MEANT = {("subscribe_plans", "*"), ("create_session", "")}


@pytest.mark.parametrize(
    ("call", "sid"), [(c, i) for c in CALLS for i in BAD_IDS if (c, i) not in MEANT]
)
def test_a_session_id_that_would_address_other_keys_is_refused_before_sending(
    lone_client, monkeypatch, call, sid
):
    """'other/plan' would reach session 'other's plan queryable, '*' every session: the client
    refuses such ids itself, naming the argument, and sends nothing."""
    sent = []
    monkeypatch.setattr(lone_client, "request", lambda *a, **k: sent.append(a))
    args = {
        "create_session": (sid,),
        "session": (sid,),
        "delete_session": (sid,),
        "session_plan": (sid, {"t": 0.0}),
        "publish_observation": (sid, {"t": 0.0}),
        "subscribe_plans": (sid, lambda doc: None),
    }[call]
    with pytest.raises(ValueError, match="session_id"):
        getattr(lone_client, call)(*args)
    assert not sent


def test_every_session_plan_subscription_takes_a_wildcard(lone_client):
    sub = lone_client.subscribe_plans("*", lambda doc: None)
    assert str(sub.key_expr) == "hopeplan/v1/sessions/*/plan"
    sub.undeclare()
