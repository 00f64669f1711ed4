"""The REST client's connection handling, against a minimal local HTTP server."""

from __future__ import annotations

import socket
import ssl
import threading
from collections.abc import Iterator

import pytest
import trustme

from clients.client.errors import ServiceError
from clients.client.rest import RestClient


class OneShotServer:
    """Answers one request per connection, then closes it without saying so (as a server
    does whose keep-alive timer ran out while the client was idle)."""

    def __init__(self, tls: ssl.SSLContext | None = None) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        scheme = "https" if tls is not None else "http"
        self.url = f"{scheme}://127.0.0.1:{self.sock.getsockname()[1]}"
        self.tls = tls
        self.tls_versions: list[str | None] = []  # of the connections that shook hands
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
            if self.tls is not None:
                try:
                    conn = self.tls.wrap_socket(conn, server_side=True)
                except (ssl.SSLError, OSError):  # the client refused the certificate
                    conn.close()
                    self.closed.release()
                    continue
                self.tls_versions.append(conn.version())
            with conn:
                data = b""
                while b"\r\n\r\n" not in data:
                    chunk = conn.recv(65536)
                    if not chunk:
                        break
                    data += chunk
                body = b'{"status": "ok", "version": "test"}'
                conn.sendall(
                    b"HTTP/1.1 200 OK\r\ncontent-type: application/json\r\n"
                    b"content-length: " + str(len(body)).encode() + b"\r\n\r\n" + body
                )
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


def _tls_server(ca: trustme.CA, *hosts: str) -> OneShotServer:
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ca.issue_cert(*hosts).configure_cert(context)
    return OneShotServer(context)


def _trusting(ca: trustme.CA) -> ssl.SSLContext:
    context = ssl.create_default_context()
    ca.configure_trust(context)
    return context


def test_https_speaks_tls_verified_against_the_given_authority():
    ca = trustme.CA()
    server = _tls_server(ca, "127.0.0.1")
    try:
        with RestClient(server.url, ssl_context=_trusting(ca)) as client:
            for _ in range(2):  # the second on a new connection: the server closed the first
                assert client.healthz() == {"status": "ok", "version": "test"}
                assert server.closed.acquire(timeout=5.0)
        assert server.connections == 2
        assert all(v is not None and v.startswith("TLS") for v in server.tls_versions)
        assert len(server.tls_versions) == 2
    finally:
        server.close()


@pytest.mark.parametrize(
    ("hosts", "trusted", "why"),
    [
        (("127.0.0.1",), False, "CERTIFICATE_VERIFY_FAILED"),  # a private authority, not given
        (("localhost",), True, "IP address mismatch"),  # trusted, but for another host
    ],
)
def test_https_refuses_a_certificate_it_cannot_verify(hosts, trusted, why):
    ca = trustme.CA()
    server = _tls_server(ca, *hosts)
    try:
        with (
            RestClient(server.url, ssl_context=_trusting(ca) if trusted else None) as client,
            pytest.raises(ServiceError) as err,
        ):
            client.healthz()
        assert err.value.status == 0 and err.value.field == "url"
        assert why in str(err.value)
        assert server.closed.acquire(timeout=5.0)
        assert server.tls_versions == []  # no request went out
    finally:
        server.close()


def test_an_ssl_context_for_a_plain_http_url_is_refused():
    with pytest.raises(ValueError, match="ssl_context"):
        RestClient("http://127.0.0.1:8000", ssl_context=ssl.create_default_context())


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
    with pytest.raises(ValueError, match="percent-encoded"):
        RestClient("http://example.invalid/a b")


def test_an_internationalised_host_name_is_sent_in_its_ascii_form():
    conn = RestClient("http://bücher.example:8000/api")._http
    assert conn._host_header == "xn--bcher-kva.example:8000"
    assert conn._message("GET", "/api/healthz", None).startswith(
        b"GET /api/healthz HTTP/1.1\r\nhost: xn--bcher-kva.example:8000\r\n"
    )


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


class ScriptedServer:
    """Answers each request, on one connection, with the next of the given raw responses,
    then closes the connection."""

    def __init__(self, *responses: bytes) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.requests: list[bytes] = []
        self.responses = list(responses)
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            data = b""
            for response in self.responses:
                while b"\r\n\r\n" not in data:
                    data += conn.recv(65536)
                head, _, data = data.partition(b"\r\n\r\n")
                length = next(
                    (
                        int(h.split(b":")[1])
                        for h in head.split(b"\r\n")
                        if h.lower().startswith(b"content-length:")
                    ),
                    0,
                )
                while len(data) < length:
                    data += conn.recv(65536)
                self.requests.append(head + b"\r\n\r\n" + data[:length])
                data = data[length:]
                conn.sendall(response)

    def close(self) -> None:
        self.sock.close()


OK_BODY = b'{"status": "ok", "version": "test"}'


@pytest.mark.parametrize(
    "response",
    [
        b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n\r\n" + OK_BODY,
        b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\n"
        b"5\r\n"
        + OK_BODY[:5]
        + b"\r\n1e;ext=1\r\n"
        + OK_BODY[5:]
        + b"\r\n0\r\nx-trailer: 1\r\n\r\n",
        b"HTTP/1.0 200 OK\r\nContent-Type: application/json\r\n\r\n" + OK_BODY,  # ends at close
    ],
    ids=["content-length", "chunked", "until-close"],
)
def test_responses_are_read_by_length_chunks_or_close(response):
    srv = ScriptedServer(response)
    try:
        with RestClient(srv.url) as client:
            assert client.healthz() == {"status": "ok", "version": "test"}
    finally:
        srv.close()
    assert srv.requests[0].startswith(b"GET /healthz HTTP/1.1\r\n")


def test_keep_alive_serves_several_requests_on_one_connection_and_sends_bodies():
    ok = b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n\r\n" + OK_BODY
    srv = ScriptedServer(ok, b"HTTP/1.1 204 No Content\r\n\r\n", ok)
    try:
        with RestClient(srv.url + "/base") as client:
            assert client.plan({"t": 0.0})["status"] == "ok"
            assert client.delete_session("s1") is None
            assert client.healthz()["status"] == "ok"
    finally:
        srv.close()
    first, second, third = srv.requests
    assert first.startswith(b"POST /base/v1/plan HTTP/1.1\r\n")
    assert b"content-type: application/json" in first and first.endswith(b',"smoothing":true}')
    assert second.startswith(b"DELETE /base/v1/sessions/s1 HTTP/1.1\r\n")
    assert third.startswith(b"GET /base/healthz HTTP/1.1\r\n")


def test_an_error_status_raises_service_error_with_the_status_and_the_field():
    body = (
        b'{"status": 422, "detail": "observation.t: must be finite", '
        b'"field": "observation.t", "errors": []}'
    )
    srv = ScriptedServer(
        b"HTTP/1.1 422 Unprocessable Entity\r\ncontent-length: "
        + str(len(body)).encode()
        + b"\r\n\r\n"
        + body
    )
    try:
        with RestClient(srv.url) as client, pytest.raises(ServiceError) as err:
            client.plan({"t": 0.0})
    finally:
        srv.close()
    assert err.value.status == 422 and err.value.field == "observation.t"


@pytest.mark.parametrize(
    "response",
    [
        b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n\r\n" + OK_BODY[:10],  # closed mid-answer
        b'HTTP/1.1 200 OK\r\ntransfer-encoding: chunked\r\n\r\n5\r\n{"st',  # mid-chunk
        b"HTTP/1.1 200 OK\r\ntransfer-encoding: chunked\r\n\r\nzz\r\n",  # not a chunk size
        b"SMTP ready\r\n\r\n",  # not HTTP
        b"HTTP/1.1 200 OK\r\nno colon here\r\n\r\n",
        b"HTTP/1.1 200 OK\r\ncontent-length: -3\r\n\r\n",
        b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n",  # closed within the headers
        b"",  # closed without a word
        b"HTTP/1.1 200 OK\r\ntransfer-encoding: chunked\r\n\r\n-1\r\n",  # a negative size
        b"HTTP/1.1 200 OK\r\ntransfer-encoding: gzip, chunked\r\n\r\n0\r\n\r\n",
        b"HTTP/1.1 200 OK\r\ncontent-length: 99999999999999\r\n\r\n",  # not to be allocated
        b"HTTP/1.1 101 Switching Protocols\r\n\r\n",  # never asked for
        b"HTTP/1.1 100 Continue\r\n\r\n" * 11,  # interim answers without end
    ],
    ids=[
        "short-body",
        "short-chunk",
        "bad-chunk-size",
        "not-http",
        "bad-header",
        "bad-length",
        "cut-headers",
        "nothing",
        "negative-chunk",
        "gzip",
        "huge-length",
        "switching",
        "endless-interim",
    ],
)
def test_a_broken_answer_raises_service_error_with_status_0(response):
    srv = ScriptedServer(response)
    try:
        with RestClient(srv.url) as client, pytest.raises(ServiceError) as err:
            client.healthz()
    finally:
        srv.close()
    assert err.value.status == 0 and err.value.field == "url"


def test_interim_answers_are_skipped_and_bytes_past_an_answer_never_become_the_next():
    ok = b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n\r\n" + OK_BODY
    srv = ScriptedServer(
        b"HTTP/1.1 100 Continue\r\n\r\n" + ok + b"HTTP/1.1 418 junk\r\n\r\n",
        b"HTTP/1.1 304 Not Modified\r\ncontent-length: 35\r\n\r\n",
    )
    try:
        with RestClient(srv.url) as client:
            assert client.healthz() == {"status": "ok", "version": "test"}
            # The junk after the first answer arrives with it (one write, on loopback) and is
            # dropped with its reader: the second request reads its own answer, a 304.
            assert client._http.request("GET", "/healthz", None) == (304, b"")
    finally:
        srv.close()


def test_session_ids_travel_as_one_quoted_path_segment_and_unsafe_paths_are_refused():
    ok = b"HTTP/1.1 200 OK\r\ncontent-length: 35\r\n\r\n" + OK_BODY
    srv = ScriptedServer(ok)
    try:
        with RestClient(srv.url) as client:
            client.session("a b\r\nhost: x\r\n\r\nDELETE /v1/sessions/victim")
            with pytest.raises(ServiceError) as err:
                client._http.request("GET", "/v1/sessions/a b", None)
    finally:
        srv.close()
    assert len(srv.requests) == 1 and srv.requests[0].startswith(
        b"GET /v1/sessions/a%20b%0D%0Ahost%3A%20x%0D%0A%0D%0ADELETE%20%2Fv1%2Fsessions%2Fvictim "
        b"HTTP/1.1\r\n"
    )
    assert err.value.status == 0 and err.value.field == "url"
