"""What the clients put on the wire: strict JSON, and the marker of a service default."""

from __future__ import annotations

import json
from typing import Any

Doc = dict[str, Any]

SERVICE_DEADLINE = "service"  # a request's deadline_ms left out: the service's own applies


def encode(doc: Any) -> bytes:
    """Strict JSON: NaN or infinity raise ValueError here rather than reach the service."""
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
