"""The service's exceptions, and the one place that maps them (and the planner's) to HTTP codes.

    ServiceError                 base; `status` is the HTTP code, `field` names the culprit
    ├── InvalidInput     422     malformed or out-of-range input (pydantic or the planner)
    ├── NotFound         404     unknown (or expired) session
    ├── Conflict         409     an observation not newer than the session's last one,
    │                            or a Zenoh session id that is taken
    ├── PayloadTooLarge  413     a body over the size limit
    └── Unavailable      503     the session table is full, or the service is stopping

The Zenoh node sends the same documents as error replies, with the same `status`.
"""

from __future__ import annotations

from typing import Any

from planner import ConfigError, HopeplanError


class ServiceError(Exception):
    status = 500
    retry_after: float | None = None  # [s] when to try again, for errors that know (503)

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def to_dict(self) -> dict[str, Any]:
        """The error document: `detail` is one line naming the field."""
        return {
            "status": self.status,
            "detail": f"{self.field}: {self.message}",
            "field": self.field,
            "errors": [{"field": self.field, "message": self.message}],
        }


class InvalidInput(ServiceError):
    status = 422

    def __init__(
        self, field: str, message: str, errors: list[dict[str, str]] | None = None
    ) -> None:
        super().__init__(field, message)
        self.errors = errors or [{"field": field, "message": message}]

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "errors": self.errors}


class NotFound(ServiceError):
    status = 404


class Conflict(ServiceError):
    status = 409


class PayloadTooLarge(ServiceError):
    status = 413


class Unavailable(ServiceError):
    """503; `retry_after` [s], if given, is sent as `Retry-After` (REST) and in the document."""

    status = 503

    def __init__(self, field: str, message: str, retry_after: float | None = None) -> None:
        super().__init__(field, message)
        self.retry_after = retry_after

    def to_dict(self) -> dict[str, Any]:
        doc = super().to_dict()
        if self.retry_after is not None:
            doc["retry_after"] = self.retry_after
        return doc


def from_planner(exc: HopeplanError, prefix: str = "") -> ServiceError:
    """A planner exception raised while converting input, as a service error."""
    if isinstance(exc, ConfigError):
        field = exc.field if not prefix or exc.field.startswith(prefix) else prefix + exc.field
        return InvalidInput(field, exc.reason)
    return InvalidInput(prefix.rstrip(".") or "body", str(exc))


def from_validation(errors: list[Any]) -> InvalidInput:
    """Pydantic errors as one InvalidInput, never echoing the offending input back.

    `errors` are pydantic's error dicts (`loc`, `msg`, `type`); `loc` starts with `body` for
    FastAPI requests, which is dropped; union tags are dropped as well.
    """
    out = []
    for err in errors:
        loc = [str(x) for x in err.get("loc", ())]
        if loc[:1] == ["body"]:
            loc = loc[1:]
        loc = [
            x
            for i, x in enumerate(loc)
            if not (i > 0 and loc[i - 1] == "visibility" and x in VISIBILITY_KINDS)
        ]
        if err.get("type") in ("visibility_kind", "union_tag_invalid", "union_tag_not_found"):
            loc.append("kind")
        field = ".".join(loc) or "body"
        message = str(err.get("msg", "is invalid")).removeprefix("Value error, ")
        out.append({"field": field, "message": message})
    if not out:
        out = [{"field": "body", "message": "is invalid"}]
    return InvalidInput(out[0]["field"], out[0]["message"], out)


VISIBILITY_KINDS = ("crest", "range", "table", "observed")
