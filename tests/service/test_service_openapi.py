"""The OpenAPI document is the contract: schemathesis, with every check on, finds nothing.

The run starts its own service (capacity refusals are correct 503s, tested in
test_service_process.py; here they would only hide the contract, so admission admits every
session). Bodies schemathesis generates as valid obey the rules the schema cannot state
(`openapi_rules.py`); the tests below hold that the service refuses each of those rules with a
422 naming the field, and accepts the repaired body.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from clients.testing import start_service
from tests.service.openapi_rules import follow_rules

HERE = Path(__file__).parent
ROOT = HERE.parents[1]
# Bounded: examples per operation and phase, one seed (a failure reproduces with it).
EXAMPLES = int(os.environ.get("HOPEPLAN_SCHEMATHESIS_EXAMPLES", "40"))
SEED = int(os.environ.get("HOPEPLAN_SCHEMATHESIS_SEED", "1218"))
# What the service's log must never show, whatever the input.
LOG_DEFECTS = re.compile(r"Traceback|Warning:|\bERROR\b|CRITICAL")


def schemathesis_command() -> list[str]:
    exe = shutil.which("schemathesis", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "schemathesis.cli"]


def test_schemathesis_with_every_check_finds_nothing(tmp_path: Path) -> None:
    args = ["--admit-utilisation", "0", "--max-sessions", "100000", "--workers", "2"]
    with start_service(args, zenoh=False) as svc:
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "SCHEMATHESIS_HOOKS": str(HERE / "schemathesis_hooks.py"),
            "NO_COLOR": "1",
        }
        run = subprocess.run(
            [
                *schemathesis_command(),
                "--config-file",
                str(HERE / "schemathesis.toml"),
                "run",
                f"{svc.url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                str(EXAMPLES),
                "--seed",
                str(SEED),
                "--request-timeout",
                "60",
            ],
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp_path,  # its own cache of findings (.schemathesis/) stays out of the tree
            timeout=900,
        )
        log = svc.log()
    report = run.stdout + run.stderr
    assert run.returncode == 0, report[-6000:]
    assert "No issues found" in report, report[-6000:]
    for phase in ("Coverage", "Fuzzing", "Stateful"):
        assert re.search(rf"✅\s+{phase}", report), f"{phase} did not run:\n{report[-3000:]}"
    defects = [line for line in log.splitlines() if LOG_DEFECTS.search(line)]
    assert not defects, "\n".join(defects[:20])


OBS: dict[str, Any] = {"t": 0.0, "ego": {"p": 10.0, "v": 12.0}, "fov_end": 60.0}
CREST = {"kind": "crest", "r_max": 50.0, "r_crest": 15.0, "p_crest": 50.0}


def plan(**fields: Any) -> dict[str, Any]:
    body: dict[str, Any] = {"observation": copy.deepcopy(OBS), "smoothing": False}
    body.update(fields)
    return body


def with_obs(**fields: Any) -> dict[str, Any]:
    return plan(observation={**copy.deepcopy(OBS), **fields})


LEFT: dict[str, Any] = {
    "id": "left",
    "zone": [60.0, 63.5],
    "width": 7.0,
    "v_max": 14.0,
    "visibility": {"kind": "table", "points": [[0.0, 5.0], [50.0, 60.0]]},
}


def crossing(**fields: Any) -> dict[str, Any]:
    return {**copy.deepcopy(LEFT), **fields}


def seen(cid: str = "left", *vehicles: str) -> dict[str, Any]:
    """What an observation shows of crossing `cid`: vehicles of these ids, far up its road."""
    return {
        "id": cid,
        "vehicles": [{"id": v, "d": 80.0 + k, "v": 10.0} for k, v in enumerate(vehicles)],
    }


def crossing_plan(crossings: list[dict[str, Any]], *shown: dict[str, Any]) -> dict[str, Any]:
    body = with_obs(crossings=list(shown))
    body["crossings"] = crossings
    return body


# (path, a schema-valid body that breaks one rule, the field the 422 names)
BROKEN_RULES = [
    ("/v1/plan", plan(config={"v_des": 20.0, "ego_limits": {"v_max": 15.0}}), "config.v_des"),
    ("/v1/plan", plan(config={"t_p": 0.5, "horizon": 0.4}), "config.horizon"),
    ("/v1/plan", plan(config={"t_p": 0.2, "dt_out": 0.03}), "config.dt_out"),
    ("/v1/plan", plan(config={"t_p": 0.2, "dt_out": 0.3}), "config.dt_out"),
    ("/v1/plan", plan(config={"t_p": 0.2, "qp_dt": 0.15}), "config.qp_dt"),
    ("/v1/plan", plan(config={"horizon": 30.0, "dt_out": 0.004}), "config.dt_out"),
    ("/v1/plan", plan(config={"horizon": 30.0, "qp_dt": 0.02}), "config.qp_dt"),
    ("/v1/plan", plan(config={"levels": 8, "bins": 64, "samples": 512}), "config.samples"),
    ("/v1/plan", plan(visibility={**CREST, "r_crest": 60.0}), "visibility.r_crest"),
    (
        "/v1/plan",
        plan(visibility={"kind": "table", "points": [[0, 50], [40, 70], [40, 80]]}),
        "visibility.points.2.0",
    ),
    (
        "/v1/plan",
        plan(visibility={"kind": "table", "points": [[0, 50], [40, 30]]}),
        "visibility.points.1",
    ),
    ("/v1/plan", with_obs(fov_end=5.0), "observation.fov_end"),
    ("/v1/plan", with_obs(fov_end=None), "observation.fov_end"),
    (
        "/v1/plan",
        with_obs(vehicles=[{"id": "a", "p": 30.0, "v": 5.0}, {"id": "a", "p": 40.0, "v": 5.0}]),
        "observation.vehicles",
    ),
    ("/v1/plan", plan(hidden_lower=5.0), "hidden_lower"),
    ("/v1/sessions", {"config": {"v_des": 20.0, "ego_limits": {"v_max": 15.0}}}, "config.v_des"),
    ("/v1/sessions", {"visibility": {**CREST, "r_crest": 60.0}}, "visibility.r_crest"),
    ("/v1/sessions/{id}/plan", {**OBS, "fov_end": 5.0}, "fov_end"),
    ("/v1/sessions/{id}/plan", {**OBS, "fov_end": None}, "fov_end"),
    # crossings
    ("/v1/plan", crossing_plan([crossing(zone=[63.5, 60.0])]), "crossings.0.zone"),
    ("/v1/plan", crossing_plan([crossing(zone=[60.0, 60.0])]), "crossings.0.zone"),
    (
        "/v1/plan",
        crossing_plan(
            [crossing(visibility={"kind": "table", "points": [[0, 5], [50, 60], [50, 70]]})]
        ),
        "crossings.0.visibility.points.2.0",
    ),
    (
        "/v1/plan",
        crossing_plan([crossing(visibility={"kind": "table", "points": [[50, 60], [0, 5]]})]),
        "crossings.0.visibility.points.1.0",
    ),
    ("/v1/plan", crossing_plan([crossing(), crossing(zone=[70.0, 73.5])]), "crossings"),
    ("/v1/plan", crossing_plan([crossing()], seen("right")), "observation.crossings.0.id"),
    ("/v1/plan", crossing_plan([], seen("left")), "observation.crossings.0.id"),
    ("/v1/plan", crossing_plan([crossing()], seen(), seen()), "observation.crossings"),
    (
        "/v1/plan",
        crossing_plan([crossing()], seen("left", "c1", "c1")),
        "observation.crossings.0.vehicles",
    ),
    ("/v1/sessions", {"crossings": [crossing(zone=[63.5, 60.0])]}, "crossings.0.zone"),
    (
        "/v1/sessions",
        {"crossings": [crossing(visibility={"kind": "table", "points": [[50, 60], [0, 5]]})]},
        "crossings.0.visibility.points.1.0",
    ),
    ("/v1/sessions", {"crossings": [crossing(), crossing(zone=[70.0, 73.5])]}, "crossings"),
]

# A session's plan and the crossings of its session: (the session's crossings, a schema-valid
# observation that breaks a rule, the field the 422 names)
BROKEN_SESSION_RULES = [
    ([LEFT], {**OBS, "crossings": [seen("right")]}, "crossings.0.id"),
    ([], {**OBS, "crossings": [seen("left")]}, "crossings.0.id"),
    ([LEFT], {**OBS, "crossings": [seen(), seen()]}, "crossings"),
    ([LEFT], {**OBS, "crossings": [seen("left", "c1", "c1")]}, "crossings.0.vehicles"),
    (
        [LEFT, crossing(id="right", zone=[63.5, 67.0])],
        {**OBS, "crossings": [seen(), seen()]},
        "crossings",
    ),
]


@pytest.fixture(scope="module")
def http(service) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=service.url, timeout=30.0) as client:
        yield client


def send(
    http: httpx.Client, path: str, body: Any, crossings: list[dict[str, Any]] | None = None
) -> httpx.Response:
    """POST `body` lock-step; a session's plan goes to a session of its own (no visibility
    model: fov_end comes with each plan; these `crossings`), deleted after."""
    if isinstance(body, dict) and path in ("/v1/plan", "/v1/sessions"):
        body = {"deadline_ms": None, **body}
    sid = None
    if "{id}" in path:
        created = http.post(
            "/v1/sessions",
            json={
                "config": {"levels": 3},
                "smoothing": False,
                "deadline_ms": None,
                "crossings": crossings or [],
            },
        )
        assert created.status_code == 201, created.text
        sid = created.json()["id"]
        path = path.replace("{id}", sid)
    r = http.post(path, content=json.dumps(body), headers={"content-type": "application/json"})
    if path == "/v1/sessions" and r.status_code == 201:
        sid = r.json()["id"]
    if sid is not None:
        assert http.delete(f"/v1/sessions/{sid}").status_code == 204
    return r


@pytest.mark.parametrize(("path", "body", "field"), BROKEN_RULES)
def test_each_rule_the_schema_cannot_state_is_refused_by_name_and_repaired(
    http: httpx.Client, path: str, body: dict[str, Any], field: str
) -> None:
    refused = send(http, path, body)
    assert refused.status_code == 422, refused.text
    assert refused.json()["field"] == field, refused.text
    repaired = follow_rules(path, copy.deepcopy(body))
    assert repaired != body
    accepted = send(http, path, repaired)
    assert accepted.status_code in (200, 201), accepted.text


@pytest.mark.parametrize(("crossings", "body", "field"), BROKEN_SESSION_RULES)
def test_each_rule_of_a_sessions_crossings_is_refused_by_name_and_repaired(
    http: httpx.Client, crossings: list[dict[str, Any]], body: dict[str, Any], field: str
) -> None:
    path = "/v1/sessions/{id}/plan"
    refused = send(http, path, body, crossings)
    assert refused.status_code == 422, refused.text
    assert refused.json()["field"] == field, refused.text
    repaired = follow_rules(path, copy.deepcopy(body), [c["id"] for c in crossings])
    assert repaired != body
    accepted = send(http, path, repaired, crossings)
    assert accepted.status_code == 200, accepted.text


def test_the_rules_leave_a_body_that_obeys_them_alone() -> None:
    body = plan(
        config={"t_p": 0.2, "horizon": 0.3, "dt_out": 0.05, "qp_dt": 0.1, "v_des": 10.0},
        visibility={"kind": "table", "points": [[0, 50], [40, 70]]},
    )
    assert follow_rules("/v1/plan", copy.deepcopy(body)) == body
    right = crossing(id="right", zone=[63.5, 67.0])
    body = crossing_plan([crossing(), right], seen("right", "c1", "c2"), seen("left"))
    assert follow_rules("/v1/plan", copy.deepcopy(body)) == body
    obs = {**OBS, "crossings": [seen("right", "c1")]}
    assert follow_rules("/v1/sessions/{id}/plan", copy.deepcopy(obs), ["left", "right"]) == obs


@pytest.mark.parametrize(("name", "count"), [("levels", 3.0), ("samples", 128.0)])
def test_a_whole_number_written_with_a_point_is_a_count(
    http: httpx.Client, name: str, count: float
) -> None:
    """JSON (and JSON Schema's `integer`) does not tell 3 from 3.0; 3.5 stays refused."""
    ok = send(http, "/v1/plan", plan(config={name: count}))
    assert ok.status_code == 200, ok.text
    refused = send(http, "/v1/plan", plan(config={name: count + 0.5}))
    assert refused.status_code == 422
    assert refused.json()["field"] == f"config.{name}"
