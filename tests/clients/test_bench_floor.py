"""The transports' floor used by the transport benchmark: an echo server on the same stack."""

from __future__ import annotations

from clients.bench_transport import OBS, echo_server
from clients.rest import RestClient
from clients.zenoh_client import ZenohClient


def test_echo_server_answers_both_transports_with_the_given_bytes():
    body = b'{"status": "nominal", "stats": {"plan_ms": 0.0}}'
    with echo_server(body) as (url, endpoint), RestClient(url) as rest, \
            ZenohClient(endpoint) as z:
        assert rest.plan(OBS) == {"status": "nominal", "stats": {"plan_ms": 0.0}}
        assert z.plan(OBS) == {"status": "nominal", "stats": {"plan_ms": 0.0}}
