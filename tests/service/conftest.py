"""One planning service for the whole test session, on free loopback ports, started with the
exact command of the Docker image — or, with HOPEPLAN_URL (and HOPEPLAN_ZENOH) set, the
already running service they point at."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from clients.client.rest import RestClient
from clients.client.zenoh_client import ZenohClient
from clients.testing import start_service


@dataclass(frozen=True)
class Endpoints:
    url: str
    zenoh: str
    prefix: str = "hopeplan"


@pytest.fixture(scope="session")
def service() -> Iterator[Endpoints]:
    url = os.environ.get("HOPEPLAN_URL")
    if url:
        yield Endpoints(
            url.rstrip("/"),
            os.environ.get("HOPEPLAN_ZENOH", ""),
            os.environ.get("HOPEPLAN_ZENOH_PREFIX", "hopeplan"),
        )
        return
    with start_service() as svc:
        yield Endpoints(svc.url, svc.zenoh, svc.prefix)
    assert svc.exit_code == 0, svc.log()


@pytest.fixture(scope="session")
def rest(service: Endpoints) -> Iterator[RestClient]:
    with RestClient(service.url) as client:
        yield client


@pytest.fixture(scope="session")
def zclient(service: Endpoints) -> Iterator[ZenohClient]:
    if not service.zenoh:
        pytest.skip("no Zenoh endpoint (HOPEPLAN_ZENOH) given")
    with ZenohClient(service.zenoh, service.prefix) as client:
        yield client
