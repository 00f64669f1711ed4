"""The REST client's connection handling, against a minimal local HTTP server."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from clients.rest import RestClient, ServiceError


class OneShotServer:
    """Answers one request per connection, then closes it without saying so (as a server
    does whose keep-alive timer ran out while the client was idle)."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.connections = 0
        self.closed = threading.Semaphore(0)
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            with conn:
                data = b""
                while b"\r\n\r\n" not in data:
                    chunk = conn.recv(65536)
                    if not chunk:
                        break
                    data += chunk
                body = b'{"status": "ok", "version": "test"}'
                conn.sendall(b"HTTP/1.1 200 OK\r\ncontent-type: application/json\r\n"
                             b"content-length: " + str(len(body)).encode() + b"\r\n\r\n" + body)
            self.closed.release()

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def server() -> Iterator[OneShotServer]:
    srv = OneShotServer()
    yield srv
    srv.close()


def test_a_connection_closed_while_idle_is_reopened(server):
    with RestClient(server.url) as client:
        for _ in range(3):
            assert client.healthz() == {"status": "ok", "version": "test"}
            assert server.closed.acquire(timeout=5.0)  # the server has closed it, silently
    assert server.connections == 3


def test_no_answer_raises_service_error_with_status_0():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens once this is closed
    with RestClient(f"http://127.0.0.1:{port}") as client, pytest.raises(ServiceError) as err:
        client.healthz()
    assert err.value.status == 0 and err.value.field == "url"


def test_a_url_that_is_not_http_is_refused():
    with pytest.raises(ValueError, match="http"):
        RestClient("ftp://example.invalid")


def test_a_connection_on_a_descriptor_above_1024_is_checked_too(server):
    import os
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1200:
        pytest.skip("cannot open 1200 descriptors here")
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1200), hard))
    fillers = [os.open(os.devnull, os.O_RDONLY) for _ in range(1100)]
    try:
        with RestClient(server.url) as client:
            for _ in range(2):  # the second request checks the kept connection
                assert client.healthz()["status"] == "ok"
                assert server.closed.acquire(timeout=5.0)
    finally:
        for fd in fillers:
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
