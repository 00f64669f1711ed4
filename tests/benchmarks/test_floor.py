"""The transports' floor used by the transport benchmark: an echo server on the same stack."""

from __future__ import annotations

import socket

from benchmarks.floor import recv_frame, send_frame
from benchmarks.transport import OBS, echo_server
from clients.client.rest import RestClient
from clients.client.zenoh_client import ZenohClient


def test_echo_server_answers_every_transport_with_the_given_bytes():
    body = b'{"status": "nominal", "stats": {"plan_ms": 0.0}}'
    with (
        echo_server(body) as (url, endpoint, tcp_port),
        RestClient(url) as rest,
        ZenohClient(endpoint) as z,
        socket.create_connection(("127.0.0.1", tcp_port)) as s,
    ):
        assert rest.plan(OBS) == {"status": "nominal", "stats": {"plan_ms": 0.0}}
        assert z.plan(OBS) == {"status": "nominal", "stats": {"plan_ms": 0.0}}
        for request in (b"x" * 70_000, b"{}"):  # larger than one read, then a small one
            send_frame(s, request)
            assert recv_frame(s) == body
