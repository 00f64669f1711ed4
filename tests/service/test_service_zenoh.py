"""The Zenoh API against a running service: queryables, subscriber, publisher, errors."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from clients.client.errors import ServiceError
from clients.client.rest import RestClient
from clients.client.zenoh_client import ZenohClient
from planner.visibility import PAPER_CREST
from tests.service import crossing_cases
from tests.service.crossing_cases import APPROACH, CROSSINGS, crossing_obs

OBS: dict[str, Any] = {
    "t": 1.2,
    "ego": {"p": 16.8, "v": 13.9, "a": -0.4},
    "vehicles": [{"id": "car-7", "p": 41.0, "v": 9.5}],
    "fov_end": 50.0,
}


CREST = PAPER_CREST.to_dict()


def obs_at(t: float, p: float = 0.0) -> dict[str, Any]:
    return {"t": t, "ego": {"p": p, "v": 14.0, "a": 0.0}, "vehicles": [], "fov_end": p + 50.0}


def raw_query(z: ZenohClient, key: str, payload: bytes | None) -> zenoh.Reply:
    replies = list(z.zenoh.get(f"{z.prefix}/{key}", payload=payload, timeout=10.0))
    assert len(replies) == 1
    return replies[0]


def assert_error_reply(reply: zenoh.Reply, status: int, field: str) -> dict[str, Any]:
    assert reply.ok is None and reply.err is not None
    assert str(reply.err.encoding).startswith("application/json")
    body = json.loads(reply.err.payload.to_bytes())
    assert body["status"] == status, body
    assert body["field"] == field, body
    assert body["detail"].startswith(f"{field}: ")
    return body


def test_liveliness_token_is_declared(zclient):
    assert zclient.alive(timeout=2.0)


def test_stateless_plan_query_equals_rest(zclient, rest: RestClient):
    z = zclient.plan(OBS, smoothing=False, deadline_ms=None)
    r = rest.plan(OBS, smoothing=False, deadline_ms=None)
    assert z["status"] == r["status"] == "nominal"
    assert z["hidden"] == r["hidden"] == {"lower": 50.0, "tracked": [], "crossings": []}
    for k in ("t", "p", "v", "a", "j"):
        np.testing.assert_allclose(z["trajectory"][k], r["trajectory"][k], rtol=0, atol=1e-9)


def test_plan_reply_is_json_encoded(zclient):
    reply = raw_query(
        zclient, "v1/plan", json.dumps({"observation": OBS, "smoothing": False}).encode()
    )
    assert reply.ok is not None
    assert str(reply.ok.encoding).startswith("application/json")
    assert json.loads(reply.ok.payload.to_bytes())["status"] == "nominal"


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (b'{"observation": {"t": NaN, "ego": {"p": 0, "v": 1}}}', "observation.t"),
        (b'{"observation": {"t": 0, "ego": {"p": 1e400, "v": 1}}}', "observation.ego.p"),
        (b"not json at all", "body"),
        (None, "body"),
        (b"[]", "body"),
        (b'{"observation": {"t": 0, "ego": {"p": 0, "v": 1}}, "extra": 1}', "extra"),
        (b'{"observation": {"t": 0, "ego": {"p": 0}}}', "observation.ego.v"),
        (b'{"observation": {"t": 0, "ego": {"p": 0, "v": -2}}}', "observation.ego.v"),
        (
            b'{"observation": {"t": 0, "ego": {"p": 10, "v": 1}, "fov_end": 40}, '
            b'"hidden_lower": 5}',
            "hidden_lower",
        ),
        (
            b'{"config": {"samples": 100000}, "observation": {"t": 0, "ego": {"p": 0, "v": 1}}}',
            "config.samples",
        ),
        (
            b'{"config": {"samples": "many"}, "observation": {"t": 0, "ego": {"p": 0, "v": 1}}}',
            "config.samples",
        ),
        (
            b'{"visibility": {"kind": "fog"}, "observation": {"t": 0, "ego": {"p": 0, "v": 1}}}',
            "visibility.kind",
        ),
    ],
)
def test_malformed_plan_payload_gets_an_error_reply(zclient, payload, field):
    assert_error_reply(raw_query(zclient, "v1/plan", payload), 422, field)


def test_oversized_payload_gets_a_413_error_reply(zclient):
    payload = (
        b'{"observation": {"t": 0, "ego": {"p": 0, "v": 1}}, "pad": "' + b"x" * (300 * 1024) + b'"}'
    )
    assert_error_reply(raw_query(zclient, "v1/plan", payload), 413, "body")


def test_session_with_a_client_chosen_id(zclient, rest):
    sid = f"sim-{uuid.uuid4().hex[:8]}"
    doc = zclient.create_session(sid, config={"v_des": 12.0}, smoothing=False, deadline_ms=None)
    assert doc["id"] == sid
    assert doc["config"]["v_des"] == 12.0
    with pytest.raises(ServiceError) as info:
        zclient.create_session(sid, smoothing=False, deadline_ms=None)
    assert info.value.status == 409 and info.value.field == "id"
    plan = zclient.session_plan(sid, obs_at(0.0))
    assert plan["status"] == "nominal" and plan["hidden"]["lower"] == pytest.approx(50.0, abs=2e-3)
    # one service: the session is visible over REST too
    assert rest.session(sid)["t"] == 0.0
    assert zclient.session(sid)["t"] == 0.0
    with pytest.raises(ServiceError) as info:
        zclient.session_plan(sid, obs_at(0.0))
    assert info.value.status == 409 and info.value.field == "t"
    zclient.delete_session(sid)
    with pytest.raises(ServiceError) as info:
        zclient.session(sid)
    assert info.value.status == 404


@pytest.mark.parametrize(
    ("key", "payload", "status", "field"),
    [
        ("v1/sessions/no-such-session/plan", json.dumps(obs_at(0.0)).encode(), 404, "id"),
        ("v1/sessions/no-such-session", None, 404, "id"),
        ("v1/sessions/bad-config", b'{"config": {"bins": 0}}', 422, "config.bins"),
        ("v1/sessions/bad-json", b"{", 422, "body"),
        ("v1/sessions/bad-planner", b'{"planner": "magic"}', 422, "planner"),
    ],
)
def test_session_errors_get_error_replies(zclient, key, payload, status, field):
    assert_error_reply(raw_query(zclient, key, payload), status, field)
    assert zclient.alive()


def test_bad_session_create_creates_nothing(zclient):
    raw_query(zclient, "v1/sessions/bad-config2", b'{"config": {"bins": 0}}')
    assert_error_reply(raw_query(zclient, "v1/sessions/bad-config2", None), 404, "id")


def test_the_streaming_path_answers_each_observation_with_its_own_plan_or_error(zclient):
    """`stream(sid).step(OBS)` publishes and waits: its PLAN, or the error the service
    published for it, raised as ServiceError naming the field; right after the stream is
    opened (no waiting for subscriptions to propagate), every time."""
    for run in range(5):
        sid = f"stream-{run}-{uuid.uuid4().hex[:6]}"
        zclient.create_session(sid, smoothing=False, deadline_ms=None)
        try:
            with zclient.stream(sid) as stream:
                for k in range(3):
                    plan = stream.step(obs_at(0.2 * k, 2.8 * k), timeout=10.0)
                    assert plan["status"] == "nominal" and plan["t0"] == 0.2 * k
                with pytest.raises(ServiceError) as err:
                    stream.step(obs_at(0.2), timeout=10.0)  # not newer than the last
                assert err.value.status == 409 and err.value.field == "t"
                with pytest.raises(ServiceError) as err:
                    stream.step({"t": 1.0, "ego": {"p": 9.0, "v": -1.0}}, timeout=10.0)
                assert err.value.status == 422 and err.value.field == "ego.v"
                assert stream.step(obs_at(1.2, 9.0), timeout=10.0)["t0"] == 1.2
        finally:
            zclient.delete_session(sid)


def test_a_client_left_open_does_not_keep_its_process_alive(service):
    """A script that forgets to close its client (with a subscription and a stream open) still
    exits at once."""
    if not service.zenoh:
        pytest.skip("no Zenoh endpoint (HOPEPLAN_ZENOH) given")
    script = (
        "from clients.client.zenoh_client import ZenohClient\n"
        f"z = ZenohClient({service.zenoh!r})\n"
        "z.subscribe_plans('*', print)\n"
        "z.stream('left-open')\n"
        "print('ok')\n"
    )
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=Path(__file__).parents[2],
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
    assert time.monotonic() - started < 10.0


def test_published_observation_gets_a_published_plan(zclient):
    """The raw keys: OBS published, PLAN published on the plan key, an invalid OBS answered on
    the error key with its `t`. (The subscriptions are declared on the link the observations
    then travel: the service knows them before it publishes.)"""
    sid = f"pub-{uuid.uuid4().hex[:8]}"
    zclient.create_session(sid, smoothing=False, deadline_ms=None)
    plans: queue.Queue[dict[str, Any]] = queue.Queue()
    errors: queue.Queue[dict[str, Any]] = queue.Queue()
    sub = zclient.subscribe_plans(sid, plans.put)
    err_sub = zclient.zenoh.declare_subscriber(
        f"{zclient.prefix}/v1/sessions/{sid}/error",
        lambda s: errors.put(json.loads(s.payload.to_bytes())),
    )
    try:
        for k in range(3):
            zclient.publish_observation(sid, obs_at(0.2 * k, 2.8 * k))
            plan = plans.get(timeout=10.0)
            assert plan["status"] == "nominal"
            assert plan["t0"] == pytest.approx(0.2 * k)
        # an invalid observation: an error document on the error key, no plan
        zclient.zenoh.put(
            f"{zclient.prefix}/v1/sessions/{sid}/observation",
            b'{"t": NaN, "ego": {"p": 0, "v": 1}}',
        )
        err = errors.get(timeout=10.0)
        assert err["status"] == 422 and err["field"] == "t" and "t" not in err  # NaN: no time
        zclient.publish_observation(sid, obs_at(0.0))
        err = errors.get(timeout=10.0)
        assert err["status"] == 409 and err["field"] == "t" and err["t"] == 0.0
        assert plans.empty()
        assert zclient.session(sid)["t"] == pytest.approx(0.4)
    finally:
        sub.undeclare()
        err_sub.undeclare()
        zclient.delete_session(sid)


def test_a_crossing_session_over_zenoh_plans_as_over_rest_and_in_process(zclient, rest):
    """The same session created over Zenoh and over REST, the same approach to a junction:
    the same plans, each the in-process session's, over the queryable and the streaming path."""
    config = {"levels": 4, "v_des": 12.0}
    sid = f"crossing-{uuid.uuid4().hex[:8]}"
    doc = zclient.create_session(
        sid, config=config, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS
    )
    assert doc["crossings"] == CROSSINGS
    streamed = f"crossing-stream-{uuid.uuid4().hex[:8]}"
    zclient.create_session(
        streamed,
        config=config,
        visibility=CREST,
        smoothing=False,
        deadline_ms=None,
        crossings=CROSSINGS,
    )
    over_rest = rest.create_session(
        config=config, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS
    )["id"]
    local = crossing_cases.session(config)
    try:
        with zclient.stream(streamed) as stream:
            for obs in APPROACH:
                z = zclient.session_plan(sid, obs)
                s = stream.step(obs, timeout=10.0)
                r = rest.session_plan(over_rest, obs)
                want = local.step(crossing_cases.observation(obs)).to_dict()
                for got in (z, s, r):
                    assert got["status"] == want["status"]
                    assert got["hidden"] == want["hidden"]
                    assert got["trajectory"] == want["trajectory"]
        assert zclient.session(sid)["hidden"]["crossings"] == want["hidden"]["crossings"]
    finally:
        zclient.delete_session(sid)
        zclient.delete_session(streamed)
        rest.delete_session(over_rest)


def test_a_stateless_plan_with_crossings_over_zenoh_equals_rest(zclient, rest):
    obs = APPROACH[2]
    z = zclient.plan(obs, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS)
    r = rest.plan(obs, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS)
    assert z["hidden"] == r["hidden"] and z["trajectory"] == r["trajectory"]
    assert [c["id"] for c in z["hidden"]["crossings"]] == ["left", "right"]


@pytest.mark.parametrize(
    ("key", "payload", "field"),
    [
        (
            "v1/sessions/bad-zone",
            {"crossings": [{**CROSSINGS[0], "zone": [57.0, 53.5]}]},
            "crossings.0.zone",
        ),
        ("v1/sessions/twice", {"crossings": [CROSSINGS[0], CROSSINGS[0]]}, "crossings"),
        (
            "v1/plan",
            {"observation": crossing_obs(0.0, 20.0, 12.0, {"id": "north"}), "crossings": CROSSINGS},
            "observation.crossings.0.id",
        ),
    ],
)
def test_a_bad_crossing_gets_an_error_reply_naming_the_field(zclient, key, payload, field):
    assert_error_reply(raw_query(zclient, key, json.dumps(payload).encode()), 422, field)
    if key.startswith("v1/sessions/"):
        assert_error_reply(raw_query(zclient, key, None), 404, "id")  # nothing was made


def test_an_observation_naming_an_unknown_crossing_is_answered_on_every_path(zclient):
    sid = f"crossing-bad-{uuid.uuid4().hex[:8]}"
    zclient.create_session(sid, smoothing=False, deadline_ms=None, crossings=CROSSINGS)
    bad = crossing_obs(0.0, 20.0, 12.0, {"id": "north"})
    try:
        with pytest.raises(ServiceError) as err:
            zclient.session_plan(sid, bad)
        assert err.value.status == 422 and err.value.field == "crossings.0.id"
        with zclient.stream(sid) as stream:
            with pytest.raises(ServiceError) as err:
                stream.step(bad, timeout=10.0)
            assert err.value.status == 422 and err.value.field == "crossings.0.id"
            assert stream.step(APPROACH[0], timeout=10.0)["t0"] == 0.0  # nothing had changed
    finally:
        zclient.delete_session(sid)
