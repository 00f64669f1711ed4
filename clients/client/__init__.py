"""Clients of a running `hopeplan serve`: REST and Zenoh, and the simulator's transports to it.

    from clients.client import RestClient, ZenohClient

Nothing here needs the service installed (`pip install 'hopeplan[client]'`). The names below
are imported when first used, so that `clients.client.errors` (standard library only) can be
imported without the clients' own dependencies.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "ServiceError": "clients.client.errors",
    "RestClient": "clients.client.rest",
    "RestTransport": "clients.client.transport",
    "ServiceSession": "clients.client.transport",
    "ServiceTransport": "clients.client.transport",
    "ZenohTransport": "clients.client.transport",
    "SERVICE_DEADLINE": "clients.client.wire",
    "PlanStream": "clients.client.zenoh_client",
    "Subscription": "clients.client.zenoh_client",
    "ZenohClient": "clients.client.zenoh_client",
    "open_peer": "clients.client.zenoh_client",
    "wait_alive": "clients.client.zenoh_client",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)
