"""Service processes of their own: the planning deadline, session limits, clean shutdown."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from clients.client.errors import ServiceError
from clients.client.rest import RestClient
from clients.client.zenoh_client import ZenohClient
from clients.testing import RunningService, start_service
from planner import EgoState, Observation, Planner, PlannerConfig, VehicleObs
from planner.visibility import PAPER_CREST as CREST_MODEL
from tests.service import crossing_cases
from tests.service.crossing_cases import APPROACH, CROSSINGS

CREST = CREST_MODEL.to_dict()


@pytest.fixture(scope="module")
def strict() -> Iterator[RunningService]:
    """A service with a 1 ms planning deadline, 3 sessions at most, living 1.5 s unused."""
    with start_service(
        ["--deadline-ms", "1", "--max-sessions", "3", "--session-ttl", "1.5"]
    ) as svc:
        yield svc


def braking_reference(obs: dict[str, Any]) -> dict[str, Any]:
    """The planner's own fallback for the same state: a stopped car right ahead of the ego."""
    ego = obs["ego"]
    wall = Observation(
        obs["t"], EgoState(**ego), (VehicleObs("wall", ego["p"] + 1.0, 0.0),), ego["p"] + 50.0
    )
    plan = Planner(PlannerConfig(), CREST_MODEL, smoothing=False).plan(wall)
    assert plan.status == "fallback"
    return plan.to_dict()


def test_late_plan_is_replaced_by_exact_braking_with_a_reason(strict):
    obs = {"t": 3.0, "ego": {"p": 20.0, "v": 13.0, "a": 1.0}, "vehicles": []}
    with RestClient(strict.url) as client:
        got = client.plan(obs, visibility=CREST, smoothing=False)
    assert got["status"] == "fallback"
    assert "deadline of 1 ms" in got["reason"]
    assert got["visibility"] == {**CREST_MODEL.to_dict(), "fov_end": 50.0}
    assert got["hidden"] == {"lower": 50.0, "tracked": [], "crossings": []}
    want = braking_reference(obs)
    for k in ("t", "p", "v", "a", "j"):
        np.testing.assert_allclose(got["trajectory"][k], want["trajectory"][k], rtol=0, atol=1e-9)
    assert got["trajectory"]["a"][0] == -5.0 and got["trajectory"]["v"][-1] == 0.0


def test_late_session_plan_still_updates_the_tracker(strict):
    with RestClient(strict.url) as client:
        sid = client.create_session(visibility=CREST, smoothing=False)["id"]
        try:
            for k, p in enumerate((0.0, 2.8, 5.6)):
                got = client.session_plan(sid, {"t": 0.2 * k, "ego": {"p": p, "v": 14.0}})
                assert got["status"] == "fallback" and "deadline" in got["reason"]
            info = client.session(sid)
            assert info["t"] == pytest.approx(0.4)
            assert info["hidden"]["lower"] == pytest.approx(50.0, abs=2e-3)  # POSITION_SLACK
            assert info["hidden"]["t"] == pytest.approx(0.4)
        finally:
            client.delete_session(sid)


def test_late_zenoh_plan_is_braking_too(strict):
    with ZenohClient(strict.zenoh) as z:
        got = z.plan({"t": 0.0, "ego": {"p": 0.0, "v": 10.0}, "fov_end": 40.0}, smoothing=False)
    assert got["status"] == "fallback" and "deadline" in got["reason"]


def test_a_lock_step_session_has_no_deadline_whatever_the_services(strict):
    """Under --deadline-ms 1 every plan with the service's deadline is late; a session created
    with deadline_ms null (a co-simulation that waits for the plan) gets only nominal plans,
    over REST and Zenoh, and so does a stateless plan that asks for none."""
    obs = [
        {"t": 0.2 * k, "ego": {"p": 2.8 * k, "v": 14.0}, "fov_end": 2.8 * k + 50.0}
        for k in range(5)
    ]
    with RestClient(strict.url) as client, ZenohClient(strict.zenoh) as z:
        doc = client.create_session(smoothing=True, deadline_ms=None)
        assert doc["deadline_ms"] is None and client.session(doc["id"])["deadline_ms"] is None
        try:
            assert [client.session_plan(doc["id"], o)["status"] for o in obs] == ["nominal"] * len(
                obs
            )
        finally:
            client.delete_session(doc["id"])
        z.create_session("lock-step", smoothing=True, deadline_ms=None)
        assert [z.session_plan("lock-step", o)["status"] for o in obs] == ["nominal"] * len(obs)
        z.delete_session("lock-step")
        late = client.create_session(smoothing=False)  # the service's 1 ms
        assert late["deadline_ms"] == 1.0
        assert client.session_plan(late["id"], obs[0])["status"] == "fallback"
        client.delete_session(late["id"])
        assert client.plan(obs[0], deadline_ms=None)["status"] == "nominal"
        assert client.plan(obs[0], deadline_ms=60_000.0)["status"] == "nominal"
        assert client.plan(obs[0])["status"] == "fallback"
        with pytest.raises(ServiceError) as err:
            client.plan(obs[0], deadline_ms=0.0)
        assert err.value.status == 422 and err.value.field == "deadline_ms"


def test_session_limit_and_time_to_live(strict):
    """The limit and lifetime reach the running service; how sessions expire is tested
    against a clock of the test's own (tests/service/test_service_units.py)."""
    with RestClient(strict.url) as client:
        ids = [client.create_session(smoothing=False)["id"] for _ in range(3)]
        r = httpx.post(
            f"{strict.url}/v1/sessions", content=b"{}", headers={"content-type": "application/json"}
        )
        assert r.status_code == 503
        assert r.json()["field"] == "sessions"
        client.session_plan(ids[0], {"t": 0.0, "ego": {"p": 0.0, "v": 1.0}, "fov_end": 40.0})
        assert 0.0 < client.session(ids[0])["expires_in"] <= 1.5  # --session-ttl 1.5
        client.delete_session(ids[1])
        fresh = client.create_session(smoothing=False)["id"]  # room again
        for sid in (fresh, ids[0], ids[2]):
            client.delete_session(sid)


def test_sigterm_stops_everything_cleanly_even_under_load():
    with start_service() as svc:
        with RestClient(svc.url) as client, ZenohClient(svc.zenoh) as z:
            sid = client.create_session()["id"]
            z.create_session("shutdown-test")
            got: list[Any] = []
            z.subscribe_plans("shutdown-test", got.append)
            client.session_plan(sid, {"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 50.0})

            answered = threading.Semaphore(0)

            def hammer() -> None:  # plans in flight while the signal arrives
                obs = json.dumps(
                    {
                        "observation": {"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 50.0},
                        "config": {"levels": 8, "bins": 64, "samples": 256},
                    }
                )
                with httpx.Client(timeout=10.0) as http:
                    for _ in range(20):
                        try:
                            http.post(
                                f"{svc.url}/v1/plan",
                                content=obs,
                                headers={"content-type": "application/json"},
                            )
                        except httpx.HTTPError:
                            return
                        answered.release()

            threads = [threading.Thread(target=hammer) for _ in range(3)]
            for t in threads:
                t.start()
            for _ in threads:  # three answers back: the plans that follow are in flight
                assert answered.acquire(timeout=30.0)
            assert svc.stop(timeout=5.0) == 0  # raises if it has not exited 5 s after SIGTERM
            for t in threads:
                t.join(10.0)
            log = svc.log()
        assert "Traceback" not in log, log
        assert "Application shutdown complete" in log


def test_sigint_stops_cleanly_too():
    with start_service(zenoh=False) as svc:
        assert httpx.get(f"{svc.url}/healthz").status_code == 200
        svc.process.send_signal(signal.SIGINT)
        assert svc.process.wait(5.0) == 0
        assert "Traceback" not in svc.log()


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                kids += [int(k) for k in f.read().split()]
    return kids


def _planning_workers(pid: int) -> list[int]:
    """The service's planning workers: its children but multiprocessing's resource tracker."""
    workers = []
    for kid in _children(pid):
        with contextlib.suppress(OSError), open(f"/proc/{kid}/cmdline", "rb") as f:
            if b"spawn_main" in f.read():
                workers.append(kid)
    return workers


def test_sigterm_with_a_stopped_worker_ends_in_bounded_time_and_answers_in_json():
    """A worker stopped (SIGSTOP) mid-plan: the lock-step request waiting on it is answered
    with the JSON 503 once SIGTERM arrives, and the process exits within 10 s."""
    with start_service(["--workers", "1"], zenoh=False, stop_timeout=10.0) as svc:
        workers = _children(svc.process.pid)
        assert workers, "the service's planning worker"
        with RestClient(svc.url) as client:
            sid = client.create_session(deadline_ms=None)["id"]
            obs = {"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 50.0}
            client.session_plan(sid, obs)  # the worker holds the session's planner
        for pid in workers:
            os.kill(pid, signal.SIGSTOP)
        answer: list[httpx.Response] = []

        def waiting() -> None:
            body = json.dumps({"t": 0.2, "ego": {"p": 2.8, "v": 14.0}, "fov_end": 52.8})
            with httpx.Client(timeout=30.0) as http:
                answer.append(
                    http.post(
                        f"{svc.url}/v1/sessions/{sid}/plan",
                        content=body,
                        headers={"content-type": "application/json"},
                    )
                )

        t = threading.Thread(target=waiting)
        t.start()
        t.join(1.0)
        assert t.is_alive()  # waiting on the stopped worker, without a deadline
        start = time.monotonic()
        assert svc.stop(timeout=10.0) == 0  # raises if it has not exited 10 s after SIGTERM
        took = time.monotonic() - start
        t.join(5.0)
        log = svc.log()
    assert took <= 10.0
    assert len(answer) == 1 and answer[0].status_code == 503, log
    assert answer[0].headers["content-type"] == "application/json"
    assert answer[0].json()["detail"] == "service: the service is stopping"
    assert "killed" in log and "Traceback" not in log, log


def test_a_session_create_with_a_stalled_worker_is_503_with_retry_after_in_time():
    with start_service(
        ["--workers", "1", "--session-setup-s", "1.5"], zenoh=False, stop_timeout=10.0
    ) as svc:
        workers = _children(svc.process.pid)
        for pid in workers:
            os.kill(pid, signal.SIGSTOP)
        try:
            with httpx.Client(timeout=30.0) as http:
                start = time.monotonic()
                r = http.post(f"{svc.url}/v1/sessions", json={"smoothing": False})
                took = time.monotonic() - start
                assert r.status_code == 503, r.text
                assert 1.5 <= took < 5.0
                assert r.headers["retry-after"] == "2"
                doc = r.json()
                assert doc["field"] == "session" and "within 1.5 s" in doc["detail"]
                assert doc["retry_after"] == 1.5
        finally:
            for pid in workers:
                os.kill(pid, signal.SIGCONT)
        with RestClient(svc.url) as client:  # nothing was left of it; the worker serves again
            sid = client.create_session(smoothing=False)["id"]
            plan = client.session_plan(sid, {"t": 0.0, "ego": {"p": 0.0, "v": 10.0}, "fov_end": 60})
            assert plan["status"] == "nominal"


def test_slow_and_vanishing_clients_are_bounded_and_logged_in_a_line():
    with start_service(["--header-timeout-s", "1", "--body-timeout-s", "1"], zenoh=False) as svc:
        host, port = svc.url.removeprefix("http://").split(":")
        head = b"POST /v1/plan HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"

        # Headers a byte at a time, never complete: the connection is closed after ~1 s.
        with socket.create_connection((host, int(port))) as s:
            s.settimeout(10.0)
            start = time.monotonic()
            s.sendall(head)
            closed = False
            for _ in range(40):
                try:
                    s.sendall(b"X")
                except OSError:
                    closed = True
                    break
                s.settimeout(0.25)
                try:
                    if s.recv(1024) == b"":
                        closed = True
                        break
                except TimeoutError:
                    pass
                except OSError:  # closed with a reset rather than a FIN: closed all the same
                    closed = True
                    break
            assert closed and time.monotonic() - start < 5.0

        # A body that stops arriving: 408, the JSON error document, after ~1 s.
        with socket.create_connection((host, int(port))) as s:
            s.settimeout(10.0)
            s.sendall(head + b"Content-Length: 100\r\n\r\n" + b'{"observation": ')
            chunks = []
            while chunk := s.recv(65536):  # connection: close ends it
                chunks.append(chunk)
            reply = b"".join(chunks).decode()
            assert reply.startswith("HTTP/1.1 408"), reply
            assert '"field":"body"' in reply and "application/json" in reply

        # A client gone mid-body: one INFO line, no traceback.
        for path in ("/v1/plan", "/v1/sessions"):
            with socket.create_connection((host, int(port))) as s:
                s.sendall(
                    head.replace(b"/v1/plan", path.encode()) + b"Content-Length: 1000\r\n\r\n{"
                )
        assert httpx.get(f"{svc.url}/healthz").status_code == 200  # it carries on
        end = time.monotonic() + 10.0
        while svc.log().count("left before its request body was complete") < 2:
            assert time.monotonic() < end, svc.log()
            time.sleep(0.05)
        log = svc.log()
    assert "Traceback" not in log and "ERROR" not in log, log


def test_a_real_time_session_past_capacity_is_503_with_retry_after_a_lock_step_one_is_not():
    with start_service(["--admit-utilisation", "0.0001"]) as svc:
        with httpx.Client(timeout=30.0) as http:
            r = http.post(f"{svc.url}/v1/sessions", json={"smoothing": False})
            assert r.status_code == 503, r.text
            assert r.headers["retry-after"] == "5"
            doc = r.json()
            assert doc["field"] == "session" and "at capacity" in doc["detail"]
            ok = http.post(f"{svc.url}/v1/sessions", json={"deadline_ms": None})
            assert ok.status_code == 201, ok.text  # lock-step: it waits for its plans
            status = http.get(f"{svc.url}/v1/status").json()
            assert status["sessions"] == 1 and status["real_time_sessions"] == 0
        with ZenohClient(svc.zenoh) as z:
            with pytest.raises(ServiceError) as err:
                z.create_session("over", smoothing=False)
            assert err.value.status == 503 and "at capacity" in str(err.value)


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_a_worker_gives_back_the_memory_of_sessions_that_ended():
    with start_service(["--workers", "1", "--max-sessions", "1000"], zenoh=False) as svc:
        kids = _children(svc.process.pid)
        workers = [k for k in kids if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]
        worker = max(workers, key=_rss_mib)
        obs = {"t": 0.0, "ego": {"p": 0.0, "v": 14.0}, "fov_end": 50.0}
        with httpx.Client(base_url=svc.url, timeout=60.0) as http:
            start = _rss_mib(worker)
            ids = []
            for _ in range(320):
                ids.append(http.post("/v1/sessions", json={"deadline_ms": None}).json()["id"])
                assert http.post(f"/v1/sessions/{ids[-1]}/plan", json=obs).status_code == 200
            peak = _rss_mib(worker)
            for sid in ids:
                assert http.delete(f"/v1/sessions/{sid}").status_code == 204
            assert http.get("/healthz").status_code == 200  # the closes have reached it
            end = time.monotonic() + 10.0
            while _rss_mib(worker) > start + 0.3 * (peak - start):
                assert time.monotonic() < end, (start, peak, _rss_mib(worker))
                time.sleep(0.05)
        assert peak - start > 40.0  # 320 sessions held cost memory (~0.28 MiB each)


def test_a_session_outlives_its_killed_worker_and_keeps_what_it_tracked():
    """The tracker lives in the service; a worker only plans. A session whose worker is killed
    (SIGKILL) plans on the replacement as if nothing happened: the same plan as a session that
    never lost its worker, the vehicle it lost from view still tracked."""
    view = [
        {
            "t": 0.0,
            "ego": {"p": 0.0, "v": 12.0},
            "vehicles": [{"id": "lead", "p": 30.0, "v": 8.0}],
            "fov_end": 50.0,
        },
        {"t": 0.2, "ego": {"p": 2.4, "v": 12.0}, "fov_end": 20.0},  # the view shrank: lead hidden
        {"t": 0.4, "ego": {"p": 4.8, "v": 11.8}, "fov_end": 21.0},
    ]
    with start_service(["--workers", "1"], zenoh=False) as svc, RestClient(svc.url) as client:
        sid = client.create_session(deadline_ms=None, smoothing=False)["id"]
        for obs in view[:2]:
            client.session_plan(sid, obs)
        (worker,) = _planning_workers(svc.process.pid)
        os.kill(worker, signal.SIGKILL)
        end = time.monotonic() + 30.0
        while _planning_workers(svc.process.pid) in ([], [worker]) and time.monotonic() < end:
            time.sleep(0.02)
        assert _planning_workers(svc.process.pid) not in ([], [worker]), "the worker was replaced"
        after = client.session_plan(sid, view[2])
        fresh = client.create_session(deadline_ms=None, smoothing=False)["id"]
        for obs in view[:2]:
            client.session_plan(fresh, obs)
        reference = client.session_plan(fresh, view[2])
        log = svc.log()
    assert after["status"] == "nominal", after["reason"]
    assert [v["id"] for v in after["hidden"]["tracked"]] == ["lead"]
    assert after["hidden"] == reference["hidden"]
    assert after["trajectory"] == reference["trajectory"]
    assert f"planning worker {worker} exited with -9" in log, log


def test_a_crossing_session_outlives_its_killed_worker_and_keeps_its_hidden_sets():
    """As above, with crossings: the hidden set of each crossing lives in the service too. A
    session whose worker is killed mid-approach plans on the replacement as a session that
    never lost its worker, and as an in-process one."""
    config = {"levels": 4, "v_des": 12.0}

    def open_session(client: RestClient) -> str:
        return client.create_session(
            config=config, visibility=CREST, smoothing=False, deadline_ms=None, crossings=CROSSINGS
        )["id"]

    with start_service(["--workers", "1"], zenoh=False) as svc, RestClient(svc.url) as client:
        sid = open_session(client)
        for obs in APPROACH[:3]:  # c1 seen twice
            client.session_plan(sid, obs)
        (worker,) = _planning_workers(svc.process.pid)
        os.kill(worker, signal.SIGKILL)
        end = time.monotonic() + 30.0
        while _planning_workers(svc.process.pid) in ([], [worker]) and time.monotonic() < end:
            time.sleep(0.02)
        assert _planning_workers(svc.process.pid) not in ([], [worker]), "the worker was replaced"
        after = [client.session_plan(sid, obs) for obs in APPROACH[3:]]
        fresh = open_session(client)
        reference = [client.session_plan(fresh, obs) for obs in APPROACH][3:]
        log = svc.log()
    local = crossing_cases.session(config)
    want = [local.step(crossing_cases.observation(obs)).to_dict() for obs in APPROACH][3:]
    for got, ref, loc in zip(after, reference, want, strict=True):
        assert got["status"] == ref["status"] == loc["status"], got["reason"]
        assert got["hidden"] == ref["hidden"] == loc["hidden"]
        assert got["trajectory"] == ref["trajectory"] == loc["trajectory"]
    left = {c["id"]: c for c in after[0]["hidden"]["crossings"]}["left"]
    lost = left["tracked"]  # c1, lost from view, is just beyond it, with its own bounds
    assert [b["id"] for b in lost] == ["c1"] and lost[0]["d_min"] == pytest.approx(4.0 - 1e-3)
    assert f"planning worker {worker} exited with -9" in log, log


def test_a_late_crossing_plan_brakes_and_shows_the_crossings_hidden_sets(strict):
    """The deadline's braking fallback reports the crossings as the plan would have: a
    session's hidden sets as its tracker holds them, a stateless plan's as its observation
    shows them."""
    local = crossing_cases.session({})
    with RestClient(strict.url) as client:
        sid = client.create_session(visibility=CREST, smoothing=False, crossings=CROSSINGS)["id"]
        try:
            for obs in APPROACH[:4]:
                got = client.session_plan(sid, obs)
                belief = local.observe(crossing_cases.observation(obs))
                assert got["status"] == "fallback" and "deadline" in got["reason"]
                assert got["hidden"]["crossings"] == [c.to_dict() for c in belief.crossings]
                assert got["trajectory"]["a"][0] == -5.0
            assert client.session(sid)["hidden"]["crossings"] == got["hidden"]["crossings"]
        finally:
            client.delete_session(sid)
        obs = APPROACH[2]
        got = client.plan(obs, visibility=CREST, smoothing=False, crossings=CROSSINGS)
    assert got["status"] == "fallback" and "deadline" in got["reason"]
    planner = crossing_cases.planner({})
    shown = planner.crossing_beliefs(crossing_cases.observation(obs))
    assert got["hidden"]["crossings"] == [c.to_dict() for c in shown]
    assert got["hidden"]["lower"] == obs["fov_end"] and got["hidden"]["tracked"] == []
