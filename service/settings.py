"""The service's settings, one model: its defaults, overridden by `HOPEPLAN_*` environment
variables, overridden by `hopeplan serve` flags. The flags are made from the model's fields
(`--deadline-ms` for `deadline_ms`, help from the field's description), so the three names of
a setting cannot drift apart; an invalid value is refused naming the flag and the variable.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

ENV_PREFIX = "HOPEPLAN_"
_NO_ENV = "__HOPEPLAN_NO_ENVIRONMENT__"  # an env_prefix that no variable has


def _default_workers() -> int:
    """One planning worker per core this process may use, at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(cores or 1, 4))


class Settings(BaseSettings):
    """Everything `hopeplan serve` can be told."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, frozen=True, extra="forbid", validate_default=True
    )

    host: str = Field("127.0.0.1", description="HTTP address")
    port: int = Field(8000, ge=0, le=65535, description="HTTP port")
    zenoh_listen: str = Field(
        "tcp/127.0.0.1:7447", description="Zenoh endpoint to listen on; 'none' for no Zenoh node"
    )
    zenoh_connect: str = Field(
        "", description="comma-separated Zenoh endpoints to connect to as well"
    )
    zenoh_prefix: str = Field("hopeplan", min_length=1, description="key expression prefix")
    zenoh_multicast: bool = Field(False, description="multicast scouting")
    workers: int = Field(
        default_factory=_default_workers,
        ge=0,
        le=64,
        description="planning worker processes; 0 plans in this process "
        "(the transports then wait while a plan runs)",
    )
    worker_niceness: int = Field(
        5, ge=0, le=19, description="how much lower the workers' CPU priority is"
    )
    deadline_ms: float = Field(
        200.0,
        gt=0.0,
        le=600_000.0,
        description="a plan later than this is replaced by braking "
        "(a session or plan may set its own)",
    )
    session_setup_s: float = Field(
        10.0,
        gt=0.0,
        le=600.0,
        description="seconds a session's planner may take to be set up on its worker; "
        "later: 503, the session is not made",
    )
    admit_utilisation: float = Field(
        0.7,
        ge=0.0,
        le=4.0,
        description="real-time sessions are admitted while their plans (at one per cycle, "
        "at the measured cost) take at most this share of the workers' time; more: 503 with "
        "Retry-After (0: admit every session)",
    )
    max_sessions: int = Field(256, ge=1, description="sessions held at most")
    session_ttl_s: float = Field(
        600.0, gt=0.0, description="seconds a session lives after its last use"
    )
    max_body_bytes: int = Field(256 * 1024, ge=1024, description="largest request body")
    header_timeout_s: float = Field(
        10.0,
        gt=0.0,
        le=600.0,
        description="seconds a client may take from a request's first byte to the end of its "
        "headers (and a new connection to its first byte); later: the connection is closed",
    )
    body_timeout_s: float = Field(
        10.0,
        gt=0.0,
        le=600.0,
        description="seconds a client may take for each part of a request body; later: 408",
    )
    log_level: str = Field(
        "info",
        pattern="^(critical|error|warning|info|debug)$",
        description="one of critical, error, warning, info, debug",
    )
    access_log: bool = Field(False, description="log every HTTP request")

    @field_validator("zenoh_prefix")
    @classmethod
    def _plain_key(cls, value: str) -> str:
        if value.strip("/") != value or any(c in value for c in "*$?#"):
            raise ValueError(f"not a plain key expression: {value!r}")
        return value

    @property
    def zenoh_enabled(self) -> bool:
        return self.zenoh_listen.lower() not in ("", "none", "off")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> Settings:
        """Defaults, then `HOPEPLAN_<FIELD>` variables of `env` (default: the process's), then
        `overrides`; a bad value raises ValueError naming the variable (or the field)."""
        try:
            if env is None:
                return cls(**overrides)
            values = {
                name: env[f"{ENV_PREFIX}{name.upper()}"]
                for name in cls.model_fields
                if f"{ENV_PREFIX}{name.upper()}" in env
            }
            # From `env` alone: a prefix no variable has keeps the process's out.
            return cls(_env_prefix=_NO_ENV, **{**values, **overrides})
        except ValidationError as exc:
            raise ValueError(describe(exc)) from None

    def replace(self, **changes: Any) -> Settings:
        """A copy with `changes` (validated like the rest)."""
        try:
            return type(self)(_env_prefix=_NO_ENV, **{**self.model_dump(), **changes})
        except ValidationError as exc:
            raise ValueError(describe(exc)) from None


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def describe(exc: ValidationError) -> str:
    """One line naming each bad setting by its flag and its variable."""
    parts = []
    for err in exc.errors():
        name = str(err["loc"][0]) if err["loc"] else "settings"
        where = (
            f"{flag(name)} / {ENV_PREFIX}{name.upper()}" if name in Settings.model_fields else name
        )
        parts.append(f"{where}: {str(err['msg']).removeprefix('Value error, ')}")
    return "; ".join(parts)


# Old spellings of flags, still understood.
ALIASES = {"session_ttl_s": ["--session-ttl"]}


def parser(
    defaults: Settings, prog: str = "hopeplan serve", description: str = ""
) -> argparse.ArgumentParser:
    """The flags of every setting, each defaulting to `defaults` (the environment's)."""
    names = ", ".join(f"{ENV_PREFIX}{n.upper()}" for n in Settings.model_fields)
    ap = argparse.ArgumentParser(
        prog=prog,
        description=description,
        epilog=f"Environment variables set the same settings (flags win): {names}.",
    )
    for name, info in Settings.model_fields.items():
        current = getattr(defaults, name)
        help_text = f"{info.description} (default {current if current != '' else 'none'})"
        opts = [flag(name), *ALIASES.get(name, [])]
        if info.annotation is bool:
            ap.add_argument(
                *opts,
                dest=name,
                action=argparse.BooleanOptionalAction,
                default=argparse.SUPPRESS,
                help=help_text,
            )
        else:
            ap.add_argument(
                *opts, dest=name, default=argparse.SUPPRESS, help=help_text, metavar=name.upper()
            )
    return ap


def from_args(argv: Sequence[str] | None = None, description: str = "") -> Settings:
    """Defaults, then the environment, then the flags of `argv`; SystemExit with one line
    naming the flag and the variable for a bad value."""
    try:
        base = Settings.from_env()
    except ValueError as exc:
        raise SystemExit(f"hopeplan serve: {exc}") from None
    given = vars(parser(base, description=description).parse_args(argv))
    try:
        return base.replace(**given)
    except ValueError as exc:
        raise SystemExit(f"hopeplan serve: {exc}") from None
