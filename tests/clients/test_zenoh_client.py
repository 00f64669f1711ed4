"""The Zenoh client's errors without a service: a query that cannot be sent."""

from __future__ import annotations

import pytest

from clients.rest import ServiceError, free_port
from clients.zenoh_client import ZenohClient


@pytest.mark.parametrize("call", ["plan", "request"])
def test_a_query_that_cannot_be_sent_raises_service_error_with_status_0(call):
    # Both query paths (the stateless plan's querier and plain gets) map Zenoh's own error.
    client = ZenohClient(f"tcp/127.0.0.1:{free_port()}", timeout=1.0)
    client.close()
    with pytest.raises(ServiceError) as err:
        if call == "plan":
            client.plan({"t": 0.0, "ego": {"p": 0.0, "v": 1.0}})
        else:
            client.request("hopeplan/v1/sessions/abc")
    assert err.value.status == 0 and err.value.field == "zenoh"
