"""A lean HTTP/1.1 client connection: what `RestClient` speaks."""

from __future__ import annotations

import contextlib
import re
import select
import socket
import ssl
import threading
import urllib.parse
from typing import Any

from clients.client.errors import ServiceError

MAX_LINE = 65_536  # bytes of a status or header line
MAX_HEADERS = 100
MAX_BODY = 64 << 20  # bytes of an answer (a PLAN is well under 1 MB)
MAX_INTERIM = 10  # interim (1xx) answers before the answer
_UNSAFE = re.compile(r"[\x00-\x20\x7f-\U0010ffff]")  # not in a request line, unquoted
_HEX = re.compile(rb"[0-9a-fA-F]{1,16}")


class HttpConnection:
    """One keep-alive HTTP/1.1 connection, reopened when the server has closed it while idle;
    one request at a time (a lock serialises threads).

    A lean client on purpose: the service's round trip is what a simulator waits for every
    cycle, and the standard library's `http.client` (header parsing through `email`) cost
    about 0.3 ms of it on 2 cores (1.22 against 0.93 ms per plan against an echo server).
    This speaks just what the service needs: requests with a body of known length; responses
    with `content-length`, chunked, or ended by the close.
    Nothing is ever sent twice: before each request the idle connection is checked and
    reopened if the server closed it; a request that then fails without an answer (the server
    closed the connection at that very moment, or died) raises `ServiceError` with status 0.
    """

    def __init__(self, url: str, timeout: float, tls: ssl.SSLContext | None = None) -> None:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"not an http(s) URL: {url!r}")
        if tls is not None and parts.scheme != "https":
            raise ValueError(f"ssl_context: given for {url!r}, which is not an https URL")
        self.url = url
        self._base = parts.path.rstrip("/")
        self._host = parts.hostname
        self._https = parts.scheme == "https"
        # Made once: a default context loads the system's certificates, every time.
        self._tls = (tls or ssl.create_default_context()) if self._https else None
        self._port = parts.port or (443 if self._https else 80)
        host = parts.netloc.rsplit("@", 1)[-1]
        if not host.isascii():  # an internationalised name travels in its ASCII form
            name = parts.hostname.encode("idna").decode("ascii")
            host = name if parts.port is None else f"{name}:{parts.port}"
        self._host_header = host
        if _UNSAFE.search(self._base):
            raise ValueError(f"the URL's path {parts.path!r} must be percent-encoded")
        self._timeout = timeout
        self._sock: socket.socket | None = None
        self._reader: Any = None
        self._lock = threading.Lock()

    def _open(self) -> socket.socket:
        sock = socket.create_connection((self._host, self._port), timeout=self._timeout)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self._tls is not None:
            try:
                sock = self._tls.wrap_socket(sock, server_hostname=self._host)
            except BaseException:
                sock.close()
                raise
        self._sock = sock
        return sock

    def _usable(self) -> socket.socket:
        sock = self._sock
        if sock is not None:
            poller = select.poll()  # not select(): it fails for descriptors ≥ 1024
            poller.register(sock, select.POLLIN)
            if not poller.poll(0):  # nothing pending: still open
                return sock
            self._close()  # readable while idle: the server closed it
        return self._open()

    def request(self, method: str, path: str, body: bytes | None) -> tuple[int, bytes]:
        with self._lock:
            try:
                message = self._message(method, self._base + path, body)
                sock = self._usable()
                # A reader per response: bytes past its end (none, from a sound server) are
                # dropped with it, never taken for the next answer.
                if self._reader is not None:
                    self._reader.close()
                self._reader = sock.makefile("rb", buffering=65_536)
                sock.sendall(message)
                status, data, will_close = self._response()
            except (OSError, ValueError) as exc:
                self._close()
                raise ServiceError(
                    0, f"{method} {self.url}{path}: {type(exc).__name__}: {exc}", "url"
                ) from exc
            except BaseException:  # e.g. KeyboardInterrupt mid-request: the stream is unusable
                self._close()
                raise
            if will_close:
                self._close()
            return status, data

    def _message(self, method: str, target: str, body: bytes | None) -> bytes:
        if _UNSAFE.search(target):
            raise ValueError(f"the path {target!r} holds a space or a control character")
        head = [f"{method} {target} HTTP/1.1", f"host: {self._host_header}"]
        if body is not None:
            head += ["content-type: application/json", f"content-length: {len(body)}"]
        return ("\r\n".join(head) + "\r\n\r\n").encode("ascii") + (body or b"")

    def _line(self) -> bytes:
        line = self._reader.readline(MAX_LINE + 1)
        if not line:
            raise ConnectionError("the server closed the connection without an answer")
        if len(line) > MAX_LINE or not line.endswith(b"\r\n"):
            raise ConnectionError("malformed HTTP response: a line too long or cut off")
        return line[:-2]

    def _response(self) -> tuple[int, bytes, bool]:
        """`(status, body, whether the server closes the connection)`."""
        for _ in range(MAX_INTERIM + 1):
            version, status, headers = self._head()
            if status == 101:
                raise ConnectionError("the server switched protocols, unasked")
            if not 100 <= status < 200:
                break  # an interim answer (100 Continue, 103 Early Hints) is followed by one
        else:
            raise ConnectionError(f"more than {MAX_INTERIM} interim answers")
        connection = headers.get(b"connection", b"").lower()
        will_close = connection == b"close" or (
            version == b"HTTP/1.0" and connection != b"keep-alive"
        )
        if status in (204, 304):  # no body (and the client sends no HEAD)
            return status, b"", will_close
        coding = headers.get(b"transfer-encoding")
        if coding is not None:
            if coding.lower() != b"chunked":
                raise ConnectionError(f"unsupported transfer-encoding: {coding!r:.40}")
            return status, self._chunked(), will_close
        length = headers.get(b"content-length")
        if length is None:  # ended by the close
            data = self._reader.read(MAX_BODY + 1)
            if len(data) > MAX_BODY:
                raise ConnectionError(f"an answer over {MAX_BODY} bytes")
            return status, data, True
        if not length.isdigit() or int(length) > MAX_BODY:
            raise ConnectionError(
                f"content-length {length!r:.40} is not a size up to {MAX_BODY} bytes"
            )
        data = self._reader.read(int(length))
        if len(data) != int(length):
            raise ConnectionError("the server closed the connection mid-answer")
        return status, data, will_close

    def _head(self) -> tuple[bytes, int, dict[bytes, bytes]]:
        """A status line and its headers: `(version, status, headers by lower-case name)`."""
        version, _, rest = self._line().partition(b" ")
        code = rest[:3]
        if not version.startswith(b"HTTP/1.") or len(code) != 3 or not code.isdigit():
            raise ConnectionError(f"malformed HTTP status line: {version + b' ' + rest!r:.80}")
        headers: dict[bytes, bytes] = {}
        while line := self._line():
            name, sep, value = line.partition(b":")
            if not sep or len(headers) >= MAX_HEADERS:
                raise ConnectionError(f"malformed HTTP header: {line!r:.80}")
            headers[name.strip().lower()] = value.strip()
        return version, int(code), headers

    def _chunked(self) -> bytes:
        chunks: list[bytes] = []
        total = 0
        while True:
            size_text = self._line().split(b";", 1)[0].strip()
            if not _HEX.fullmatch(size_text):
                raise ConnectionError(f"malformed chunk size: {size_text!r:.40}")
            size = int(size_text, 16)
            total += size
            if total > MAX_BODY:
                raise ConnectionError(f"an answer over {MAX_BODY} bytes")
            if size == 0:
                while self._line():  # trailers
                    pass
                return b"".join(chunks)
            chunk = self._reader.read(size)
            if len(chunk) != size or self._reader.read(2) != b"\r\n":
                raise ConnectionError("the server closed the connection mid-chunk")
            chunks.append(chunk)

    def _close(self) -> None:
        for part in (self._reader, self._sock):
            if part is not None:
                with contextlib.suppress(OSError):
                    part.close()
        self._sock = self._reader = None

    def close(self) -> None:
        with self._lock:
            self._close()


def quote(session_id: str) -> str:
    """A session id as one path segment (the service checks what it may be)."""
    return urllib.parse.quote(session_id, safe="")
