"""The clients' exception: what a service refused, or that it did not answer.

It needs nothing beyond the standard library, so that everything that may meet it (the command
line among them) can be imported without the clients' own dependencies.
"""

from __future__ import annotations

from typing import Any


class ServiceError(Exception):
    """The service refused a request: `status` (HTTP code; 0 when there was no answer at all),
    `field`, `detail`, `body`."""

    def __init__(self, status: int, detail: str, field: str = "", body: Any = None) -> None:
        super().__init__(f"{status}: {detail}")
        self.status = status
        self.detail = detail
        self.field = field
        self.body = body

    @classmethod
    def from_body(cls, status: int, body: Any) -> ServiceError:
        if isinstance(body, dict):
            return cls(status, str(body.get("detail", body)), str(body.get("field", "")), body)
        return cls(status, str(body), "", body)
