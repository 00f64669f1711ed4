"""Planning workers: CPU-bound plans run in child processes, so they never hold the GIL that
the HTTP and Zenoh transports of the service need.

Each session is pinned to one worker, which keeps that session's own `Planner` (its smoothing
QP warm-starts from the session's previous solution, so a session's plans depend on its own
history only — exactly as in-process). Stateless plans go to any free worker, which keeps a
small cache of planners by configuration.

`PlanPool.plan` returns a future that always resolves by the job's deadline: to the PLAN
document (JSON bytes, encoded in the worker) or, when the deadline passes first or the worker
fails, to the caller's fallback. A worker whose plan was abandoned finishes it (its result is
dropped) and is then reused. `workers=0` plans in one thread of this process instead (for
comparison: that is what starves the transports).

Results are read by a thread of the pool's own, or, after `use_loop`, by the service's event
loop (the service does this: it saves one thread hand-off per plan).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import gc
import heapq
import itertools
import logging
import math
import multiprocessing
import os
import pickle
import signal
import socket
import struct
import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np
import orjson

from planner import (
    Belief,
    BeliefWarning,
    ConfigError,
    EgoState,
    Observation,
    Planner,
    TrackedBound,
    VehicleObs,
)
from planner.crossing import CrossingBelief, CrossingObs, CrossingTracked, CrossingVehicle
from service.convert import PlannerSpec
from service.errors import InvalidInput, ServiceError, Unavailable

log = logging.getLogger("hopeplan.workers")

PLANNER_CACHE = 16
SPEC_SLOTS = 64  # planner specs a worker keeps by key (the pool mirrors which, to send keys)
READ_CHUNK = 1 << 16  # bytes the event loop reads from a worker at once (a PLAN is ~22 KB)
RECENT = 10.0  # [s] the window of the status's rates
TRIM_EVERY = 64  # sessions closed in a worker between giving freed memory back
KILL_AFTER = 2.0  # [s] a worker that ignores SIGTERM this long at shutdown is killed
STOPPING = "the service is stopping"
_FRAME = struct.Struct("!i")  # `multiprocessing.connection.Connection`'s message length
_BIG_FRAME = struct.Struct("!Q")


def encode(doc: dict[str, Any]) -> bytes:
    """Compact JSON; floats in their shortest exact form (numpy arrays too, written as the
    lists of their floats would be)."""
    return orjson.dumps(doc, option=orjson.OPT_SERIALIZE_NUMPY)


# The wire form of a plan job -------------------------------------------------------------------
#
# A job crosses to its worker as a pickle. Frozen dataclasses pickle through Python code, one
# call per object, which cost 70-90 µs a job each way in the service (cold caches after a plan),
# so a job carries plain values: the observation and the belief (their crossings too) as
# tuples, and the planner spec by its key once the worker has it. Both ends keep the same LRU
# of keys, updated in the same order (one connection), so the pool knows which keys its worker
# holds. Should they ever disagree, the worker answers SPEC_UNKNOWN and the pool forgets what
# it thought and sends the job again.

SPEC_UNKNOWN = ("spec", "the job's planner spec is unknown to its worker")


def remember(slots: OrderedDict[str, Any], key: str, value: Any = None) -> None:
    """Make `key` the most recent of `slots` (with `value`, if not None); beyond SPEC_SLOTS
    the oldest goes."""
    if value is not None or key not in slots:
        slots[key] = value
    slots.move_to_end(key)
    while len(slots) > SPEC_SLOTS:
        slots.popitem(last=False)


def wire_job(body: tuple[Any, ...], held: OrderedDict[str, Any]) -> tuple[Any, ...]:
    """The job `body` as sent to a worker that holds the spec keys in `held` (once it is
    sent, `delivered` records that)."""
    if body[0] != "plan":
        return body
    _, sid, spec, obs, hidden = body
    e = obs.ego
    plain = (
        obs.t,
        (e.p, e.v, e.a, e.lane, e.length),
        obs.fov_end,
        tuple((v.id, v.p, v.v, v.lane, v.length) for v in obs.vehicles),
        tuple(
            (c.id, c.seen, tuple((v.id, v.d, v.v, v.length) for v in c.vehicles))
            for c in obs.crossings
        ),
    )
    if isinstance(hidden, Belief):  # plain values too (see above)
        hidden = (
            hidden.lower,
            tuple((b.id, b.p_min, b.v_min, b.p_max, b.t_seen) for b in hidden.tracked),
            tuple((w.code, w.message) for w in hidden.warnings),
            tuple(
                (
                    c.id,
                    c.hidden,
                    c.v_max,
                    tuple((v.id, v.d, v.v, v.length) for v in c.vehicles),
                    c.warnings,
                    tuple((b.id, b.d_min, b.v_max, b.d_max, b.t_seen) for b in c.tracked),
                )
                for c in hidden.crossings
            ),
        )
    return "plan", sid, spec.key, None if spec.key in held else spec, plain, hidden


def delivered(wired: tuple[Any, ...], held: OrderedDict[str, Any]) -> None:
    """A `wire_job` message reached its worker: its spec key is now held there."""
    if wired[0] == "plan":
        remember(held, wired[2])


def _observation(plain: tuple[Any, ...]) -> Observation:
    t, ego, fov_end, vehicles, crossings = plain
    return Observation(
        t,
        EgoState(*ego),
        tuple(VehicleObs(*x) for x in vehicles),
        fov_end,
        tuple(
            CrossingObs(cid, tuple(CrossingVehicle(*v) for v in seen_vehicles), seen)
            for cid, seen, seen_vehicles in crossings
        ),
    )


def _hidden(plain: Any) -> float | Belief | None:
    """A job's hidden part from its wire form: None, a lower bound, or a session's belief."""
    if not isinstance(plain, tuple):
        return plain
    lower, tracked, warnings, crossings = plain
    return Belief(
        lower,
        tuple(TrackedBound(*b) for b in tracked),
        tuple(BeliefWarning(*w) for w in warnings),
        tuple(
            CrossingBelief(
                cid,
                h,
                v_max,
                tuple(CrossingVehicle(*v) for v in seen),
                notes,
                tuple(CrossingTracked(*b) for b in held),
            )
            for cid, h, v_max, seen, notes, held in crossings
        ),
    )


class _WorkerState:
    """What one worker holds: the planners of its sessions and a cache for stateless plans."""

    def __init__(self) -> None:
        self.sessions: dict[str, Planner] = {}
        self.cache: OrderedDict[str, Planner] = OrderedDict()
        self.specs: OrderedDict[str, PlannerSpec] = OrderedDict()  # mirrored by the pool
        self.closed = 0  # sessions closed so far

    def _cached(self, spec: PlannerSpec) -> Planner:
        planner = self.cache.get(spec.key)
        if planner is None:
            planner = self.cache[spec.key] = spec.build()
            while len(self.cache) > PLANNER_CACHE:
                self.cache.popitem(last=False)
        else:
            self.cache.move_to_end(spec.key)
        return planner

    def handle(self, msg: tuple[Any, ...]) -> tuple[bool, Any] | None:
        """One message → `(ok, payload)` (None for messages without a reply)."""
        kind = msg[0]
        if kind == "close":
            if self.sessions.pop(msg[1], None) is not None:
                self.closed += 1
                if self.closed % TRIM_EVERY == 0:
                    _give_back_memory()
            return None
        if kind == "plan":  # first, as the pool did when it sent this
            if msg[3] is None and msg[2] not in self.specs:
                return False, SPEC_UNKNOWN
            remember(self.specs, msg[2], msg[3])
        try:
            if kind == "open":
                _, sid, spec = msg
                self.sessions[sid] = spec.build()
                return True, b""
            _, sid, key, _, plain, hidden = msg
            spec, obs = self.specs[key], _observation(plain)
            if sid is None:
                planner = self._cached(spec)
            elif sid in self.sessions:
                planner = self.sessions[sid]
            else:  # e.g. this worker replaced a failed one
                planner = self.sessions[sid] = spec.build()
            return True, _plan_json(planner, obs, _hidden(hidden))
        except ConfigError as exc:
            return False, (exc.field, exc.reason)
        except Exception as exc:  # reported to the caller, who serves the fallback
            return False, ("", f"{type(exc).__name__}: {exc}")


def _give_back_memory() -> None:
    """Return the heap that closed sessions freed to the system (glibc keeps it otherwise: a
    worker's memory stayed at the most sessions it ever held); a no-op elsewhere."""
    gc.collect()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def _plan_json(planner: Planner, obs: Observation, hidden: float | Belief | None) -> bytes:
    """The PLAN document as JSON; a non-finite trajectory is an error (the caller falls back)."""
    plan = (
        planner.plan(obs, belief=hidden)
        if isinstance(hidden, Belief)
        else planner.plan(obs, hidden_lower=hidden)
    )
    tr = plan.trajectory
    if not all(np.isfinite(x).all() for x in (tr.t, tr.p, tr.v, tr.a, tr.j)):
        raise ArithmeticError("the planner returned a non-finite trajectory")
    return encode(plan.to_dict(arrays=True))


def _worker_main(conn: Connection, niceness: int) -> None:
    """A child process: handle messages until told to stop (None) or orphaned.

    It runs at a lower priority than the service's process, so that on a busy machine the
    transports are scheduled before planning, and as a batch process: woken by a job, it does
    not preempt the thread that sent it (which still has a reply to finish or a socket to
    read)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(niceness)
    with contextlib.suppress(OSError, AttributeError):  # Linux only
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    state = _WorkerState()
    out = socket.socket(fileno=os.dup(conn.fileno()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        job_id, body = msg
        reply = state.handle(body)
        if reply is not None:
            try:
                send_whole(out, (job_id, *reply))
            except OSError:
                return


def take_message(inbox: bytearray) -> Any:
    """The first whole message of `inbox` in `send_whole`'s framing, removed from it; None
    while it is not whole yet. Raises ValueError for bytes no sender writes."""
    if len(inbox) < 4:
        return None
    (size,) = _FRAME.unpack_from(inbox)
    head = 4
    if size == -1:
        if len(inbox) < 12:
            return None
        (size,) = _BIG_FRAME.unpack_from(inbox, 4)
        head = 12
    if size < 0:
        raise ValueError(f"a message length of {size}")
    if len(inbox) < head + size:
        return None
    try:
        msg = pickle.loads(inbox[head : head + size])
    except Exception as exc:
        raise ValueError(f"not a pickle: {type(exc).__name__}") from None
    if msg is None:
        raise ValueError("an empty message")
    del inbox[: head + size]
    return msg


def send_whole(sock: socket.socket, obj: Any) -> None:
    """`Connection.send`'s message (length, pickle) in one write, not two: the reader gets it
    whole at once, and a worker descheduled between two writes cannot delay a result."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    head = (
        _FRAME.pack(len(data))
        if len(data) <= 0x7FFFFFFF
        else _FRAME.pack(-1) + _BIG_FRAME.pack(len(data))
    )
    sock.sendall(head + data)


@dataclass(eq=False)
class _Job:
    job_id: int
    body: tuple[Any, ...]
    deadline: float  # monotonic time; inf: none (lock-step: the caller waits for the plan)
    timeout: float | None
    fallback: Callable[[str], bytes] | None  # None: an `open`, which fails instead
    future: Future[Any] = field(default_factory=Future)
    done: bool = False
    early: tuple[str, str] | None = None  # (why, outcome): answered now, without a plan
    started: float = 0.0  # monotonic time it went to a worker
    waited: bool = False  # it found its worker (or every worker) busy
    cold: bool = False  # its worker had to build the planner first: no measure of a plan

    @property
    def spec_key(self) -> str | None:
        """The planner spec's key of a plan job, else None."""
        if self.body[0] == "plan" and len(self.body) > 2:
            return getattr(self.body[2], "key", None)
        return None


class _Worker:
    def __init__(self, ctx: Any, niceness: int) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main, args=(child, niceness), daemon=True, name="hopeplan-planner"
        )
        self.process.start()
        child.close()
        self.busy: _Job | None = None
        self.queue: deque[_Job] = deque()
        self.pinned = 0
        self.inbox = bytearray()  # bytes read by the event loop, not yet a whole message
        # What the loop reads into: a buffer of its own, not a fresh (1 MiB) one per read,
        # whose allocation cost 50 µs of a result's hand-off (measured in the service).
        self.chunk = memoryview(bytearray(READ_CHUNK))
        self.specs: OrderedDict[str, None] = OrderedDict()  # the keys the process holds
        self.reader: socket.socket | None = None  # the loop's handle on `conn`, when watched

    def send(self, msg: Any) -> bool:
        """Send `msg`; False if the worker is gone (it is replaced once that is read)."""
        try:
            self.conn.send(msg)
        except (OSError, ValueError):
            return False
        return True


class PlanPool:
    """Planning workers with session affinity and per-job deadlines."""

    def __init__(self, workers: int, niceness: int = 5) -> None:
        if workers < 0:
            raise ValueError("workers must be ≥ 0")
        self.n_workers = workers
        self.niceness = niceness
        self._ctx = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._deadlines: list[tuple[float, int, _Job]] = []
        self._ids = itertools.count()
        self._workers: list[_Worker] = []
        self._shared: deque[_Job] = deque()
        self._closed = False
        self._threads: list[threading.Thread] = []
        self._inline: ThreadPoolExecutor | None = None
        self._inline_state = _WorkerState()
        self._inline_specs: OrderedDict[str, None] = OrderedDict()
        self._wake_r: Connection | None = None
        self._wake_w: Connection | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.costs = PlanCosts()
        self.outcomes: Counter[str] = Counter()  # how plans were answered, since the start
        self._recent: deque[tuple[float, str]] = deque()  # (time, outcome), the last RECENT s

    # Life cycle -----------------------------------------------------------------------------

    def use_loop(self, loop: asyncio.AbstractEventLoop) -> None:
        """Read the workers' results in `loop` (call before `start`) rather than in a thread
        of the pool's own: one thread hand-off less per plan, for callers in that loop."""
        self._loop = loop

    def start(self, warm_up: tuple[PlannerSpec, Observation] | None = None) -> None:
        """Start the workers; with `warm_up`, plan it once on each (so none starts cold)."""
        if self.n_workers == 0:
            self._inline = ThreadPoolExecutor(1, thread_name_prefix="hopeplan-plan")
        else:
            self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
            self._workers = [_Worker(self._ctx, self.niceness) for _ in range(self.n_workers)]
            if self._loop is not None:
                self._watch_all()
            else:
                self._threads.append(
                    threading.Thread(
                        target=self._read_loop, daemon=True, name="hopeplan-pool-reader"
                    )
                )
        self._threads.append(
            threading.Thread(
                target=self._deadline_loop, daemon=True, name="hopeplan-pool-deadlines"
            )
        )
        for t in self._threads:
            t.start()
        if warm_up is not None:  # twice on each: the second is warm, a first measure of cost
            spec, obs = warm_up
            for _ in range(2):
                futures = [
                    self._submit(("plan", None, spec, obs, None), 300.0, _no_fallback, i)
                    for i in range(max(self.n_workers, 1))
                ]
                for f in futures:
                    f.result()

    def close(self, timeout: float = 1.0) -> None:
        """Fail what is queued or running (503: the service is stopping), stop the workers
        (terminating those still busy after `timeout` s: what they compute is stale; killing
        those that do not end `KILL_AFTER` s later, e.g. a stopped process), join the
        threads. Bounded: it returns within about `timeout + KILL_AFTER + 1` s."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            jobs = list(self._shared) + [j for w in self._workers for j in w.queue]
            jobs += [w.busy for w in self._workers if w.busy is not None]
            self._shared.clear()
            for w in self._workers:
                w.queue.clear()
            self._cond.notify_all()
        for job in jobs:
            self._finish(job, None, STOPPING, Unavailable("service", STOPPING), False, "stopping")
        self._unwatch_all()  # before the workers exit: their ends are no failures to read
        for w in self._workers:
            w.send(None)
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(None)
        end = time.monotonic() + timeout
        for w in self._workers:
            w.process.join(max(0.0, end - time.monotonic()))
            if w.process.is_alive():
                w.process.terminate()
                w.process.join(KILL_AFTER)
            if w.process.is_alive():  # a stopped or wedged process ignores SIGTERM
                log.warning("planning worker %s did not stop: killed", w.process.pid)
                w.process.kill()
                w.process.join(1.0)
        for t in self._threads:
            t.join(max(0.1, end - time.monotonic()))
        if self._inline is not None:
            self._inline.shutdown(wait=True, cancel_futures=True)
        for w in self._workers:
            w.conn.close()
        for c in (self._wake_r, self._wake_w):
            if c is not None:
                c.close()

    def status(self) -> dict[str, Any]:
        """What the pool has done: plans per second over the last `RECENT` s by outcome,
        every outcome since the start, the measured plan cost and the workers' utilisation."""
        now = time.monotonic()
        with self._lock:
            while self._recent and self._recent[0][0] < now - RECENT:
                self._recent.popleft()
            recent = Counter(o for _, o in self._recent)
            busy = sum(w.busy is not None for w in self._workers)
            queued = len(self._shared) + sum(len(w.queue) for w in self._workers)
            total = dict(self.outcomes)
        rate = {k: round(v / RECENT, 2) for k, v in sorted(recent.items())}
        cost = self.costs.overall
        served = sum(v for k, v in recent.items() if k in ("nominal", "fallback", "intervention"))
        return {
            "workers": self.n_workers,
            "busy": busy,
            "queued": queued,
            "plan_ms": round(cost * 1e3, 2),
            "utilisation": round(served * cost / RECENT / max(self.n_workers, 1), 3),
            "plans_per_s": rate,
            "plans": total,
        }

    # Sessions -------------------------------------------------------------------------------

    def pin(self) -> int:
        """The worker for a new session: the one with the fewest sessions."""
        with self._lock:
            if not self._workers:
                return 0
            w = min(self._workers, key=lambda w: w.pinned)
            w.pinned += 1
            return self._workers.index(w)

    def open_session(
        self, sid: str, spec: PlannerSpec, worker: int, timeout: float = 10.0
    ) -> Future[None]:
        """Build the session's planner on its worker; the future raises InvalidInput if the
        planner refuses the configuration, Unavailable if it is not built within `timeout` s."""
        return self._submit(("open", sid, spec), timeout, None, worker)

    def close_session(self, sid: str, worker: int) -> None:
        with self._lock:
            if self._closed:
                return
            if self._inline is not None:
                self._inline.submit(self._inline_state.handle, ("close", sid))
                return
            w = self._workers[worker]
            w.pinned = max(0, w.pinned - 1)
            w.send((-1, ("close", sid)))

    # Plans ----------------------------------------------------------------------------------

    def plan(
        self,
        spec: PlannerSpec,
        obs: Observation,
        hidden: float | Belief | None,
        timeout: float | None,
        fallback: Callable[[str], bytes],
        session: tuple[str, int] | None = None,
    ) -> Future[bytes]:
        """Plan `obs` (for `session` = (id, worker), on its worker with its planner); the future
        resolves within `timeout` seconds, to `fallback(reason)` if the plan is late. Without
        a `timeout` it resolves when the plan is done (or its worker fails, or the pool
        stops)."""
        sid, worker = session if session is not None else (None, None)
        return self._submit(("plan", sid, spec, obs, hidden), timeout, fallback, worker)

    def _submit(
        self,
        body: tuple[Any, ...],
        timeout: float | None,
        fallback: Callable[[str], bytes] | None,
        worker: int | None,
    ) -> Future[Any]:
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        job = _Job(next(self._ids), body, deadline, timeout, fallback)
        with self._cond:
            closed = self._closed
            if not closed:
                if timeout is not None:
                    heapq.heappush(self._deadlines, (job.deadline, job.job_id, job))
                    if self._deadlines[0][2] is job:  # else the deadline thread wakes earlier
                        self._cond.notify()
                if self._inline is not None:
                    self._inline.submit(self._run_inline, job)
                elif worker is not None:
                    w = self._workers[worker]
                    if body[0] == "plan" and body[1] is not None:
                        self._supersede(w.queue, body[1])
                    job.waited = w.busy is not None or bool(w.queue)
                    w.queue.append(job)
                    self._pump(w)
                else:
                    idle = next((w for w in self._workers if w.busy is None and not w.queue), None)
                    job.waited = idle is None
                    self._shared.append(job)
                    if idle is not None:
                        self._pump(idle)
        if closed:
            self._finish(job, None, STOPPING, Unavailable("service", STOPPING), False, "stopping")
        return job.future

    def _pump(self, w: _Worker) -> None:
        """Give a free worker its oldest live job, else the oldest shared one (lock held)."""
        if w.busy is not None:
            return
        now = time.monotonic()
        for queue in (w.queue, self._shared):
            while queue:
                job = queue.popleft()
                if job.done:
                    continue
                key = job.spec_key
                if job.waited and key is not None and job.deadline < math.inf:
                    # It waited for a busy worker (an idle one always plans, and so keeps the
                    # measure of a plan's cost true); if it could only be late, it is not run.
                    cost = self.costs.expected(key)
                    if now + cost > job.deadline:
                        why = (
                            "no time left to plan before the deadline (a plan takes "
                            f"~{cost * 1e3:.0f} ms here now)"
                        )
                        self._answer_now(job, why, "skipped_late")
                        continue
                w.busy = job
                job.started = now
                body = wire_job(job.body, w.specs)
                job.cold = body[0] == "plan" and len(body) > 3 and body[3] is not None
                if w.send((job.job_id, body)):
                    delivered(body, w.specs)
                return

    def _answer_now(self, job: _Job, why: str, outcome: str) -> None:
        """Have the deadline thread answer `job` with its fallback now (lock held)."""
        job.early = (why, outcome)
        heapq.heappush(self._deadlines, (-math.inf, job.job_id, job))
        self._cond.notify()

    def _supersede(self, queue: deque[_Job], sid: str) -> None:
        """A session's newer observation makes its older ones that are still queued moot:
        answered now, not planned (lock held)."""
        for job in queue:
            if not job.done and not job.early and job.body[0] == "plan" and job.body[1] == sid:
                self._answer_now(
                    job, "superseded by a newer observation of the session", "superseded"
                )

    def _run_inline(self, job: _Job) -> None:
        if job.done:
            return
        body = wire_job(job.body, self._inline_specs)  # the workers' path, to plan the same
        delivered(body, self._inline_specs)
        reply = self._inline_state.handle(body)
        if reply is not None:
            self._reply(job, *reply)

    def _reply(self, job: _Job, ok: bool, payload: Any) -> None:
        if ok:
            self._finish(job, payload, "")
        else:
            field, reason = payload
            log.error("planning failed (%s): %s", field or "-", reason)
            self._finish(
                job,
                None,
                f"planning failed: {reason}",
                InvalidInput(
                    f"config.{field}"
                    if field and not field.startswith("visibility")
                    else field or "config",
                    reason,
                ),
                outcome="refused",
            )

    def _finish(
        self,
        job: _Job,
        result: Any,
        reason: str,
        error: ServiceError | None = None,
        fallback: bool = True,
        outcome: str = "other",
    ) -> None:
        """Resolve a job once: with its result, else with its fallback (or, without one or
        with `fallback` False, the error). A plan is counted under `outcome`, why it was not
        planned (`StatusOut.plans_per_s`), or with a result the planner's own status."""
        with self._lock:
            if job.done:
                return
            job.done = True
            if job.body[0] == "plan":
                if result is not None:
                    outcome = _status(result)
                self.outcomes[outcome] += 1
                self._recent.append((time.monotonic(), outcome))
        if result is not None:
            job.future.set_result(None if job.fallback is None else result)
            return
        if job.fallback is None or not fallback:
            job.future.set_exception(error or Unavailable("planner", reason))
            return
        try:
            job.future.set_result(job.fallback(reason))
        except Exception as exc:
            job.future.set_exception(exc)

    # Threads --------------------------------------------------------------------------------

    def _deadline_loop(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (
                    not self._deadlines or self._deadlines[0][0] > time.monotonic()
                ):
                    while self._deadlines and self._deadlines[0][2].done:
                        heapq.heappop(self._deadlines)  # finished: not waited for
                    if self._deadlines:
                        self._cond.wait(self._deadlines[0][0] - time.monotonic())
                    else:
                        self._cond.wait()
                if self._closed:
                    return
                _, _, job = heapq.heappop(self._deadlines)
            if job.early:
                self._finish(job, None, job.early[0], outcome=job.early[1])
                continue
            if not job.done and job.timeout is not None:
                if job.body[0] == "open":
                    why = f"its planning worker did not set the session up within {job.timeout:g} s"
                    busy = Unavailable("session", why, retry_after=max(1.0, job.timeout))
                    self._finish(job, None, why, busy)
                    continue
                why = f"planning missed its deadline of {job.timeout * 1e3:g} ms"
                self._finish(job, None, why, outcome="deadline")

    def _read_loop(self) -> None:
        wake = self._wake_r
        if wake is None:
            return
        while True:
            with self._lock:
                if self._closed:
                    return
                conns = {w.conn: w for w in self._workers}
            for conn in wait([*conns, wake], timeout=1.0):
                if conn is wake:
                    return
                self._receive(conns[conn])

    def _receive(self, worker: _Worker) -> None:
        """A worker's result is ready (its pool's reader thread): take it."""
        try:
            msg = worker.conn.recv()
        except (EOFError, OSError):
            self._replace(worker)
            return
        self._deliver(worker, msg)

    def _deliver(self, worker: _Worker, msg: tuple[int, bool, Any]) -> None:
        """Resolve the worker's job with its result, give it the next one."""
        job_id, ok, payload = msg
        with self._lock:
            job = worker.busy
            worker.busy = None
            key = job.spec_key if job is not None and job.job_id == job_id and ok else None
            if job is not None and key is not None and not job.cold:
                self.costs.add(key, time.monotonic() - job.started)
            if (
                job is not None
                and job.job_id == job_id
                and not ok
                and tuple(payload) == SPEC_UNKNOWN
            ):
                log.warning(
                    "planning worker %s lacked a planner spec: sending it again", worker.process.pid
                )
                worker.specs.clear()  # so each spec goes again once; the worker keeps it then
                worker.queue.appendleft(job)
                job = None
            if not self._closed:
                self._pump(worker)
        if job is not None and job.job_id == job_id:
            self._reply(job, ok, payload)

    # The event loop as the reader ------------------------------------------------------------
    #
    # The loop never blocks on a worker: it reads what is there (MSG_DONTWAIT) into the
    # worker's inbox and takes each whole message (the framing of `Connection.send`: a 4-byte
    # big-endian length, or -1 and an 8-byte one, then the pickle). Workers write a result in
    # one go (`send_whole`), but one larger than the socket's buffer still arrives in parts.

    def _in_loop(self, fn: Callable[[], None], timeout: float) -> None:
        """`fn()` in the loop's thread, now if this is it, else through the (running) loop;
        returns once it ran, raises what it raised, TimeoutError if the loop did not run it."""
        loop = self._loop
        if loop is None:
            return
        try:
            here = asyncio.get_running_loop() is loop
        except RuntimeError:
            here = False
        if here:
            fn()
            return
        done: Future[None] = Future()

        def run() -> None:
            try:
                fn()
            except Exception as exc:
                done.set_exception(exc)
            else:
                done.set_result(None)

        loop.call_soon_threadsafe(run)  # RuntimeError if the loop is closed
        done.result(timeout=timeout)

    def _for_each_worker_in_loop(self, fn: Callable[[_Worker], None], timeout: float) -> None:
        """`fn(worker)` for every worker, in the loop's thread (see `_in_loop`)."""

        def each() -> None:
            for w in self._workers:
                fn(w)

        self._in_loop(each, timeout)

    def _watch_all(self) -> None:
        try:
            self._for_each_worker_in_loop(self._watch, 30.0)
        except TimeoutError:
            raise RuntimeError(
                "the event loop did not take the planning workers (is it running?)"
            ) from None

    def _watch(self, worker: _Worker) -> None:
        """Have the loop read `worker`'s results (in the loop's thread)."""
        loop = self._loop
        with self._lock:  # sends happen under it: none sees the descriptor non-blocking
            if loop is None or self._closed or worker not in self._workers:
                return
            reader = socket.socket(fileno=os.dup(worker.conn.fileno()))
            worker.reader = reader
            loop.add_reader(reader.fileno(), self._on_readable, worker)
            # Some loops (uvloop) make a watched descriptor non-blocking, and with it the
            # connection it shares its open file with: sends must stay blocking (whole).
            os.set_blocking(reader.fileno(), True)

    def _on_readable(self, worker: _Worker) -> None:
        if worker.reader is None:
            return
        try:
            size = worker.reader.recv_into(worker.chunk, 0, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            size = 0
        if not size:  # the worker is gone
            self._replace(worker)
            return
        worker.inbox += worker.chunk[:size]
        while True:
            try:
                msg = take_message(worker.inbox)
                if msg is not None and not (isinstance(msg, tuple) and len(msg) == 3):
                    raise ValueError("not a result")
            except ValueError as exc:
                # Only a broken worker writes this: it is stopped and replaced (its job
                # gets the fallback), rather than left to jam its sessions.
                log.error(
                    "planning worker %s sent a malformed result (%s)", worker.process.pid, exc
                )
                worker.process.terminate()
                self._replace(worker)
                return
            if msg is None:
                return
            self._deliver(worker, msg)

    def _unwatch(self, worker: _Worker) -> None:
        """Stop reading `worker` (in the loop's thread)."""
        reader, worker.reader = worker.reader, None
        if reader is None or self._loop is None:
            return
        self._loop.remove_reader(reader.fileno())
        reader.close()

    def _unwatch_all(self) -> None:
        """Stop the loop reading the workers (waits for the loop up to 5 s)."""
        try:
            self._for_each_worker_in_loop(self._unwatch, 5.0)
        except RuntimeError:  # the loop is closed: it reads nothing
            pass
        except TimeoutError:
            log.error("the event loop did not stop reading the planning workers")

    def _replace(self, dead: _Worker) -> None:
        """A worker died: fail its job, start another in its place (sessions rebuild there)."""
        self._unwatch(dead)  # in the loop's thread, when the loop reads
        with self._lock:
            if self._closed:
                return  # told to stop: not a failure
            # Its pipe is closed (it has exited, or is about to) or wrote what no worker writes
            # (it is of no use): reap it, killed if need be, so that it leaves no zombie and its
            # exit status is known (a negative one is the signal).
            dead.process.join(0.1)
            if dead.process.is_alive():
                dead.process.kill()
                dead.process.join(1.0)
            log.error("planning worker %s exited with %s", dead.process.pid, dead.process.exitcode)
            job, dead.busy = dead.busy, None
            fresh = _Worker(self._ctx, self.niceness)
            fresh.queue, fresh.pinned = dead.queue, dead.pinned
            self._workers[self._workers.index(dead)] = fresh
            self._pump(fresh)
        if self._loop is not None:
            self._watch(fresh)  # in the loop's thread: only the loop replaces workers then
        dead.conn.close()
        if job is not None:
            self._finish(job, None, "the planning worker failed", outcome="worker_failed")


class PlanCosts:
    """What a plan costs a worker, measured: the median of the last `KEEP` times from sending
    a job to its result, per planner spec (and over all, for a spec not yet measured). Plans
    whose worker first built the planner are not measured; the median keeps an odd slow one
    (a rebuilt planner, a busy machine for a moment) from moving it."""

    KEEP = 9

    def __init__(self) -> None:
        self._by_spec: OrderedDict[str, deque[float]] = OrderedDict()
        self._all: deque[float] = deque(maxlen=4 * self.KEEP)

    def add(self, key: str, seconds: float) -> None:
        times = self._by_spec.pop(key, None) or deque(maxlen=self.KEEP)
        times.append(seconds)
        self._by_spec[key] = times  # the newest last
        while len(self._by_spec) > 4 * SPEC_SLOTS:
            self._by_spec.popitem(last=False)
        self._all.append(seconds)

    def expected(self, key: str) -> float:
        """Its measured cost [s], else the overall one (0 before any plan)."""
        times = self._by_spec.get(key) or self._all
        return float(np.median(times)) if times else 0.0

    @property
    def overall(self) -> float:
        return float(np.median(self._all)) if self._all else 0.0


def _status(result: Any) -> str:
    """The planner's status of a PLAN document (the first field `_plan_json` writes)."""
    head = bytes(result[:40]) if isinstance(result, bytes | bytearray) else b""
    for status in (b"nominal", b"fallback", b"intervention"):
        if head.startswith(b'{"status":"' + status):
            return status.decode()
    return "served"


def _no_fallback(reason: str) -> bytes:
    raise Unavailable("planner", reason)
