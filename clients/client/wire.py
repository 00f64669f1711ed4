"""What the clients put on the wire: strict JSON, and the marker of a service default."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

Doc = dict[str, Any]

SERVICE_DEADLINE = "service"  # a request's deadline_ms left out: the service's own applies


def encode(doc: Any) -> bytes:
    """Strict JSON: NaN or infinity raise ValueError here rather than reach the service."""
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()


def plan_body(
    observation: Doc,
    planner: str,
    config: Doc | None,
    visibility: Doc | None,
    hidden_lower: float | None,
    smoothing: bool,
    deadline_ms: float | str | None,
    crossings: Sequence[Doc] = (),
) -> Doc:
    """A stateless plan request (docs/CONTRACTS.md): what is left out takes the service's."""
    body: Doc = {
        "planner": planner,
        "config": config or {},
        "observation": observation,
        "hidden_lower": hidden_lower,
        "smoothing": smoothing,
    }
    return _options(body, visibility, deadline_ms, crossings)


def session_body(
    planner: str,
    config: Doc | None,
    visibility: Doc | None,
    smoothing: bool,
    deadline_ms: float | str | None,
    entries: Sequence[float],
    crossings: Sequence[Doc] = (),
) -> Doc:
    """A session-create request (docs/CONTRACTS.md): what is left out takes the service's."""
    body: Doc = {"planner": planner, "config": config or {}, "smoothing": smoothing}
    if entries:
        body["entries"] = list(entries)
    return _options(body, visibility, deadline_ms, crossings)


def _options(
    body: Doc, visibility: Doc | None, deadline_ms: float | str | None, crossings: Sequence[Doc]
) -> Doc:
    if visibility is not None:
        body["visibility"] = visibility
    if crossings:
        body["crossings"] = list(crossings)
    if deadline_ms != SERVICE_DEADLINE:
        body["deadline_ms"] = deadline_ms
    return body
