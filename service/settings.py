"""The service's settings: defaults, overridden by `HOPEPLAN_*` environment variables, then by
command-line flags (`service.main`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any


def _default_workers() -> int:
    """One planning worker per core this process may use, at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(cores or 1, 4))


@dataclass(frozen=True, slots=True)
class Settings:
    """Everything `hopeplan serve` can be told.

    `zenoh_listen` empty: no Zenoh node. `workers` 0: plan in threads of the service's own
    process (the transports then wait for the GIL while a plan runs).
    """

    host: str = "127.0.0.1"
    port: int = 8000
    zenoh_listen: str = "tcp/127.0.0.1:7447"
    zenoh_connect: str = ""
    zenoh_prefix: str = "hopeplan"
    zenoh_multicast: bool = False
    workers: int = field(default_factory=_default_workers)
    worker_niceness: int = 5
    deadline_ms: float = 200.0
    max_sessions: int = 256
    session_ttl_s: float = 600.0
    max_body_bytes: int = 256 * 1024
    log_level: str = "info"
    access_log: bool = False

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: must be in [0, 65535], got {self.port}")
        if not 0 <= self.workers <= 64:
            raise ValueError(f"workers: must be in [0, 64], got {self.workers}")
        if not 0 <= self.worker_niceness <= 19:
            raise ValueError(f"worker_niceness: must be in [0, 19], got {self.worker_niceness}")
        if not 0.0 < self.deadline_ms <= 600_000:
            raise ValueError(f"deadline_ms: must be in (0, 600000], got {self.deadline_ms}")
        if self.max_sessions < 1:
            raise ValueError(f"max_sessions: must be ≥ 1, got {self.max_sessions}")
        if not self.session_ttl_s > 0:
            raise ValueError(f"session_ttl_s: must be > 0, got {self.session_ttl_s}")
        if self.max_body_bytes < 1024:
            raise ValueError(f"max_body_bytes: must be ≥ 1024, got {self.max_body_bytes}")
        if not self.zenoh_prefix or self.zenoh_prefix.strip("/") != self.zenoh_prefix \
                or any(c in self.zenoh_prefix for c in "*$?#"):
            raise ValueError(f"zenoh_prefix: not a plain key expression: {self.zenoh_prefix!r}")

    @property
    def zenoh_enabled(self) -> bool:
        return self.zenoh_listen.lower() not in ("", "none", "off")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> Settings:
        """Defaults, then `HOPEPLAN_<FIELD>` variables (e.g. HOPEPLAN_DEADLINE_MS=150), then
        `overrides`."""
        env = os.environ if env is None else env
        values: dict[str, Any] = {}
        base = cls()
        for f in fields(cls):
            raw = env.get(f"HOPEPLAN_{f.name.upper()}")
            if raw is None:
                continue
            values[f.name] = parse(f.name, raw, type(getattr(base, f.name)))
        return replace(base, **values, **overrides)


def parse(name: str, raw: str, kind: type) -> Any:
    try:
        if kind is bool:
            low = raw.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(raw)
        return kind(raw)
    except ValueError:
        raise ValueError(f"HOPEPLAN_{name.upper()}: not a valid {kind.__name__}: {raw!r}") \
            from None
