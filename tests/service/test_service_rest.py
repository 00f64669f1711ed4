"""The REST API against a running service: status codes and bodies."""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

import planner
from clients.client.errors import ServiceError
from clients.client.rest import RestClient
from planner import EgoState, Observation, Planner, PlannerConfig, PlanningSession, VehicleObs
from planner.margins import POSITION_SLACK
from planner.visibility import PAPER_CREST
from tests.service import crossing_cases
from tests.service.crossing_cases import APPROACH, CROSSINGS, crossing_obs

OBS: dict[str, Any] = {
    "t": 1.2,
    "ego": {"p": 16.8, "v": 13.9, "a": -0.4},
    "vehicles": [{"id": "car-7", "p": 41.0, "v": 9.5}],
    "fov_end": 50.0,
}
JSON_HEADERS = {"content-type": "application/json"}
CREST = PAPER_CREST.to_dict()


@pytest.fixture(scope="module")
def http(service) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=service.url, timeout=30.0) as client:
        yield client


def post(http: httpx.Client, path: str, body: Any) -> httpx.Response:
    """POST `body`; plans and sessions lock-step (`deadline_ms` null) unless it says
    otherwise, so that no test here depends on the machine's load."""
    if isinstance(body, dict) and path in ("/v1/plan", "/v1/sessions"):
        body = {"deadline_ms": None, **body}
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    return http.post(path, content=raw, headers=JSON_HEADERS)


def observation(doc: dict[str, Any]) -> Observation:
    return Observation(
        doc["t"],
        EgoState(**doc["ego"]),
        tuple(VehicleObs(**v) for v in doc.get("vehicles", [])),
        doc.get("fov_end"),
    )


def assert_error(r: httpx.Response, status: int, field: str) -> dict[str, Any]:
    assert r.status_code == status, r.text
    body = r.json()
    assert body["status"] == status
    assert body["field"] == field, body
    assert body["detail"].startswith(f"{field}: ")
    assert body["errors"][0]["field"] == field
    return body


# Service ----------------------------------------------------------------------------------


def test_healthz_reports_ok_and_the_version(http):
    r = http.get("/healthz")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "version": planner.__version__}


def test_defaults_are_the_planner_defaults(http):
    r = http.get("/v1/defaults")
    assert r.status_code == 200
    assert r.json() == PlannerConfig().to_dict()


def test_api_is_documented(http):
    assert http.get("/docs").status_code == 200
    spec = http.get("/openapi.json").json()
    for path in (
        "/healthz",
        "/v1/defaults",
        "/v1/plan",
        "/v1/sessions",
        "/v1/sessions/{id}",
        "/v1/sessions/{id}/plan",
    ):
        assert path in spec["paths"], path
    assert spec["paths"]["/v1/plan"]["post"]["responses"]["422"]
    body = spec["paths"]["/v1/plan"]["post"]["requestBody"]["content"]["application/json"]
    assert body["schema"] == {"$ref": "#/components/schemas/PlanRequest"}
    schemas = spec["components"]["schemas"]
    for name in (
        "PlanRequest",
        "SessionCreate",
        "ObservationIn",
        "ConfigIn",
        "CrestIn",
        "PlanOut",
        "ErrorOut",
    ):
        assert name in schemas, name
    assert "observation" in schemas["PlanRequest"]["required"]
    refs = json.dumps(spec)
    for ref in set(re.findall(r'"#/components/schemas/([^"]+)"', refs)):
        assert ref in schemas, ref


# Stateless plans --------------------------------------------------------------------------


def test_plan_equals_the_in_process_plan(http):
    r = post(
        http,
        "/v1/plan",
        {
            "planner": "contingency",
            "config": {},
            "observation": OBS,
            "hidden_lower": None,
            "smoothing": False,
        },
    )
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/json"
    got = r.json()
    want = Planner(smoothing=False).plan(observation(OBS)).to_dict()
    assert got["status"] == want["status"] == "nominal"
    assert got["t0"] == 1.2
    assert got["hidden"] == {"lower": 50.0, "tracked": [], "crossings": []}
    assert [lv["candidates"] for lv in got["stats"]["levels"]] == [
        lv["candidates"] for lv in want["stats"]["levels"]
    ]
    for k in ("t", "p", "v", "a", "j"):
        np.testing.assert_allclose(got["trajectory"][k], want["trajectory"][k], rtol=0, atol=1e-9)


def test_plan_trajectory_covers_the_horizon_from_t0(http):
    got = post(http, "/v1/plan", {"observation": OBS, "smoothing": False}).json()
    tr = got["trajectory"]
    assert tr["dt"] == 0.02
    assert tr["t"][0] == pytest.approx(1.2, abs=1e-12)
    assert tr["t"][-1] == pytest.approx(1.2 + 5.0, abs=1e-9)
    assert min(abs(t - (1.2 + 0.2)) for t in tr["t"]) < 1e-9
    assert tr["p"][0] == pytest.approx(16.8) and tr["v"][0] == pytest.approx(13.9)


def test_plan_uses_the_given_hidden_lower(http):
    got = post(
        http, "/v1/plan", {"observation": OBS, "hidden_lower": 44.0, "smoothing": False}
    ).json()
    assert got["hidden"] == {"lower": 44.0, "tracked": [], "crossings": []}


def test_plan_without_a_visibility_model_needs_the_views_end_and_invents_no_crest(http):
    obs = {"t": 0.0, "ego": {"p": 0.0, "v": 14.0}}
    assert_error(
        post(http, "/v1/plan", {"observation": obs, "smoothing": False}), 422, "observation.fov_end"
    )
    got = post(
        http, "/v1/plan", {"observation": {**obs, "fov_end": 40.0}, "smoothing": False}
    ).json()
    assert got["visibility"] == {"kind": "observed", "r": 40.0, "fov_end": 40.0}
    assert got["hidden"] == {"lower": 40.0, "tracked": [], "crossings": []}
    got = post(
        http,
        "/v1/plan",
        {"observation": obs, "smoothing": False, "visibility": {"kind": "range", "r": 30}},
    ).json()
    assert got["hidden"] == {"lower": 30.0, "tracked": [], "crossings": []}
    assert got["visibility"] == {"kind": "range", "r": 30.0, "fov_end": 30.0}
    got = post(
        http, "/v1/plan", {"observation": obs, "smoothing": False, "visibility": {"kind": "crest"}}
    ).json()
    assert got["hidden"] == {
        "lower": 50.0,
        "tracked": [],
        "crossings": [],
    }  # min(0 + r_max, p_crest)
    assert_error(
        post(http, "/v1/plan", {"observation": obs, "visibility": {"r": 30}}),
        422,
        "visibility.kind",
    )


def test_plan_with_no_surviving_branch_falls_back_to_braking(http):
    obs = {
        "t": 0.0,
        "ego": {"p": 0.0, "v": 14.0},
        "vehicles": [{"id": "wall", "p": 5.0, "v": 0.0}],
        "fov_end": 50.0,
    }
    got = post(http, "/v1/plan", {"observation": obs, "smoothing": False}).json()
    assert got["status"] == "fallback"
    assert got["reason"]
    assert got["trajectory"]["a"][0] == -5.0


# Bad input --------------------------------------------------------------------------------

BASE: dict[str, Any] = {"observation": OBS}


def with_(path: str, value: Any) -> dict[str, Any]:
    """BASE with `path` (dotted) set to `value` (or removed for `...`)."""
    doc = json.loads(json.dumps(BASE))
    *head, last = path.split(".")
    node = doc
    for key in head:
        node = node.setdefault(key, {}) if not key.isdigit() else node[int(key)]
    if value is ...:
        del node[last]
    elif last.isdigit():
        node[int(last)] = value
    else:
        node[last] = value
    return doc


BAD_PLANS = [
    # missing, unknown, wrong types
    ("observation", ..., "observation"),
    ("observation.ego.v", ..., "observation.ego.v"),
    ("observation.t", ..., "observation.t"),
    ("surprise", 1, "surprise"),
    ("config.surprise", 1, "config.surprise"),
    ("config.ego_limits.jerk", 1, "config.ego_limits.jerk"),
    ("visibility", {"kind": "crest", "height": 2}, "visibility.height"),
    ("observation.vehicles.0.colour", "red", "observation.vehicles.0.colour"),
    ("config.samples", "128", "config.samples"),
    ("config.levels", 2.5, "config.levels"),
    ("config.v_des", "fast", "config.v_des"),
    ("smoothing", "yes", "smoothing"),
    ("planner", "magic", "planner"),
    ("observation.vehicles", {"id": "x"}, "observation.vehicles"),
    ("observation.vehicles.0.id", "", "observation.vehicles.0.id"),
    ("config.ego_limits", None, "config.ego_limits"),
    ("visibility", {"kind": "fog"}, "visibility.kind"),
    ("visibility", {"kind": "table", "points": [[0, 1, 2]]}, "visibility.points.0"),
    # physical ranges
    ("observation.ego.v", -1.0, "observation.ego.v"),
    ("observation.ego.a", 100.0, "observation.ego.a"),
    ("observation.fov_end", 10.0, "observation.fov_end"),
    ("observation.vehicles.0.v", 250.0, "observation.vehicles.0.v"),
    ("config.v_des", 99.0, "config.v_des"),
    ("config.t_p", 0.0, "config.t_p"),
    ("config.ego_limits.a_min", 1.0, "config.ego_limits.a_min"),
    ("config.env_limits.v_max", -3.0, "config.env_limits.v_max"),
    ("visibility", {"kind": "crest", "r_max": 10, "r_crest": 20}, "visibility.r_crest"),
    ("visibility", {"kind": "table", "points": [[0, 10], [0, 20]]}, "visibility.points.1.0"),
    ("hidden_lower", "far", "hidden_lower"),
    ("hidden_lower", 5.0, "hidden_lower"),  # behind the ego front (ego.p = 16.8)
    ("hidden_lower", 1e308, "hidden_lower"),  # beyond every position the service takes
    # configurations that would make a plan enormous
    ("config.samples", 100_000, "config.samples"),
    ("config.bins", 10_000, "config.bins"),
    ("config.levels", 100, "config.levels"),
    ("config", {"levels": 8, "bins": 64, "samples": 512}, "config.samples"),
    ("config", {"horizon": 30.0, "t_p": 0.01, "dt_out": 0.001}, "config.dt_out"),
    (
        "observation.vehicles",
        [{"id": f"v{i}", "p": 60.0 + i, "v": 1.0} for i in range(65)],
        "observation.vehicles",
    ),
]


@pytest.mark.parametrize(
    ("path", "value", "field"), BAD_PLANS, ids=[f"{p}={v!r}"[:60] for p, v, _ in BAD_PLANS]
)
def test_bad_plan_request_is_422_naming_the_field(http, path, value, field):
    assert_error(post(http, "/v1/plan", with_(path, value)), 422, field)


def test_duplicate_vehicle_ids_are_422(http):
    obs = {**OBS, "vehicles": [OBS["vehicles"][0], OBS["vehicles"][0]]}
    assert_error(post(http, "/v1/plan", {"observation": obs}), 422, "observation.vehicles")


@pytest.mark.parametrize(
    ("raw", "field"),
    [
        (b'{"observation": {"t": NaN, "ego": {"p": 0, "v": 1}}}', "observation.t"),
        (b'{"observation": {"t": 0, "ego": {"p": Infinity, "v": 1}}}', "observation.ego.p"),
        (b'{"observation": {"t": 0, "ego": {"p": -Infinity, "v": 1}}}', "observation.ego.p"),
        (b'{"observation": {"t": 0, "ego": {"p": 1e400, "v": 1}}}', "observation.ego.p"),
        (
            b'{"config": {"v_des": NaN}, "observation": {"t": 0, "ego": {"p": 0, "v": 1}}}',
            "config.v_des",
        ),
        (
            b'{"observation": {"t": 0, "ego": {"p": 0, "v": 1}}, "hidden_lower": NaN}',
            "hidden_lower",
        ),
    ],
)
def test_non_finite_numbers_are_422_not_500(http, raw, field):
    body = assert_error(post(http, "/v1/plan", raw), 422, field)
    assert "finite" in body["detail"]
    assert "NaN" not in json.dumps(body) and "Infinity" not in json.dumps(body)


@pytest.mark.parametrize(
    "raw", [b"this is not json", b'{"observation": ', b"[1, 2]", b"", b"null", b"\xff\xfe"]
)
def test_non_json_or_non_object_bodies_are_422(http, raw):
    r = post(http, "/v1/plan", raw)
    assert r.status_code == 422, r.text
    assert r.json()["status"] == 422 and r.json()["field"]


def test_body_over_the_size_limit_is_413(http):
    big = {
        "observation": OBS,
        "visibility": {"kind": "table", "points": [[i, i + 10.0] for i in range(30_000)]},
    }
    raw = json.dumps(big).encode()
    assert len(raw) > 256 * 1024
    assert_error(post(http, "/v1/plan", raw), 413, "body")
    assert http.get("/healthz").status_code == 200


def test_unknown_route_is_404_with_an_error_document(http):
    r = http.get("/v1/nothing-here")
    assert r.status_code == 404
    assert r.json()["status"] == 404


def test_a_refusal_lists_every_offending_field(http):
    obs = {
        "t": 0.0,
        "ego": {"p": 0.0, "v": -1.0, "a": 99.0},
        "fov_end": 40.0,
        "vehicles": [
            {"id": "a", "p": 20.0, "v": 500.0, "colour": "red"},
            {"id": "b", "p": 30.0, "v": 5.0, "length": -4.0},
        ],
    }
    body = assert_error(post(http, "/v1/plan", {"observation": obs}), 422, "observation.ego.v")
    assert sorted(e["field"] for e in body["errors"]) == sorted(
        [
            "observation.ego.v",
            "observation.ego.a",
            "observation.vehicles.0.v",
            "observation.vehicles.0.colour",
            "observation.vehicles.1.length",
        ]
    )


def test_what_a_simulator_sends_is_taken_and_what_is_not_ahead_in_lane_is_listed(http):
    """Followers, cars beside the ego in another lane and lengths are accepted; the plan is the
    one without them, and says which it left out and why."""
    base = {
        "t": 0.0,
        "ego": {"p": 100.0, "v": 12.0, "lane": "e_0", "length": 4.5},
        "fov_end": 150.0,
        "vehicles": [{"id": "lead", "p": 130.0, "v": 10.0, "lane": "e_0", "length": 4.5}],
    }
    busy = {
        **base,
        "vehicles": [
            *base["vehicles"],
            {"id": "follower", "p": 80.0, "v": 13.0, "lane": "e_0"},
            {"id": "beside", "p": 110.0, "v": 5.0, "lane": "e_1"},
        ],
    }
    plain = post(http, "/v1/plan", {"observation": base, "smoothing": False}).json()
    got = post(http, "/v1/plan", {"observation": busy, "smoothing": False}).json()
    assert got["status"] == plain["status"] == "nominal"
    assert got["trajectory"] == plain["trajectory"]
    assert got["ignored"] == [
        {"id": "follower", "reason": "behind"},
        {"id": "beside", "reason": "other lane"},
    ]
    contact = {**base, "vehicles": [{"id": "cut-in", "p": 98.0, "v": 11.0, "length": 4.5}]}
    got = post(http, "/v1/plan", {"observation": contact, "smoothing": False}).json()
    assert got["status"] == "fallback" and "cut-in" in got["reason"]
    assert [w["code"] for w in got["warnings"]] == ["contact"]
    assert got["trajectory"]["a"][0] == -5.0


# Sessions ---------------------------------------------------------------------------------


@pytest.fixture
def session_id(rest: RestClient) -> Iterator[str]:
    doc = rest.create_session(
        config={"levels": 4}, visibility=CREST, smoothing=False, deadline_ms=None
    )
    yield doc["id"]
    with contextlib.suppress(ServiceError):
        rest.delete_session(doc["id"])


def obs_at(t: float, p: float = 0.0) -> dict[str, Any]:
    return {"t": t, "ego": {"p": p, "v": 14.0, "a": 0.0}, "vehicles": []}


def test_session_create_is_201_with_id_and_effective_config(http):
    r = post(
        http,
        "/v1/sessions",
        {
            "planner": "safety_filter",
            "config": {"v_des": 12.0},
            "visibility": {"kind": "range", "r": 40},
            "smoothing": False,
        },
    )
    assert r.status_code == 201
    doc = r.json()
    assert doc["config"] == PlannerConfig(v_des=12.0).to_dict()
    assert doc["planner"] == "safety_filter"
    assert doc["visibility"] == {"kind": "range", "r": 40.0}
    assert doc["smoothing"] is False
    assert isinstance(doc["id"], str) and doc["id"]
    assert http.delete(f"/v1/sessions/{doc['id']}").status_code == 204


def test_session_state_before_and_after_an_observation(http, session_id):
    r = http.get(f"/v1/sessions/{session_id}")
    assert r.status_code == 200
    info = r.json()
    assert info["id"] == session_id and info["t"] is None and info["hidden"] is None
    assert info["config"]["levels"] == 4
    r = post(http, f"/v1/sessions/{session_id}/plan", obs_at(0.0))
    assert r.status_code == 200
    # a session's hidden set keeps POSITION_SLACK of the view's end (planner.tracker)
    edge = 50.0 - POSITION_SLACK
    assert r.json()["hidden"] == {"lower": edge, "tracked": [], "crossings": []}
    info = http.get(f"/v1/sessions/{session_id}").json()
    assert info["t"] == 0.0
    assert info["hidden"] == {
        "lower": edge,
        "intervals": [[edge, None]],
        "tracked": [],
        "crossings": [],
        "t": 0.0,
    }


def test_session_plans_equal_an_in_process_session(rest):
    config = {"levels": 4, "qp_time_limit": 5.0}
    sid = rest.create_session(config=config, visibility=CREST, smoothing=True, deadline_ms=None)[
        "id"
    ]
    local = PlanningSession(Planner(PlannerConfig.from_dict(config), PAPER_CREST, smoothing=True))
    try:
        for k in range(6):
            doc = obs_at(0.2 * k, 2.8 * k)
            got = rest.session_plan(sid, doc)
            want = local.step(observation(doc)).to_dict()
            assert got["status"] == want["status"]
            assert got["hidden"] == want["hidden"]
            assert got["smoothing"]["applied"] == want["smoothing"]["applied"]
            for key in ("p", "v", "a"):
                np.testing.assert_allclose(
                    got["trajectory"][key], want["trajectory"][key], rtol=0, atol=1e-9
                )
    finally:
        rest.delete_session(sid)


def test_session_keeps_a_vehicle_that_left_the_view_and_says_what_did_not_fit(rest):
    """A lead seen at 40 m, then hidden by a view that shrank to 35 m: the PLAN lists it as
    tracked (no lower than it can be), the session shows it, and an in-process session plans
    the same. A speeder is served with a warning naming the field."""
    sid = rest.create_session(smoothing=False, deadline_ms=None)["id"]
    local = PlanningSession(Planner(smoothing=False))
    try:
        docs = [
            {
                "t": 0.0,
                "ego": {"p": 0.0, "v": 10.0},
                "fov_end": 80.0,
                "vehicles": [{"id": "lead", "p": 40.0, "v": 10.0}],
            },
            {"t": 0.2, "ego": {"p": 2.0, "v": 10.0}, "fov_end": 35.0},
        ]
        for doc in docs:
            got = rest.session_plan(sid, doc)
            want = local.step(observation(doc)).to_dict()
            assert got["hidden"] == want["hidden"] and got["status"] == want["status"]
        (lead,) = got["hidden"]["tracked"]
        assert lead["id"] == "lead" and lead["t_seen"] == 0.0
        assert lead["p_min"] == pytest.approx(40.0 + 10.0 * 0.2 - 4.0 * 0.04)
        assert got["hidden"]["lower"] == lead["p_min"]  # nearer than the untracked set (80 m)
        assert rest.session(sid)["hidden"]["tracked"] == got["hidden"]["tracked"]
        fast = rest.session_plan(
            sid,
            {
                "t": 0.4,
                "ego": {"p": 4.0, "v": 10.0},
                "fov_end": 90.0,
                "vehicles": [
                    {"id": "lead", "p": 44.0, "v": 10.0},
                    {"id": "fast", "p": 85.0, "v": 30.0},
                ],
            },
        )
        assert [w["code"] for w in fast["warnings"]] == ["speed_above_limit"]
        assert "vehicle fast: its speed" in fast["warnings"][0]["message"]
        assert fast["hidden"]["tracked"] == []
    finally:
        rest.delete_session(sid)


def test_older_observation_is_409_and_changes_nothing(http, session_id):
    assert post(http, f"/v1/sessions/{session_id}/plan", obs_at(1.0)).status_code == 200
    before = http.get(f"/v1/sessions/{session_id}").json()
    for t in (1.0, 0.5):
        assert_error(post(http, f"/v1/sessions/{session_id}/plan", obs_at(t)), 409, "t")
    after = http.get(f"/v1/sessions/{session_id}").json()
    assert after["t"] == before["t"] == 1.0 and after["hidden"] == before["hidden"]
    assert post(http, f"/v1/sessions/{session_id}/plan", obs_at(1.2, 3.0)).status_code == 200


def test_invalid_observation_is_422_and_changes_nothing(http, session_id):
    assert post(http, f"/v1/sessions/{session_id}/plan", obs_at(1.0)).status_code == 200
    before = http.get(f"/v1/sessions/{session_id}").json()
    assert_error(
        post(http, f"/v1/sessions/{session_id}/plan", b'{"t": 2.0, "ego": {"p": NaN, "v": 1}}'),
        422,
        "ego.p",
    )
    assert_error(
        post(http, f"/v1/sessions/{session_id}/plan", {"t": 2.0, "ego": {"p": 0.0, "v": -4.0}}),
        422,
        "ego.v",
    )
    assert_error(
        post(
            http,
            f"/v1/sessions/{session_id}/plan",
            {"t": 2.0, "ego": {"p": 0.0, "v": 4.0}, "extra": 1},
        ),
        422,
        "extra",
    )
    after = http.get(f"/v1/sessions/{session_id}").json()
    assert after["t"] == before["t"] and after["hidden"] == before["hidden"]


@pytest.mark.parametrize("method", ["GET", "DELETE", "PLAN"])
def test_unknown_session_is_404(http, method):
    path = "/v1/sessions/0123456789abcdef"
    r = post(http, path + "/plan", obs_at(0.0)) if method == "PLAN" else http.request(method, path)
    assert_error(r, 404, "id")


def test_deleted_session_is_gone(http, rest):
    sid = rest.create_session(visibility=CREST, smoothing=False, deadline_ms=None)["id"]
    r = http.delete(f"/v1/sessions/{sid}")
    assert r.status_code == 204 and r.content == b""
    assert_error(http.get(f"/v1/sessions/{sid}"), 404, "id")
    assert_error(http.delete(f"/v1/sessions/{sid}"), 404, "id")


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"planner": "magic"}, "planner"),
        ({"config": {"bins": 0}}, "config.bins"),
        ({"config": {"horizon": 0.1}}, "config.horizon"),
        ({"visibility": {"kind": "range", "r": -1}}, "visibility.r"),
        ({"smoothing": 1}, "smoothing"),
        ({"id": "mine"}, "id"),
    ],
)
def test_bad_session_create_is_422_and_creates_nothing(http, body, field):
    assert_error(post(http, "/v1/sessions", body), 422, field)


def test_client_raises_service_error_naming_the_field(rest):
    with pytest.raises(ServiceError) as info:
        rest.plan({"t": 0.0, "ego": {"p": 0.0, "v": -1.0}})
    assert info.value.status == 422 and info.value.field == "observation.ego.v"
    with pytest.raises(ValueError):
        rest.plan({"t": float("nan"), "ego": {"p": 0.0, "v": 1.0}})


def test_streamed_body_over_the_size_limit_is_413(http):
    def chunks() -> Iterator[bytes]:
        yield b'{"observation": {"t": 0, "ego": {"p": 0, "v": 1}}, "pad": "'
        for _ in range(300):
            yield b"x" * 1024
        yield b'"}'

    r = http.post("/v1/plan", content=chunks(), headers=JSON_HEADERS)
    assert_error(r, 413, "body")


def test_concurrent_plans_are_all_answered(service):
    """More real-time plans at once than there are workers (a 200 ms deadline, as the
    service's default): each gets a plan (or, if the queue made it late, the braking fallback
    that says so), never an error."""
    from concurrent.futures import ThreadPoolExecutor

    def one(k: int) -> tuple[int, dict[str, Any]]:
        with httpx.Client(base_url=service.url, timeout=30.0) as client:
            body = {"observation": {**OBS, "t": float(k)}, "deadline_ms": 200.0}
            r = post(client, "/v1/plan", body)
            return r.status_code, r.json()

    with ThreadPoolExecutor(12) as pool:
        results = list(pool.map(one, range(24)))
    assert all(code == 200 for code, _ in results)
    for k, (_, doc) in enumerate(results):
        assert doc["t0"] == float(k)
        assert doc["status"] == "nominal" or "deadline" in doc["reason"]


def test_concurrent_observations_of_one_session_keep_it_consistent(service, rest):
    from concurrent.futures import ThreadPoolExecutor

    sid = rest.create_session(visibility=CREST, smoothing=False, deadline_ms=None)["id"]

    def one(k: int) -> int:
        with httpx.Client(base_url=service.url, timeout=30.0) as client:
            return post(client, f"/v1/sessions/{sid}/plan", obs_at(0.2 * k, 2.8 * k)).status_code

    try:
        with ThreadPoolExecutor(8) as pool:
            codes = list(pool.map(one, range(16)))
        assert set(codes) <= {200, 409} and 200 in codes
        assert rest.session(sid)["t"] == pytest.approx(0.2 * 15)  # the newest always wins
    finally:
        rest.delete_session(sid)


def test_a_session_id_that_cannot_exist_is_unknown_404(http):
    r = http.post("/v1/sessions/not%20an%20id!/plan", json={"t": 0.0, "ego": {"p": 0, "v": 1}})
    assert_error(r, 404, "id")


# Requests the planning routes' fast path (service.app.PlanRoutes) leaves to FastAPI ---------


def test_a_session_id_longer_than_any_is_422_naming_it(http):
    r = post(http, "/v1/sessions/" + "a" * 257 + "/plan", obs_at(0.0))
    assert_error(r, 422, "path.id")
    assert_error(post(http, "/v1/sessions/" + "a" * 256 + "/plan", obs_at(0.0)), 404, "id")


def test_other_methods_and_paths_near_the_planning_routes_get_error_documents(http):
    assert_error(http.get("/v1/plan"), 405, "path")
    assert_error(http.put("/v1/sessions/abc/plan", json=obs_at(0.0)), 405, "path")
    r = post(http, "/v1/sessions/abc/def/plan", obs_at(0.0))
    assert r.status_code == 404 and r.json()["status"] == 404


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("PUT", "/v1/sessions/abc", "DELETE, GET"),
        ("OPTIONS", "/v1/sessions/abc", "DELETE, GET"),
        ("GET", "/v1/plan", "POST"),
        ("PUT", "/v1/sessions/abc/plan", "POST"),
        ("DELETE", "/v1/sessions", "POST"),
    ],
)
def test_a_405_lists_every_method_of_its_path(http, method, path, allow):
    r = http.request(method, path)
    assert r.status_code == 405 and r.headers["allow"] == allow


def test_an_observed_view_beyond_any_range_is_planned_and_said_held_at_the_longest(http):
    # Without a model the plan holds the range seen now; one of 10 000 km is held at 10 km.
    far = {"t": 0.0, "ego": {"p": 0.0, "v": 10.0}, "fov_end": 1e7}
    r = post(http, "/v1/plan", {"observation": far, "smoothing": False})
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["status"] == "nominal" and plan["visibility"]["r"] == 1e4
    sid = post(http, "/v1/sessions", {}).json()["id"]
    try:
        r = post(http, f"/v1/sessions/{sid}/plan", far)
        assert r.status_code == 200 and r.json()["status"] == "nominal", r.text
    finally:
        http.delete(f"/v1/sessions/{sid}")


def test_status_shows_the_load_and_how_plans_were_answered(http):
    before = http.get("/v1/status").json()
    r = post(http, "/v1/plan", {"observation": OBS, "smoothing": False})
    assert r.status_code == 200 and r.json()["status"] == "nominal"
    doc = http.get("/v1/status").json()
    assert set(doc) == {
        "sessions",
        "real_time_sessions",
        "admitted_load",
        "admit_utilisation",
        "workers",
        "busy",
        "queued",
        "plan_ms",
        "utilisation",
        "plans_per_s",
        "plans",
    }
    assert doc["plans"]["nominal"] == before["plans"].get("nominal", 0) + 1
    assert doc["plans_per_s"]["nominal"] > 0 and doc["plan_ms"] > 0 and doc["workers"] >= 1
    assert 0.0 <= doc["utilisation"] <= 1.0


# Crossings --------------------------------------------------------------------------------


def test_a_crossing_session_is_201_and_shows_its_crossings_as_taken(http):
    r = post(http, "/v1/sessions", {"crossings": CROSSINGS, "smoothing": False})
    assert r.status_code == 201, r.text
    doc = r.json()
    assert doc["crossings"] == CROSSINGS  # in the request's order
    try:
        info = http.get(f"/v1/sessions/{doc['id']}").json()
        assert info["crossings"] == CROSSINGS and info["hidden"] is None
    finally:
        assert http.delete(f"/v1/sessions/{doc['id']}").status_code == 204
    plain = post(http, "/v1/sessions", {"smoothing": False}).json()
    assert plain["crossings"] == []
    http.delete(f"/v1/sessions/{plain['id']}")


def test_a_crossing_session_plans_as_an_in_process_one_and_keeps_a_hidden_set_per_crossing(rest):
    config = {"levels": 4, "v_des": 12.0}
    sid = rest.create_session(
        config=config, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS
    )["id"]
    local = crossing_cases.session(config)
    try:
        plans = []
        for doc in APPROACH:
            got = rest.session_plan(sid, doc)
            want = local.step(crossing_cases.observation(doc)).to_dict()
            assert got["status"] == want["status"], got["reason"]
            assert got["hidden"] == want["hidden"]
            assert got["warnings"] == want["warnings"]
            assert got["trajectory"] == want["trajectory"]
            info = rest.session(sid)
            assert info["hidden"]["crossings"] == got["hidden"]["crossings"]
            plans.append({c["id"]: c for c in got["hidden"]["crossings"]})
        assert [c["id"] for c in got["hidden"]["crossings"]] == ["left", "right"]  # zone order
        assert plans[2]["left"]["vehicles"] == [
            {**APPROACH[2]["crossings"][0]["vehicles"][0], "length": 4.5}
        ]
        # c1 went out of a view that shrank to 4 m: it may be just beyond it, and it keeps
        # its own speed bound (it is not merged into the hidden set)
        lost = plans[3]["left"]["tracked"]
        assert [b["id"] for b in lost] == ["c1"]
        assert lost[0]["d_min"] == pytest.approx(4.0 - POSITION_SLACK)
        assert plans[3]["left"]["vehicles"] == []
        # the right road, never seen but as far as its view reaches
        seen = 5.0 + 7.0 * 29.2 / 40.0
        assert plans[4]["right"]["hidden"] == pytest.approx(seen - POSITION_SLACK)
        assert plans[4]["right"]["v_max"] == 14.0
    finally:
        rest.delete_session(sid)


def test_a_stateless_plan_with_crossings_equals_the_in_process_plan(http):
    doc = APPROACH[2]
    r = post(
        http,
        "/v1/plan",
        {
            "config": {"levels": 4},
            "visibility": CREST,
            "observation": doc,
            "crossings": CROSSINGS,
            "smoothing": False,
        },
    )
    assert r.status_code == 200, r.text
    got = r.json()
    want = crossing_cases.planner({"levels": 4}).plan(crossing_cases.observation(doc)).to_dict()
    assert got["status"] == want["status"]
    assert got["hidden"] == want["hidden"]
    assert got["trajectory"] == want["trajectory"]
    (left,) = [c for c in got["hidden"]["crossings"] if c["id"] == "left"]
    assert left["vehicles"] == [{"id": "c1", "d": 5.4, "v": 13.0, "length": 4.5}]


def crossing_session(http: httpx.Client, crossings: list[dict[str, Any]] = CROSSINGS) -> str:
    r = post(
        http, "/v1/sessions", {"crossings": crossings, "smoothing": False, "config": {"levels": 3}}
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def left_at(zone: Any = None, **fields: Any) -> dict[str, Any]:
    c = {**CROSSINGS[1], **fields}
    if zone is not None:
        c["zone"] = zone
    return c


BAD_CROSSINGS = [
    ([left_at([53.5, 50.0])], "crossings.0.zone"),
    ([left_at([50.0, 50.0])], "crossings.0.zone"),
    ([left_at(zone=[1e7, 2e7])], "crossings.0.zone.0"),
    (
        [left_at(visibility={"kind": "table", "points": [[0, 5], [40, 12], [40, 60]]})],
        "crossings.0.visibility.points.2.0",
    ),
    (
        [left_at(visibility={"kind": "table", "points": [[40, 12], [0, 5]]})],
        "crossings.0.visibility.points.1.0",
    ),
    (
        [left_at(visibility={"kind": "table", "points": [[0, -5]]})],
        "crossings.0.visibility.points.0.1",
    ),
    (
        [left_at(visibility={"kind": "table", "points": [[0, 2e4]]})],
        "crossings.0.visibility.points.0.1",
    ),
    ([left_at(visibility={"kind": "crest"})], "crossings.0.visibility.kind"),
    ([left_at(), left_at(zone=[60.0, 63.5])], "crossings"),
    ([left_at(v_max=0.0)], "crossings.0.v_max"),
    ([left_at(width=-1.0)], "crossings.0.width"),
    ([left_at(id="")], "crossings.0.id"),
    ([{**left_at(), "lanes": 2}], "crossings.0.lanes"),
    ([{k: v for k, v in left_at().items() if k != "zone"}], "crossings.0.zone"),
    ([left_at(id=f"c{i}", zone=[50.0 + 4 * i, 53.0 + 4 * i]) for i in range(9)], "crossings"),
]


@pytest.mark.parametrize(("crossings", "field"), BAD_CROSSINGS)
@pytest.mark.parametrize("path", ["/v1/sessions", "/v1/plan"])
def test_a_bad_crossing_is_422_naming_the_field_and_creates_nothing(http, path, crossings, field):
    before = http.get("/v1/status").json()["sessions"]
    body: dict[str, Any] = {"crossings": crossings}
    if path == "/v1/plan":
        body["observation"] = crossing_obs(0.0, 20.0, 12.0)
    body = assert_error(post(http, path, body), 422, field)
    assert "NaN" not in json.dumps(body)
    assert http.get("/v1/status").json()["sessions"] <= before


VEHICLE = crossing_cases.CAR
BAD_CROSSING_OBS = [
    ([{"id": "nowhere", "vehicles": []}], "crossings.0.id"),
    ([{"id": "left"}, {"id": "elsewhere"}], "crossings.1.id"),
    ([{"id": "left"}, {"id": "left"}], "crossings"),
    ([{"id": "left", "vehicles": [{**VEHICLE, "v": -1.0}]}], "crossings.0.vehicles.0.v"),
    ([{"id": "left", "vehicles": [{**VEHICLE, "v": 101.0}]}], "crossings.0.vehicles.0.v"),
    ([{"id": "left", "vehicles": [{**VEHICLE, "d": 1e5}]}], "crossings.0.vehicles.0.d"),
    ([{"id": "left", "vehicles": [{**VEHICLE, "length": -4.5}]}], "crossings.0.vehicles.0.length"),
    ([{"id": "left", "vehicles": [VEHICLE, VEHICLE]}], "crossings.0.vehicles"),
    ([{"id": "left", "vehicles": [{"id": "c1", "d": 8.0}]}], "crossings.0.vehicles.0.v"),
    ([{"id": "left", "seen": -1.0}], "crossings.0.seen"),
    ([{"id": "left", "colour": "red"}], "crossings.0.colour"),
    ([{"id": f"x{i}"} for i in range(9)], "crossings"),
]


@pytest.mark.parametrize(("shown", "field"), BAD_CROSSING_OBS)
def test_a_bad_crossing_observation_is_422_naming_the_field_and_changes_nothing(http, shown, field):
    sid = crossing_session(http)
    try:
        first = crossing_obs(0.0, 20.0, 12.0, {"id": "left", "vehicles": [VEHICLE]})
        assert post(http, f"/v1/sessions/{sid}/plan", first).status_code == 200
        before = http.get(f"/v1/sessions/{sid}").json()
        bad = {**crossing_obs(0.2, 22.4, 12.0), "crossings": shown}
        assert_error(post(http, f"/v1/sessions/{sid}/plan", bad), 422, field)
        after = http.get(f"/v1/sessions/{sid}").json()
        assert after["t"] == before["t"] and after["hidden"] == before["hidden"]
        # the same observation without its fault is taken: t was not used up
        ok = post(http, f"/v1/sessions/{sid}/plan", crossing_obs(0.2, 22.4, 12.0))
        assert ok.status_code == 200, ok.text
    finally:
        http.delete(f"/v1/sessions/{sid}")
    stateless = {
        "observation": {**crossing_obs(0.0, 20.0, 12.0), "crossings": shown},
        "crossings": CROSSINGS,
    }
    assert_error(post(http, "/v1/plan", stateless), 422, f"observation.{field}")


def test_an_observation_naming_a_crossing_of_a_session_without_any_is_422(http):
    sid = crossing_session(http, [])
    try:
        r = post(http, f"/v1/sessions/{sid}/plan", crossing_obs(0.0, 20.0, 12.0, {"id": "left"}))
        body = assert_error(r, 422, "crossings.0.id")
        assert "it has none" in body["detail"]
        assert http.get(f"/v1/sessions/{sid}").json()["t"] is None
    finally:
        http.delete(f"/v1/sessions/{sid}")
    r = post(http, "/v1/plan", {"observation": crossing_obs(0.0, 20.0, 12.0, {"id": "left"})})
    assert_error(r, 422, "observation.crossings.0.id")


def test_a_refused_crossing_observation_leaves_the_session_planning_as_one_that_never_saw_it(rest):
    config = {"levels": 4, "v_des": 12.0}
    sid = rest.create_session(
        config=config, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS
    )["id"]
    local = crossing_cases.session(config)
    try:
        for k, doc in enumerate(APPROACH):
            if k == 1:  # a first observation at this t that names a crossing there is not
                with pytest.raises(ServiceError) as err:
                    rest.session_plan(sid, {**doc, "crossings": [{"id": "north"}]})
                assert err.value.status == 422 and err.value.field == "crossings.0.id"
            got = rest.session_plan(sid, doc)
            want = local.step(crossing_cases.observation(doc)).to_dict()
            assert got["hidden"] == want["hidden"] and got["trajectory"] == want["trajectory"]
    finally:
        rest.delete_session(sid)


def test_the_openapi_document_shows_the_crossings(http):
    schemas = http.get("/openapi.json").json()["components"]["schemas"]
    for model in ("SessionCreate", "PlanRequest", "ObservationIn", "HiddenOut", "SessionOut"):
        assert "crossings" in schemas[model]["properties"], model
    assert schemas["SessionCreate"]["properties"]["crossings"]["maxItems"] == 8
    assert schemas["SessionCreate"]["properties"]["crossings"]["items"] == {
        "$ref": "#/components/schemas/CrossingIn"
    }
    assert schemas["ObservationIn"]["properties"]["crossings"]["items"] == {
        "$ref": "#/components/schemas/CrossingObsIn"
    }
    crossing = schemas["CrossingIn"]
    assert set(crossing["required"]) == {"id", "zone", "width", "v_max", "visibility"}
    assert crossing["additionalProperties"] is False
    point = schemas["CrossingViewIn"]["properties"]["points"]["items"]
    assert [(b["minimum"], b["maximum"]) for b in point["prefixItems"]] == [
        (-1e6, 1e6),
        (0.0, 1e4),
    ]
    vehicle = schemas["CrossingVehicleIn"]["properties"]
    assert vehicle["v"]["minimum"] == 0.0 and vehicle["length"]["default"] == 4.5
    hidden = schemas["CrossingHiddenOut"]["properties"]
    assert set(hidden) == {"id", "hidden", "v_max", "vehicles", "tracked"}
    assert "crossings" in schemas["HiddenSetOut"]["properties"]
