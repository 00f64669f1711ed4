"""Pieces of the service without a server: settings, flags, schemas, fallback, workers."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import multiprocessing
import os
import pickle
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future
from types import SimpleNamespace

import numpy as np
import orjson
import pytest
from starlette.requests import ClientDisconnect

from planner import EgoState, Observation, Planner, PlannerConfig, VehicleObs
from planner.crossing import in_zone_order
from planner.visibility import PAPER_CREST
from service.app import PlanRoutes
from service.convert import PlannerSpec, planner_spec
from service.errors import from_validation
from service.fallback import braking_plan
from service.main import settings_from_args
from service.schemas import ConfigIn
from service.settings import Settings
from service.workers import (
    READ_CHUNK,
    SPEC_SLOTS,
    PlanCosts,
    PlanPool,
    _Job,
    _plan_json,
    _Worker,
    _WorkerState,
    delivered,
    encode,
    send_whole,
    take_message,
    wire_job,
)
from tests.service import crossing_cases


def test_settings_read_hopeplan_environment_variables():
    s = Settings.from_env(
        {
            "HOPEPLAN_DEADLINE_MS": "150",
            "HOPEPLAN_ZENOH_MULTICAST": "true",
            "HOPEPLAN_PORT": "9001",
            "HOPEPLAN_ZENOH_PREFIX": "fleet/a",
        }
    )
    assert (s.deadline_ms, s.zenoh_multicast, s.port, s.zenoh_prefix) == (
        150.0,
        True,
        9001,
        "fleet/a",
    )
    assert Settings.from_env({}).zenoh_multicast is False


@pytest.mark.parametrize(
    "env",
    [
        {"HOPEPLAN_PORT": "eighty"},
        {"HOPEPLAN_ZENOH_MULTICAST": "maybe"},
        {"HOPEPLAN_DEADLINE_MS": "-1"},
        {"HOPEPLAN_ZENOH_PREFIX": "a/*"},
        {"HOPEPLAN_PORT": "70000"},
    ],
)
def test_bad_settings_name_the_flag_and_the_variable(env):
    (var,) = env
    flag = "--" + var.removeprefix("HOPEPLAN_").lower().replace("_", "-")
    with pytest.raises(ValueError, match=f"{flag} / {var}: "):
        Settings.from_env(env)


def test_settings_of_a_given_environment_ignore_the_processs(monkeypatch):
    monkeypatch.setenv("HOPEPLAN_PORT", "9001")
    assert Settings.from_env({}).port == 8000
    assert Settings.from_env().port == Settings().port == 9001


def test_every_setting_has_its_flag_and_the_old_spelling_still_works(monkeypatch):
    for name in Settings.model_fields:
        monkeypatch.delenv(f"HOPEPLAN_{name.upper()}", raising=False)
    assert settings_from_args(["--session-ttl-s", "5"]).session_ttl_s == 5.0
    assert settings_from_args(["--session-ttl", "7"]).session_ttl_s == 7.0
    monkeypatch.setenv("HOPEPLAN_DEADLINE_MS", "150")
    assert settings_from_args([]).deadline_ms == 150.0  # the environment over the default
    assert settings_from_args(["--deadline-ms", "90"]).deadline_ms == 90.0  # the flag over it
    with pytest.raises(SystemExit, match="--max-sessions / HOPEPLAN_MAX_SESSIONS"):
        settings_from_args(["--max-sessions", "0"])


def test_serve_flags(monkeypatch):
    monkeypatch.delenv("HOPEPLAN_PORT", raising=False)
    s = settings_from_args(
        [
            "--host",
            "127.0.0.1",
            "--port",
            "8123",
            "--zenoh-listen",
            "tcp/127.0.0.1:7999",
            "--zenoh-prefix",
            "x",
            "--workers",
            "1",
            "--deadline-ms",
            "50",
            "--zenoh-multicast",
        ]
    )
    assert (
        s.host,
        s.port,
        s.zenoh_listen,
        s.zenoh_prefix,
        s.workers,
        s.deadline_ms,
        s.zenoh_multicast,
    ) == ("127.0.0.1", 8123, "tcp/127.0.0.1:7999", "x", 1, 50.0, True)
    assert settings_from_args([]).port == 8000
    monkeypatch.setenv("HOPEPLAN_PORT", "8500")
    assert settings_from_args([]).port == 8500
    assert not settings_from_args(["--zenoh-listen", "none"]).zenoh_enabled


def test_wire_config_has_every_planner_config_field():
    assert set(ConfigIn.model_fields) == {f.name for f in dataclasses.fields(PlannerConfig)}


def test_validation_errors_name_fields_without_echoing_inputs():
    err = from_validation(
        [
            {
                "loc": ("body", "visibility", "crest", "r_max"),
                "msg": "Input should be a finite number",
                "type": "finite_number",
                "input": float("nan"),
            },
            {"loc": ("body", "visibility"), "msg": "bad", "type": "visibility_kind"},
            {"loc": ("body", 17), "msg": "Invalid JSON", "type": "json_invalid"},
        ]
    )
    doc = err.to_dict()
    assert [e["field"] for e in doc["errors"]] == ["visibility.r_max", "visibility.kind", "17"]
    assert doc["field"] == "visibility.r_max" and doc["status"] == 422
    orjson.dumps(doc)  # encodable: nothing of the input is in it


def test_braking_fallback_is_the_planners_own():
    cfg = PlannerConfig(horizon=6.0, dt_out=0.01)
    obs = Observation(2.0, EgoState(10.0, 12.0, 0.5), (VehicleObs("wall", 11.0, 0.0),), 60.0)
    want = Planner(cfg, smoothing=False).plan(obs).to_dict()
    assert want["status"] == "fallback"
    got = braking_plan(cfg, obs, 60.0, "late", 1.0)
    assert got["status"] == "fallback" and got["reason"] == "late"
    for k in ("t", "p", "v", "a", "j"):
        np.testing.assert_array_equal(got["trajectory"][k], want["trajectory"][k])
    assert got["hidden"] == {"lower": 60.0, "tracked": [], "crossings": []}
    nothing = braking_plan(cfg, obs, float("inf"), "x", 1.0)["hidden"]
    assert nothing == {"lower": None, "tracked": [], "crossings": []}


@pytest.fixture(params=[None, "asyncio", "uvloop"])
def reader_loop(request):
    """Where the pool reads results: its own thread (None), or an event loop (in a thread of
    its own here, as the service's is to the pool)."""
    if request.param is None:
        yield None
        return
    if request.param == "uvloop":
        uvloop = pytest.importorskip("uvloop")
        loop = uvloop.new_event_loop()
    else:
        loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    yield loop
    loop.call_soon_threadsafe(loop.stop)
    thread.join(5.0)
    loop.close()


def _pool(workers: int, loop) -> PlanPool:
    pool = PlanPool(workers)
    if loop is not None:
        pool.use_loop(loop)
    return pool


@contextlib.contextmanager
def _small_pool(reader_loop) -> Iterator[tuple[PlanPool, PlannerSpec, Observation]]:
    """One started worker, warmed up with a small contingency tree; closed after."""
    spec = planner_spec(
        "contingency", {"levels": 2, "bins": 4, "samples": 8}, {"kind": "crest"}, False
    )
    obs = Observation(0.0, EgoState(0.0, 10.0))
    pool = _pool(1, reader_loop)
    pool.start(warm_up=(spec, obs))
    try:
        yield pool, spec, obs
    finally:
        pool.close()


def test_pool_replaces_a_dead_worker_and_serves_the_fallback_meanwhile(reader_loop):
    with _small_pool(reader_loop) as (pool, spec, obs):
        ok = orjson.loads(pool.plan(spec, obs, None, 30.0, lambda r: b"{}").result())
        assert ok["status"] == "nominal"
        pool._workers[0].process.kill()
        pool._workers[0].process.join(5.0)
        body = pool.plan(spec, obs, None, 30.0, lambda r: orjson.dumps({"why": r})).result()
        assert (
            orjson.loads(body) == {"why": "the planning worker failed"}
            or orjson.loads(body)["status"] == "nominal"
        )
        end = time.monotonic() + 30.0
        while time.monotonic() < end:
            doc = orjson.loads(
                pool.plan(spec, obs, None, 30.0, lambda r: orjson.dumps({"why": r})).result()
            )
            if doc.get("status") == "nominal":
                break
        assert doc.get("status") == "nominal"


def test_a_killed_worker_is_reaped_and_logged_with_its_signal(reader_loop, caplog):
    with _small_pool(reader_loop) as (pool, _, _):
        pid = pool._workers[0].process.pid
        os.kill(pid, 9)  # not joined here: the pool must reap it itself
        end = time.monotonic() + 30.0
        while pool._workers[0].process.pid == pid and time.monotonic() < end:
            time.sleep(0.01)
        assert pool._workers[0].process.pid != pid  # replaced
        assert f"planning worker {pid} exited with -9" in caplog.text
        assert not os.path.exists(f"/proc/{pid}")  # reaped: no zombie left


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling policy")
def test_pool_workers_plan_at_low_priority_as_batch_processes():
    """Woken by a job, a worker must not preempt the transport thread that sent it."""
    pool = PlanPool(1, niceness=5)
    pool.start()
    try:
        pid = pool._workers[0].process.pid
        end = time.monotonic() + 30.0
        while os.sched_getscheduler(pid) != os.SCHED_BATCH and time.monotonic() < end:
            time.sleep(0.05)  # the child sets it as it starts
        assert os.sched_getscheduler(pid) == os.SCHED_BATCH
        assert os.getpriority(os.PRIO_PROCESS, pid) == min(
            19, os.getpriority(os.PRIO_PROCESS, 0) + 5
        )
    finally:
        pool.close()


def test_pool_results_larger_than_the_socket_buffer_arrive_whole(reader_loop):
    """A PLAN of 4801 samples (~0.26 MB of JSON, more than the worker connection's socket
    buffer of ~0.21 MB) is read whole, whatever the loop does to its descriptor, and it
    still carries the next job and result."""
    spec = planner_spec(
        "contingency",
        {"levels": 2, "bins": 4, "samples": 8, "horizon": 24.0, "dt_out": 0.005, "qp_dt": 0.1},
        {"kind": "crest"},
        False,
    )
    obs = Observation(0.0, EgoState(0.0, 10.0))
    pool = _pool(1, reader_loop)
    pool.start()
    try:
        for _ in range(2):
            body = pool.plan(spec, obs, None, 60.0, lambda r: r.encode()).result(timeout=60.0)
            doc = orjson.loads(body)
            assert len(body) > 250_000 and len(doc["trajectory"]["t"]) == 4801
    finally:
        pool.close()


def test_send_whole_frames_what_take_message_and_connection_recv_read():
    """The worker's framing is `Connection.send`'s: the pool's reader thread reads it with
    `Connection.recv`, the loop with `take_message` (the 8-byte form included)."""
    ours, theirs = multiprocessing.Pipe(duplex=True)
    with socket.socket(fileno=os.dup(theirs.fileno())) as out:
        send_whole(out, (1, True, b"x" * 70_000))
        assert ours.recv() == (1, True, b"x" * 70_000)
    ours.close()
    theirs.close()
    a, b = socket.socketpair()
    with a, b:
        send_whole(a, (2, False, ("field", "reason")))
        inbox = bytearray(b.recv(1 << 16))
    whole = bytes(inbox)
    assert take_message(bytearray(whole[:3])) is None  # not even the length yet
    assert take_message(bytearray(whole[:-1])) is None
    assert take_message(inbox) == (2, False, ("field", "reason")) and not inbox
    data = pickle.dumps((3, True, b""))
    big = bytearray(struct.pack("!i", -1) + struct.pack("!Q", len(data)) + data + b"next")
    assert take_message(big) == (3, True, b"") and big == b"next"
    for broken in (struct.pack("!i", -5), struct.pack("!i", 4) + b"junk"):
        with pytest.raises(ValueError):
            take_message(bytearray(broken))


def test_loop_reader_takes_a_result_written_in_pieces_and_never_blocks():
    """A result over 16 KiB is written in two parts, and a worker may be descheduled between
    them: the loop reads what is there and returns, and takes the message once it is whole."""
    pool = PlanPool(1)
    pool.use_loop(asyncio.new_event_loop())  # not running: only its bookkeeping is used
    ours, theirs = socket.socketpair()
    worker = _Worker.__new__(_Worker)  # no process: this test writes its side
    worker.queue, worker.pinned, worker.inbox, worker.reader = deque(), 0, bytearray(), ours
    worker.chunk = memoryview(bytearray(READ_CHUNK))
    job = _Job(7, ("plan",), time.monotonic() + 60.0, 60.0, lambda r: r.encode())
    worker.busy = job
    pool._workers = [worker]
    msg = pickle.dumps((7, True, b"x" * 50_000))
    frame = struct.pack("!i", len(msg)) + msg
    try:
        for piece in (frame[:2], frame[2:4], frame[4:30_000], frame[30_000:]):
            assert not job.future.done()
            theirs.sendall(piece)
            for _ in range(2):  # the second time nothing is pending
                reading = threading.Thread(target=pool._on_readable, args=(worker,), daemon=True)
                reading.start()
                reading.join(2.0)
                assert not reading.is_alive(), "the loop's read blocked"
        assert job.future.result(timeout=1.0) == b"x" * 50_000
        assert not worker.inbox and worker.busy is None
    finally:
        ours.close()
        theirs.close()
        pool._loop.close()


@pytest.mark.parametrize(
    "frame",
    [
        struct.pack("!i", -5) + b"x" * 8,  # a length no sender writes
        struct.pack("!i", 4) + b"junk",  # not a pickle
        struct.pack("!i", len(pickle.dumps("?"))) + pickle.dumps("?"),  # not a result
    ],
    ids=["bad-length", "bad-pickle", "not-a-result"],
)
def test_loop_reader_replaces_a_worker_that_sends_a_malformed_result(frame):
    """Its job gets the fallback at once and a fresh worker takes its place, instead of the
    frame jamming the worker's sessions for good."""
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    pool = PlanPool(1)
    pool.use_loop(loop)
    ours, theirs = socket.socketpair()
    worker = _Worker.__new__(_Worker)  # a worker whose side this test writes
    worker.queue, worker.pinned, worker.inbox, worker.reader = deque(), 0, bytearray(), ours
    worker.chunk = memoryview(bytearray(READ_CHUNK))
    worker.conn = SimpleNamespace(close=lambda: None)
    killed: list[bool] = []
    worker.process = SimpleNamespace(
        pid=0,
        exitcode=None,
        terminate=lambda: None,
        join=lambda timeout=None: None,
        is_alive=lambda: not killed,
        kill=lambda: killed.append(True),
    )
    job = _Job(3, ("plan",), time.monotonic() + 60.0, 60.0, lambda r: r.encode())
    worker.busy = job
    pool._workers = [worker]
    try:
        theirs.sendall(frame)
        loop.call_soon_threadsafe(pool._on_readable, worker)
        assert job.future.result(timeout=30.0) == b"the planning worker failed"
        assert pool._workers[0] is not worker and pool._workers[0].process.is_alive()
        assert killed == [True]  # the worker that wrote it is of no use: killed, not left
    finally:
        pool.close()
        theirs.close()
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        loop.close()


def test_pool_deadline_gives_the_fallback_in_time():
    # A plan far larger than its 5 ms deadline (the largest tree the bounds allow, ~seconds).
    spec = planner_spec(
        "contingency", {"levels": 8, "bins": 64, "samples": 256}, {"kind": "crest"}, False
    )
    obs = Observation(0.0, EgoState(0.0, 10.0))
    pool = PlanPool(1)
    pool.start()
    try:
        # The future resolves to the fallback long before the plan could have finished.
        body = pool.plan(spec, obs, None, 0.005, lambda r: r.encode()).result(timeout=2.0)
        assert body == b"planning missed its deadline of 5 ms"
    finally:
        pool.close()


class FakeClock:
    """A clock that moves only when the test moves it."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_expired_sessions_are_closed_even_without_new_sessions():
    from service.errors import NotFound
    from service.sessions import SessionStore

    clock = FakeClock()
    closed: list[str] = []
    store = SessionStore(10, 5.0, lambda s: closed.append(s.id), clock)
    spec = planner_spec("contingency", {}, {"kind": "crest"}, False)
    store.create(spec, lambda: 0, "a")
    store.create(spec, lambda: 0, "b")
    keep = store.create(spec, lambda: 0, "c")
    clock.now += 4.0
    keep.advance(Observation(0.0, EgoState(0.0, 1.0)))  # a use renews its lifetime
    assert store.get("a").id == "a" and closed == []  # 4 s unused of 5: still alive
    clock.now += 1.5
    assert store.get("c") is keep
    assert sorted(closed) == ["a", "b"] and len(store) == 1
    with pytest.raises(NotFound):
        store.get("a")
    assert keep.info(store.ttl)["expires_in"] == pytest.approx(3.5)
    clock.now += 3.6
    with pytest.raises(NotFound):  # the one asked for goes at once, whatever the purge interval
        store.get("c")
    assert closed == ["a", "b", "c"] and len(store) == 0


def test_a_full_store_makes_room_by_expiring_before_it_refuses():
    from service.errors import Unavailable
    from service.sessions import SessionStore

    clock = FakeClock()
    closed: list[str] = []
    store = SessionStore(2, 5.0, lambda s: closed.append(s.id), clock)
    spec = planner_spec("contingency", {}, {"kind": "crest"}, False)
    store.create(spec, lambda: 0, "a")
    clock.now += 3.0
    store.create(spec, lambda: 0, "b")
    with pytest.raises(Unavailable) as err:
        store.create(spec, lambda: 0, "c")
    assert err.value.field == "sessions"
    clock.now += 2.5  # "a" is 5.5 s unused, "b" 2.5 s
    store.create(spec, lambda: 0, "c")
    assert closed == ["a"] and len(store) == 2


# The planning routes' fast path (service.app.PlanRoutes), as raw ASGI ------------------------


class _RecordingService:
    """Stands in for PlanningService: records what it is asked to plan."""

    def __init__(self) -> None:
        self.asked: list[tuple[str | None, object]] = []

    def _answer(self, sid: str | None, what: object) -> Future[bytes]:
        self.asked.append((sid, what))
        done: Future[bytes] = Future()
        done.set_result(b'{"planned": true}')
        return done

    def plan(self, req: object) -> Future[bytes]:
        return self._answer(None, req)

    def session_plan(self, sid: str, obs: object) -> Future[bytes]:
        return self._answer(sid, obs)


_OBS = {"t": 0.2, "ego": {"p": 0.0, "v": 14.0, "a": 0.0}, "vehicles": []}


def _asgi(
    path: str, messages: list[dict[str, object]], method: str = "POST"
) -> tuple[_RecordingService, list[str], list[dict[str, object]]]:
    service = _RecordingService()
    owner = SimpleNamespace(state=SimpleNamespace(service=service))
    passed_on: list[str] = []

    async def fastapi(scope, receive, send) -> None:
        passed_on.append(scope["path"])

    routes = PlanRoutes(fastapi, owner, 1 << 20)
    pending = iter(messages)
    sent: list[dict[str, object]] = []

    async def receive() -> dict[str, object]:
        return next(pending)

    async def send(message: dict[str, object]) -> None:
        sent.append(message)

    scope = {
        "type": "http",
        "method": method,
        "path": path,
        "headers": [],
        "query_string": b"",
        "extensions": {},
    }
    asyncio.run(routes(scope, receive, send))
    return service, passed_on, sent


@pytest.mark.parametrize(
    ("path", "body", "sid"),
    [
        ("/v1/plan", {"observation": _OBS}, None),
        ("/v1/sessions/abc/plan", _OBS, "abc"),
    ],
)
def test_plan_routes_answer_both_planning_routes_themselves(path, body, sid):
    service, passed_on, sent = _asgi(path, [{"type": "http.request", "body": orjson.dumps(body)}])
    assert passed_on == []
    assert [s for s, _ in service.asked] == [sid]
    assert sent[0]["status"] == 200
    assert (b"content-type", b"application/json") in sent[0]["headers"]
    assert sent[1]["body"] == b'{"planned": true}'


def test_plan_routes_plan_nothing_for_a_client_gone_before_its_body_ends():
    messages = [
        {"type": "http.request", "body": orjson.dumps(_OBS), "more_body": True},
        {"type": "http.disconnect"},
    ]
    with pytest.raises(ClientDisconnect):
        _asgi("/v1/sessions/abc/plan", messages)


@pytest.mark.parametrize(
    ("path", "method"),
    [
        ("/v1/plan", "GET"),
        ("/v1/plan/", "POST"),
        ("/v1/sessions/a/b/plan", "POST"),
        ("/v1/sessions//plan", "POST"),
        ("/v1/sessions/" + "a" * 257 + "/plan", "POST"),
        ("/v1/sessions", "POST"),
    ],
)
def test_plan_routes_leave_everything_else_to_fastapi(path, method):
    service, passed_on, sent = _asgi(path, [], method)
    assert passed_on == [path] and service.asked == [] and sent == []


def test_jobs_carry_a_planner_spec_only_to_a_worker_that_lacks_it():
    """The pool mirrors the specs its worker keeps: over more configurations than a worker
    keeps, revisited, every job plans as one carrying its spec would, and a spec travels only
    on a first sighting or after its worker has let it go."""
    state, held = _WorkerState(), type(_WorkerState().specs)()
    obs = Observation(0.5, EgoState(0.0, 9.0, 0.2), (VehicleObs("lead", 30.0, 4.0),), 48.0)
    tiny = {"levels": 1, "bins": 1, "samples": 2}
    specs = [
        planner_spec("hope_only", {**tiny, "v_des": 5.0 + i / 10}, {"kind": "crest"}, False)
        for i in range(SPEC_SLOTS + 6)
    ]
    last = len(specs) - 1
    order = [*range(len(specs)), last, 0, 3, last - 1]
    carried = []
    for i in order:
        body = wire_job(("plan", None, specs[i], obs, None), held)
        carried.append(body[3] is not None)
        delivered(body, held)
        ok, doc = state.handle(body)
        assert ok, doc
        want = specs[i].build().plan(obs)
        assert orjson.loads(doc)["trajectory"]["p"] == want.trajectory.p.tolist()
    # First sightings carry it; the newest seen again does not; the oldest two had gone.
    assert carried == [True] * len(specs) + [False, True, True, False]
    assert list(held) == list(state.specs)


def test_plan_documents_are_written_from_the_arrays_as_from_their_lists():
    """The worker writes the trajectory's arrays directly: the bytes are those of the
    document with lists (nominal, smoothed and braking-fallback plans)."""
    obs = [
        Observation(0.0, EgoState(0.0, 14.0, 0.0), fov_end=50.0),
        Observation(1.2, EgoState(16.8, 13.9, -0.4), (VehicleObs("car-7", 41.0, 9.5),), 50.0),
        Observation(0.0, EgoState(0.0, 14.0, 0.0), fov_end=5.0),
    ]  # no branch: fallback
    statuses = set()
    for o in obs:
        for smoothing in (False, True):
            plan = Planner(smoothing=smoothing).plan(o)
            statuses.add(str(plan.status))
            assert encode(plan.to_dict(arrays=True)) == orjson.dumps(plan.to_dict())
            # What a worker sends: the same document (fresh planners plan alike), timings aside.
            sent = orjson.loads(_plan_json(Planner(smoothing=smoothing), o, None))
            want = plan.to_dict()
            for doc in (sent, want):
                doc["stats"].pop("plan_ms")
                doc["smoothing"].pop("solve_ms", None)
            assert sent == want
    assert statuses == {"nominal", "fallback"}


def _tiny_specs(n: int) -> list:
    tiny = {"levels": 1, "bins": 1, "samples": 2}
    return [
        planner_spec("hope_only", {**tiny, "v_des": 5.0 + i / 10}, {"kind": "crest"}, False)
        for i in range(n)
    ]


@pytest.mark.parametrize("workers", [0, 1], ids=["inline", "one-worker"])
def test_pools_plan_every_configuration_over_more_than_a_worker_keeps(workers):
    """Through the pool's own path (send, then mark delivered), more configurations than a worker
    keeps, revisited, each plan the document an in-process planner of that configuration
    gives."""
    obs = Observation(0.5, EgoState(0.0, 9.0, 0.2), (VehicleObs("lead", 30.0, 4.0),), 48.0)
    specs = _tiny_specs(SPEC_SLOTS + 4)
    pool = PlanPool(workers)
    pool.start()
    try:
        for i in [*range(len(specs)), 0, len(specs) - 1, 2]:
            doc = orjson.loads(pool.plan(specs[i], obs, None, 30.0, lambda r: b"late").result(30))
            want = specs[i].build().plan(obs)
            assert doc["status"] == "nominal"
            assert doc["trajectory"]["p"] == want.trajectory.p.tolist()
        held = pool._workers[0].specs if workers else pool._inline_specs
        assert list(held)[-3:] == [specs[0].key, specs[-1].key, specs[2].key]
        assert len(held) == SPEC_SLOTS
    finally:
        pool.close()


def test_a_worker_lacking_a_spec_gets_the_job_again_with_it():
    """Should the pool ever believe its worker holds a spec it does not, the worker says so
    and the pool sends the job again, with the spec: the plan is served, not the fallback."""
    obs = Observation(0.0, EgoState(0.0, 9.0, 0.0))
    spec = _tiny_specs(1)[0]
    pool = PlanPool(1)
    pool.start()
    try:
        pool._workers[0].specs[spec.key] = None  # a mirror gone wrong
        doc = orjson.loads(pool.plan(spec, obs, None, 30.0, lambda r: b'"fallback"').result(30))
        assert doc["status"] == "nominal"
        assert list(pool._workers[0].specs) == [spec.key]
    finally:
        pool.close()


def test_a_defect_in_a_planning_route_is_answered_with_the_json_500_document(caplog):
    class Broken:
        def plan(self, req):
            raise RuntimeError("a defect")

    owner = SimpleNamespace(state=SimpleNamespace(service=Broken()))
    routes = PlanRoutes(app=None, owner=owner, max_body_bytes=1 << 20)  # type: ignore[arg-type]
    body = orjson.dumps({"observation": {"t": 0, "ego": {"p": 0, "v": 1}, "fov_end": 40}})
    sent = []

    async def receive():
        return {"type": "http.request", "body": body, "more_body": False}

    async def send(message):
        sent.append(message)

    asyncio.run(routes({"type": "http", "method": "POST", "path": "/v1/plan"}, receive, send))
    assert sent[0]["status"] == 500
    assert dict(sent[0]["headers"])[b"content-type"] == b"application/json"
    doc = orjson.loads(sent[1]["body"])
    assert doc["status"] == 500 and doc["field"] == "service"
    assert "planning request failed" in caplog.text and "a defect" in caplog.text


def _heavy_and_light():
    heavy = planner_spec(
        "contingency", {"levels": 8, "bins": 64, "samples": 256}, {"kind": "crest"}, False
    )
    light = planner_spec(
        "contingency", {"levels": 2, "bins": 4, "samples": 8}, {"kind": "crest"}, False
    )
    return heavy, light, Observation(0.0, EgoState(0.0, 14.0))


def test_a_plan_that_could_only_be_late_is_answered_at_once_not_planned():
    heavy, light, obs = _heavy_and_light()
    pool = PlanPool(1)
    pool.start(warm_up=(light, obs))
    try:
        pool.plan(heavy, obs, None, None, lambda r: b"{}").result(timeout=60.0)  # builds it
        assert pool.costs.expected(heavy.key) == pool.costs.overall  # a build is no measure
        slow = pool.plan(heavy, obs, None, None, lambda r: b"{}").result(timeout=60.0)
        cost = pool.costs.expected(heavy.key)
        assert orjson.loads(slow)["status"] == "nominal" and cost > 0.0
        busy = pool.plan(heavy, obs, None, None, lambda r: b"{}")  # holds the only worker
        start = time.monotonic()
        # Queued behind it with less time than a plan of its kind takes: answered at its
        # turn, not handed to the worker (where it would have run past its deadline).
        late = pool.plan(heavy, obs, None, 30.0, lambda r: orjson.dumps({"why": r}))
        assert orjson.loads(busy.result(timeout=60.0))["status"] == "nominal"
        for _ in range(PlanCosts.KEEP):  # a plan of it takes a minute now
            pool.costs.add(heavy.key, 60.0)
        again = pool.plan(heavy, obs, None, None, lambda r: b"{}")  # the worker busy again
        doomed = pool.plan(heavy, obs, None, 5.0, lambda r: orjson.dumps({"why": r}))
        idle_first = pool.plan(light, obs, None, None, lambda r: b"{}")
        why = orjson.loads(doomed.result(timeout=10.0))["why"]
        assert why.startswith("no time left to plan before the deadline")
        assert time.monotonic() - start < 30.0
        assert orjson.loads(late.result(timeout=60.0))["status"] == "nominal"  # had time
        assert orjson.loads(again.result(timeout=60.0))["status"] == "nominal"
        assert orjson.loads(idle_first.result(timeout=60.0))["status"] == "nominal"
        # An idle worker plans whatever the estimate says (so that the estimate stays true).
        fresh = pool.plan(heavy, obs, None, 5.0, lambda r: orjson.dumps({"why": r}))
        assert orjson.loads(fresh.result(timeout=60.0))["status"] == "nominal"
        assert pool.outcomes["skipped_late"] == 1
        assert pool.status()["plans"]["skipped_late"] == 1
    finally:
        pool.close()


def test_a_session_s_newer_observation_supersedes_its_queued_older_one():
    heavy, light, obs = _heavy_and_light()
    pool = PlanPool(1)
    pool.start(warm_up=(light, obs))
    try:
        pool.open_session("s", heavy, 0).result(timeout=60.0)
        first = pool.plan(heavy, obs, None, None, lambda r: b"{}", ("s", 0))  # the worker's
        older = pool.plan(heavy, obs, None, 60.0, lambda r: orjson.dumps({"why": r}), ("s", 0))
        newer = pool.plan(heavy, obs, None, 60.0, lambda r: orjson.dumps({"why": r}), ("s", 0))
        why = orjson.loads(older.result(timeout=10.0))["why"]
        assert why == "superseded by a newer observation of the session"
        assert orjson.loads(first.result(timeout=60.0))["status"] == "nominal"
        assert orjson.loads(newer.result(timeout=60.0))["status"] == "nominal"
        assert pool.outcomes["superseded"] == 1 and pool.outcomes["nominal"] >= 2
    finally:
        pool.close()


def test_concurrent_creates_are_admitted_no_further_than_the_capacity():
    """Sixteen real-time creates at once, each session taking 0.3 of a worker (a plan
    measured at 60 ms, one per 0.2 s cycle), against 0.7 of one worker: two are admitted."""
    from service.core import PlanningService
    from service.errors import Unavailable
    from service.schemas import SessionCreate

    svc = PlanningService(Settings(workers=1, admit_utilisation=0.7, deadline_ms=200.0))
    svc.pool.start()
    try:
        req = SessionCreate(smoothing=False)
        for _ in range(svc.pool.costs.KEEP):
            svc.pool.costs.add(svc._spec(req).key, 0.06)
        start = threading.Barrier(16)
        admitted: list[str] = []
        refused: list[str] = []

        def create() -> None:
            start.wait()
            try:
                admitted.append(svc.create_session(req).result(30.0)["id"])
            except Unavailable as exc:
                refused.append(exc.message)

        threads = [threading.Thread(target=create) for _ in range(16)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60.0)
        assert len(admitted) == 2 and len(refused) == 14, (admitted, refused)
        assert all("at capacity" in r for r in refused)
        assert svc.status()["admitted_load"] == pytest.approx(0.6)
    finally:
        svc.close()


def _crossing_spec(smoothing: bool = False) -> PlannerSpec:
    return planner_spec(
        "contingency", {"levels": 3}, PAPER_CREST.to_dict(), smoothing, crossing_cases.CROSSINGS
    )


def test_a_planner_spec_carries_its_crossings_and_the_planner_orders_them():
    spec = _crossing_spec()
    assert [c.id for c in spec.crossings] == ["right", "left"]  # as given
    assert [c.id for c in in_zone_order(spec.crossings)] == ["left", "right"]  # by zone
    assert [c.id for c in spec.build().crossings] == ["left", "right"]
    assert spec.describe()["crossings"] == crossing_cases.CROSSINGS
    plain = planner_spec("contingency", {"levels": 3}, PAPER_CREST.to_dict(), False)
    assert plain.crossings == () and plain.describe()["crossings"] == []
    assert plain.key != spec.key
    # the key of a spec without crossings is what it was before there were any
    assert plain.key == json.dumps(
        [plain.config.to_dict(), plain.visibility.to_dict(), "contingency", False], sort_keys=True
    )


def test_a_crossing_job_crosses_to_its_worker_whole_and_plans_as_in_process():
    """The observation's crossings and the belief's (each crossing's hidden edge, speed limit,
    seen vehicles and warnings) go to the worker as plain values and come back as they were:
    the worker plans what an in-process session plans."""
    spec = _crossing_spec()
    local = crossing_cases.session({"levels": 3})
    state, held = _WorkerState(), type(_WorkerState().specs)()
    fast = crossing_cases.crossing_obs(
        1.0, 30.0, 10.0, {"id": "right", "vehicles": [{"id": "f", "d": 9.0, "v": 20.0}]}
    )
    for doc in [*crossing_cases.APPROACH, fast]:
        obs = crossing_cases.observation(doc)
        belief = local.observe(obs)
        body = wire_job(("plan", "s", spec, obs, belief), held)
        assert pickle.loads(pickle.dumps(body[4:])) == body[4:]  # plain values only
        delivered(body, held)
        ok, sent = state.handle(body)
        assert ok, sent
        want = local.planner.plan(obs, belief=belief).to_dict()
        got = orjson.loads(sent)
        assert got["hidden"] == want["hidden"] and got["warnings"] == want["warnings"]
        assert got["trajectory"]["p"] == want["trajectory"]["p"]
    assert [w["code"] for w in got["warnings"]] == ["speed_above_limit"]  # 20 m/s > 14 m/s
    assert {c["id"]: c["v_max"] for c in got["hidden"]["crossings"]} == {
        "left": 14.0,
        "right": 20.0,
    }


def test_the_braking_fallback_reports_a_beliefs_crossings():
    cfg = PlannerConfig()
    local = crossing_cases.session({})
    obs = crossing_cases.observation(crossing_cases.APPROACH[1])
    belief = local.observe(obs)
    got = braking_plan(cfg, obs, belief, "late", 1.0)
    assert got["hidden"]["crossings"] == [c.to_dict() for c in belief.crossings]
    assert [c["id"] for c in got["hidden"]["crossings"]] == ["left", "right"]
    assert got["trajectory"]["a"][0] == cfg.ego_limits.a_min
