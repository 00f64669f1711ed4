"""`hopeplan serve`: REST and Zenoh in one process; SIGTERM or SIGINT stop it cleanly.

    python -m service.main [--host 127.0.0.1] [--port 8000] [--zenoh-listen tcp/127.0.0.1:7447]

Every flag defaults to its `HOPEPLAN_*` environment variable, else to `Settings`' default.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from dataclasses import fields, replace
from typing import Any

import uvicorn

from service.app import create_app
from service.settings import Settings


def parser(defaults: Settings) -> argparse.ArgumentParser:
    names = ", ".join(f"HOPEPLAN_{f.name.upper()}" for f in fields(Settings))
    ap = argparse.ArgumentParser(
        prog="hopeplan serve", description=__doc__.splitlines()[0],
        epilog=f"Environment variables set the same settings (flags win): {names}.")
    ap.add_argument("--host", default=defaults.host, help="HTTP address (default %(default)s)")
    ap.add_argument("--port", type=int, default=defaults.port,
                    help="HTTP port (default %(default)s)")
    ap.add_argument("--zenoh-listen", default=defaults.zenoh_listen,
                    help="Zenoh endpoint to listen on; 'none' for no Zenoh node "
                         "(default %(default)s)")
    ap.add_argument("--zenoh-connect", default=defaults.zenoh_connect,
                    help="comma-separated Zenoh endpoints to connect to as well")
    ap.add_argument("--zenoh-prefix", default=defaults.zenoh_prefix,
                    help="key expression prefix (default %(default)s)")
    ap.add_argument("--zenoh-multicast", action=argparse.BooleanOptionalAction,
                    default=defaults.zenoh_multicast, help="multicast scouting (default off)")
    ap.add_argument("--workers", type=int, default=defaults.workers,
                    help="planning worker processes; 0 plans in this process "
                         "(default %(default)s)")
    ap.add_argument("--worker-niceness", type=int, default=defaults.worker_niceness,
                    help="how much lower the workers' CPU priority is (default %(default)s)")
    ap.add_argument("--deadline-ms", type=float, default=defaults.deadline_ms,
                    help="a plan later than this is replaced by braking (default %(default)s)")
    ap.add_argument("--max-sessions", type=int, default=defaults.max_sessions)
    ap.add_argument("--session-ttl", type=float, default=defaults.session_ttl_s,
                    help="seconds a session lives after its last use (default %(default)s)")
    ap.add_argument("--max-body-bytes", type=int, default=defaults.max_body_bytes)
    ap.add_argument("--log-level", default=defaults.log_level,
                    choices=["critical", "error", "warning", "info", "debug"])
    ap.add_argument("--access-log", action=argparse.BooleanOptionalAction,
                    default=defaults.access_log)
    return ap


def settings_from_args(argv: list[str] | None = None) -> Settings:
    base = Settings.from_env()
    ns = parser(base).parse_args(argv)
    try:
        return replace(base, host=ns.host, port=ns.port, zenoh_listen=ns.zenoh_listen,
                       zenoh_connect=ns.zenoh_connect, zenoh_prefix=ns.zenoh_prefix,
                       zenoh_multicast=ns.zenoh_multicast, workers=ns.workers,
                       worker_niceness=ns.worker_niceness,
                       deadline_ms=ns.deadline_ms, max_sessions=ns.max_sessions,
                       session_ttl_s=ns.session_ttl, max_body_bytes=ns.max_body_bytes,
                       log_level=ns.log_level, access_log=ns.access_log)
    except ValueError as exc:
        raise SystemExit(f"hopeplan serve: {exc}") from None


def serve(settings: Settings | None = None, **overrides: Any) -> int:
    """Run until SIGTERM/SIGINT; returns 0 after a clean shutdown.

    `serve(host="127.0.0.1", port=8123, zenoh_listen="tcp/127.0.0.1:7448")`: `overrides` are
    Settings fields, applied over `settings` (default: from the environment).
    """
    settings = replace(settings or Settings.from_env(), **overrides)
    logging.basicConfig(level=settings.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port,
                            log_level=settings.log_level, access_log=settings.access_log,
                            lifespan="on", timeout_graceful_shutdown=3)
    server = uvicorn.Server(config)
    # uvicorn re-raises the stopping signal after its graceful shutdown: make that a no-op so
    # the process exits with 0 rather than dying of the signal.
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: None)
    server.run()
    return 0 if server.started else 1


def main(argv: list[str] | None = None) -> int:
    try:
        settings = settings_from_args(argv)
    except ValueError as exc:  # bad environment variable
        print(f"hopeplan serve: {exc}", file=sys.stderr)
        return 2
    return serve(settings)


if __name__ == "__main__":
    sys.exit(main())
