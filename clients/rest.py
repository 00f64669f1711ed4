"""A synchronous REST client of `hopeplan serve`, its simulator transport, and a helper that
starts the service as a subprocess exactly as the Docker image runs it.

    with start_service() as svc, RestClient(svc.url) as client:
        plan = client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 14.0}})

Errors of the service raise `ServiceError` (its `status` is the HTTP code, `field` names the
offending field).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import select
import shlex
import shutil
import signal
import socket
import ssl
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson

from clients.errors import ServiceError

__all__ = [
    "DEFAULT_COMMAND",
    "DOCKERFILE",
    "RestClient",
    "RestTransport",
    "RunningService",
    "ServiceError",
    "ServiceSession",
    "ServiceTransport",
    "dockerfile_command",
    "free_port",
    "service_command",
    "start_service",
    "wait_ready",
]

Doc = dict[str, Any]

DOCKERFILE = Path(__file__).resolve().parents[1] / "docker" / "Dockerfile"
# The image's command, for installs without the source tree (a test keeps both equal).
DEFAULT_COMMAND = ("hopeplan", "serve", "--host", "0.0.0.0", "--port", "8000",
                   "--zenoh-listen", "tcp/0.0.0.0:7447")


def _encode(doc: Any) -> bytes:
    """Strict JSON: NaN or infinity raise ValueError here rather than reach the service."""
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()


SERVICE_DEADLINE = "service"  # a request's deadline_ms left out: the service's own applies
MAX_LINE = 65_536  # bytes of a status or header line
MAX_HEADERS = 100
MAX_BODY = 64 << 20  # bytes of an answer (a PLAN is well under 1 MB)
MAX_INTERIM = 10  # interim (1xx) answers before the answer
_UNSAFE = re.compile(r"[\x00-\x20\x7f-\U0010ffff]")  # not in a request line, unquoted
_HEX = re.compile(rb"[0-9a-fA-F]{1,16}")


class _Connection:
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
                raise ServiceError(0, f"{method} {self.url}{path}: {type(exc).__name__}: "
                                      f"{exc}", "url") from exc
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
        will_close = connection == b"close" or (version == b"HTTP/1.0"
                                                 and connection != b"keep-alive")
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
            raise ConnectionError(f"content-length {length!r:.40} is not a size up to "
                                  f"{MAX_BODY} bytes")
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
        chunks, total = [], 0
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


def _quote(session_id: str) -> str:
    """A session id as one path segment (the service checks what it may be)."""
    return urllib.parse.quote(session_id, safe="")


class RestClient:
    """`hopeplan serve`'s REST API (CONTRACTS.md), one keep-alive connection.

    A refused request raises `ServiceError` with the HTTP status; no answer at all (connection
    refused or reset, timeout, a certificate that does not verify) raises it with status 0 and
    field `url`. An https URL's certificate and host name are verified against the system's
    certificates, or as `ssl_context` says (e.g. `ssl.create_default_context(cafile=...)` for
    a private authority; a context that verifies nothing is taken as given).
    """

    def __init__(self, url: str, timeout: float = 10.0,
                 ssl_context: ssl.SSLContext | None = None) -> None:
        self.url = url.rstrip("/")
        self._http = _Connection(self.url, timeout, ssl_context)

    def __enter__(self) -> RestClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _call(self, method: str, path: str, body: Any = None) -> Any:
        content = None if body is None else _encode(body)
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
            raise ServiceError(status, f"{path}: the answer is not JSON: {data[:80]!r}",
                               "body") from None

    def healthz(self) -> Doc:
        return self._call("GET", "/healthz")

    def defaults(self) -> Doc:
        return self._call("GET", "/v1/defaults")

    def plan(self, observation: Doc, *, planner: str = "contingency",
             config: Doc | None = None, visibility: Doc | None = None,
             hidden_lower: float | None = None, smoothing: bool = True,
             deadline_ms: float | str | None = SERVICE_DEADLINE) -> Doc:
        """A stateless plan → PLAN (`deadline_ms`: None for none, else the service's)."""
        body: Doc = {"planner": planner, "config": config or {}, "observation": observation,
                     "hidden_lower": hidden_lower, "smoothing": smoothing}
        if visibility is not None:
            body["visibility"] = visibility
        if deadline_ms != SERVICE_DEADLINE:
            body["deadline_ms"] = deadline_ms
        return self._call("POST", "/v1/plan", body)

    def create_session(self, *, planner: str = "contingency", config: Doc | None = None,
                       visibility: Doc | None = None, smoothing: bool = True,
                       deadline_ms: float | str | None = SERVICE_DEADLINE,
                       entries: Sequence[float] = ()) -> Doc:
        """Opens a session → `{"id", "config", ...}`; `deadline_ms` None: its plans have no
        deadline (lock-step), a number: that one, else the service's; `entries`: positions
        where participants may enter the lane."""
        body: Doc = {"planner": planner, "config": config or {}, "smoothing": smoothing}
        if entries:
            body["entries"] = list(entries)
        if visibility is not None:
            body["visibility"] = visibility
        if deadline_ms != SERVICE_DEADLINE:
            body["deadline_ms"] = deadline_ms
        return self._call("POST", "/v1/sessions", body)

    def session_plan(self, session_id: str, observation: Doc) -> Doc:
        return self._call("POST", f"/v1/sessions/{_quote(session_id)}/plan", observation)

    def session(self, session_id: str) -> Doc:
        return self._call("GET", f"/v1/sessions/{_quote(session_id)}")

    def delete_session(self, session_id: str) -> None:
        self._call("DELETE", f"/v1/sessions/{_quote(session_id)}")


class ServiceSession:
    """A simulator session (clients.transport.Session) on a running service, through its REST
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
    """The simulator's transport (clients.transport.Transport) to a running service, through a
    client with `create_session`, `session_plan`, `delete_session` and `close`.

    The simulator waits for every plan, so its sessions have no deadline by default
    (`deadline_ms` None: lock-step); give one to drive the service in real time."""

    def __init__(self, client: Any, deadline_ms: float | str | None = None) -> None:
        self.client = client
        self.deadline_ms = deadline_ms

    def open_session(self, planner: str, config: Doc, visibility: Doc, smoothing: bool,
                     entries: tuple[float, ...] = ()) -> ServiceSession:
        doc = self.client.create_session(planner=planner, config=config, visibility=visibility,
                                         smoothing=smoothing, deadline_ms=self.deadline_ms,
                                         entries=list(entries))
        return ServiceSession(self.client, doc["id"])

    def close(self) -> None:
        self.client.close()


class RestTransport(ServiceTransport):
    """The simulator's transport over REST (lock-step unless `deadline_ms` is given)."""

    def __init__(self, url: str, timeout: float = 10.0,
                 deadline_ms: float | str | None = None) -> None:
        super().__init__(RestClient(url, timeout), deadline_ms)


# Starting the service -------------------------------------------------------------------------


def dockerfile_command(path: Path = DOCKERFILE) -> list[str]:
    """ENTRYPOINT + CMD of the image (exec or shell form), the last of each stage winning."""
    entry: list[str] = []
    cmd: list[str] = []
    lines = path.read_text().replace("\\\n", " ").splitlines()
    for line in lines:
        words = line.strip().split(None, 1)
        if len(words) != 2 or words[0].upper() not in ("CMD", "ENTRYPOINT", "FROM"):
            continue
        instr, rest = words[0].upper(), words[1].strip()
        if instr == "FROM":
            entry, cmd = [], []
            continue
        args = json.loads(rest) if rest.startswith("[") else shlex.split(rest)
        if instr == "CMD":
            cmd = [str(a) for a in args]
        else:
            entry = [str(a) for a in args]
    if not entry + cmd:
        raise ValueError(f"{path}: no CMD or ENTRYPOINT")
    return entry + cmd


def service_command(host: str, port: int, zenoh_listen: str,
                    extra: Sequence[str] = ()) -> list[str]:
    """The image's command with the address flags overridden, ready to run here."""
    try:
        base = dockerfile_command()
    except FileNotFoundError:
        base = list(DEFAULT_COMMAND)
    overrides = {"--host": host, "--port": str(port), "--zenoh-listen": zenoh_listen}
    out: list[str] = []
    args = iter(base)
    for arg in args:
        name = arg.split("=", 1)[0]
        if name in overrides:
            if "=" not in arg:
                next(args, None)
            out += [name, overrides.pop(name)]
        else:
            out.append(arg)
    for name, value in overrides.items():
        out += [name, value]
    out += list(extra)
    if out[:1] == ["hopeplan"]:
        out = _resolve_hopeplan() + out[1:]
    return out


def _resolve_hopeplan() -> list[str]:
    """`hopeplan` of this environment; before the CLI exists, its `serve` is service.main."""
    if importlib.util.find_spec("clients.cli") is None:
        return [sys.executable, "-c", "import sys; from service.main import main; "
                "sys.exit(main(sys.argv[2:]))"]
    script = Path(sys.executable).parent / "hopeplan"
    if script.exists():
        return [str(script)]
    found = shutil.which("hopeplan")
    return [found] if found else [sys.executable, "-c",
                                  "import sys; from clients.cli import main; sys.exit(main())"]


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass
class RunningService:
    """A service started by `start_service`."""

    url: str
    zenoh: str
    prefix: str
    process: subprocess.Popen[bytes]
    command: list[str]
    log_path: Path
    exit_code: int | None = field(default=None)

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, then wait `timeout` s; raises RuntimeError (after killing) if it hangs."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
                raise RuntimeError(f"the service did not exit within {timeout} s of SIGTERM"
                                   f"\n{self.log()[-2000:]}") from None
        self.exit_code = self.process.returncode
        return self.exit_code


@contextlib.contextmanager
def start_service(extra_args: Sequence[str] = (), *, host: str = "127.0.0.1",
                  env: Mapping[str, str] | None = None, startup_timeout: float = 60.0,
                  stop_timeout: float = 5.0, prefix: str = "hopeplan",
                  zenoh: bool = True) -> Iterator[RunningService]:
    """Run `hopeplan serve` (the image's command) on free loopback ports until the block ends.

    Waits for `/healthz` and (with `zenoh`) the Zenoh liveliness token; on exit sends SIGTERM
    and raises RuntimeError if the process does not exit within `stop_timeout` seconds.
    """
    port = free_port(host)
    listen = f"tcp/{host}:{free_port(host)}" if zenoh else "none"
    extra = list(extra_args)
    if prefix != "hopeplan":
        extra += ["--zenoh-prefix", prefix]
    cmd = service_command(host, port, listen, extra)
    fd, log_name = tempfile.mkstemp(prefix="hopeplan-serve-", suffix=".log")
    log_path = Path(log_name)
    root = str(Path(__file__).resolve().parents[1])
    child_env = {**os.environ, **(env or {})}
    child_env["PYTHONPATH"] = os.pathsep.join(
        p for p in (root, child_env.get("PYTHONPATH", "")) if p)
    with os.fdopen(fd, "wb") as log_file:
        proc = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=child_env)
    svc = RunningService(f"http://{host}:{port}", listen if zenoh else "", prefix, proc, cmd,
                         log_path)
    try:
        wait_ready(proc, svc.url, svc.zenoh, prefix, startup_timeout, svc.log)
        yield svc
    finally:
        try:
            svc.stop(stop_timeout)
        finally:
            with contextlib.suppress(OSError):
                log_path.unlink()


def wait_ready(process: subprocess.Popen[Any], url: str, zenoh: str = "",
               prefix: str = "hopeplan", timeout: float = 30.0,
               log: Callable[[], str] = lambda: "") -> None:
    """Until `url` answers `/healthz` (and, with a `zenoh` endpoint, its liveliness token is
    seen); RuntimeError, with the end of `log()`, if `process` exits or time runs out."""
    end = time.monotonic() + timeout
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"the service exited with {process.returncode}\n{log()[-3000:]}")
        try:
            with RestClient(url, timeout=1.0) as probe:
                probe.healthz()
            break
        except ServiceError:
            pass
        if time.monotonic() > end:
            raise RuntimeError(f"no /healthz within {timeout} s\n{log()[-3000:]}")
        time.sleep(0.05)
    if zenoh:
        from clients.zenoh_client import wait_alive

        if not wait_alive(zenoh, prefix, max(1.0, end - time.monotonic())):
            raise RuntimeError(f"no Zenoh liveliness token at {zenoh}\n{log()[-3000:]}")
