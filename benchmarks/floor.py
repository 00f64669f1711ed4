"""The transports' floor: an echo server on the service's own stack, with no service behind it.

`python -m benchmarks.floor --port P --zenoh-listen tcp/127.0.0.1:Q --tcp-port T --body FILE`
serves FILE's bytes (a PLAN document) to every `POST /v1/plan` (a bare ASGI app on uvicorn, with
the service's HTTP parser and event loop), to every query on `hopeplan/v1/plan` (a Zenoh peer
configured as the service's) and to every framed message on a plain TCP socket (no library:
what the kernel and the machine cost), until SIGTERM. `benchmarks.transport` measures it
after the same idle gap as a plan, so that the service's overhead is read against what the
machine and the libraries cost by themselves, in the same run.
"""

from __future__ import annotations

import argparse
import signal
import socket
import struct
import threading
from pathlib import Path
from typing import Any

import uvicorn
import zenoh

from service.zenoh_node import zenoh_config

KEY = "hopeplan/v1/plan"


def asgi_echo(body: bytes) -> Any:
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]

    async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan":
            while True:
                message = await receive()
                kind = message["type"].rsplit(".", 1)[-1]
                await send({"type": f"lifespan.{kind}.complete"})
                if kind == "shutdown":
                    return
        while (await receive()).get("more_body"):
            pass
        status = 200 if scope["path"] in ("/v1/plan", "/healthz") else 404
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    return app


FRAME = struct.Struct("!I")  # a TCP echo message: its length, then its bytes


def recv_frame(sock: socket.socket) -> bytes:
    """One framed message (b"" once the peer closed)."""
    head = _recv_exactly(sock, FRAME.size)
    return _recv_exactly(sock, FRAME.unpack(head)[0]) if head else b""


def _recv_exactly(sock: socket.socket, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = sock.recv(left)
        if not chunk:
            return b""
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def send_frame(sock: socket.socket, data: bytes) -> None:
    sock.sendall(FRAME.pack(len(data)) + data)


def tcp_echo(listener: socket.socket, body: bytes) -> None:
    """Answer every framed message on every connection with `body`, until `listener` closes."""
    while True:
        try:
            conn, _ = listener.accept()
        except OSError:
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def serve(conn: socket.socket = conn) -> None:
            with conn:
                while recv_frame(conn):
                    send_frame(conn, body)

        threading.Thread(target=serve, daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--zenoh-listen", required=True)
    ap.add_argument("--tcp-port", type=int, required=True)
    ap.add_argument("--body", type=Path, required=True, help="the bytes every reply carries")
    args = ap.parse_args(argv)
    body = args.body.read_bytes()
    session = zenoh.open(zenoh_config([args.zenoh_listen]))
    queryable = session.declare_queryable(KEY)

    def answer() -> None:
        for query in queryable.handler:
            query.reply(KEY, body, encoding=zenoh.Encoding.APPLICATION_JSON)
            query.drop()

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    listener = socket.create_server(("127.0.0.1", args.tcp_port))
    threading.Thread(target=tcp_echo, args=(listener, body), daemon=True).start()
    token = session.liveliness().declare_token("hopeplan/v1/alive")
    server = uvicorn.Server(
        uvicorn.Config(
            asgi_echo(body), host="127.0.0.1", port=args.port, log_level="warning", access_log=False
        )
    )
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: None)
    try:
        server.run()
    finally:
        listener.close()
        token.undeclare()
        queryable.undeclare()
        thread.join(5.0)
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
