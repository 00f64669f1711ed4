"""`hopeplan serve`: REST and Zenoh in one process; SIGTERM or SIGINT stop it cleanly.

    python -m service.main [--host 127.0.0.1] [--port 8000] [--zenoh-listen tcp/127.0.0.1:7447]

Every flag defaults to its `HOPEPLAN_*` environment variable, else to `Settings`' default.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import socket
import sys
from typing import Any

import uvicorn
from fastapi import FastAPI
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.app import create_app
from service.settings import Settings, from_args

log = logging.getLogger("hopeplan.service")


def settings_from_args(argv: list[str] | None = None) -> Settings:
    """Defaults, then the environment, then the flags (`service.settings`)."""
    return from_args(argv, description=(__doc__ or "").splitlines()[0])


class HeaderTimeout(HttpToolsProtocol):
    """uvicorn's HTTP/1.1 protocol with a bound on the headers: from a request's first byte
    (and from a connection's opening) to the end of its headers at most `timeout` seconds,
    else the connection is closed (one INFO line). uvicorn bounds only the idle time between
    requests; without this a client sending a byte every few seconds holds a connection for
    good."""

    timeout = 10.0
    _timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._arm()

    def on_headers_complete(self) -> None:
        self._disarm()
        super().on_headers_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _arm(self) -> None:
        self._disarm()
        self._timer = self.loop.call_later(self.timeout, self._too_slow)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _too_slow(self) -> None:
        self._timer = None
        if not self.transport.is_closing():
            log.info(
                "client %s:%s sent no complete request headers within %g s: connection closed",
                *(self.client or ("?", 0)),
                self.timeout,
            )
            self.transport.close()


class _Server(uvicorn.Server):
    """uvicorn's server, which stops planning before it waits for the requests in flight: they
    are answered at once (503, the JSON error document: the service is stopping) rather than
    cut off after the graceful period with a text/plain 500, and a stopped or wedged worker
    is killed (`PlanPool.close`), so that the process ends in bounded time."""

    def __init__(self, config: uvicorn.Config, app: FastAPI) -> None:
        super().__init__(config)
        self.app = app

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        service = getattr(self.app.state, "service", None)
        if service is not None:
            await asyncio.to_thread(service.close)
        await super().shutdown(sockets)


def serve(settings: Settings | None = None, **overrides: Any) -> int:
    """Run until SIGTERM/SIGINT; returns 0 after a clean shutdown.

    `serve(host="127.0.0.1", port=8123, zenoh_listen="tcp/127.0.0.1:7448")`: `overrides` are
    Settings fields, applied over `settings` (default: from the environment).
    """
    settings = (settings or Settings.from_env()).replace(**overrides)
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    app = create_app(settings)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        access_log=settings.access_log,
        lifespan="on",
        timeout_graceful_shutdown=3,
        http=type("HeaderTimeout", (HeaderTimeout,), {"timeout": settings.header_timeout_s}),
    )
    server = _Server(config, app)
    # uvicorn re-raises the stopping signal after its graceful shutdown: make that a no-op so
    # the process exits with 0 rather than dying of the signal.
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: None)
    server.run()
    return 0 if server.started else 1


def main(argv: list[str] | None = None) -> int:
    try:
        settings = settings_from_args(argv)
    except SystemExit as exc:  # a bad value: one line naming the flag and the variable
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
            return 2
        raise
    return serve(settings)


if __name__ == "__main__":
    sys.exit(main())
