"""Transport benchmarks of `hopeplan serve` (printed figures, not timed tests).

- REST round trip minus plan time (p50/p99; target p50 ≤ 2 ms);
- Zenoh query round trip minus plan time (p50/p99; target p50 ≤ 1 ms);
- the floor in the same run: the same clients against an echo server on the same stack
  (`benchmarks.floor`) that answers the same PLAN at once, after an idle gap of the plan's
  length, and the service's overhead as a multiple of it; and a plain TCP echo of the same
  bytes, what the machine costs without the libraries;
- what planning does to the transports: `/healthz` latency while plans run, with planning
  workers (the design) and with plans in the service's own process (`--workers 0`);
- concurrent sessions served at 5 Hz over Zenoh with p99 latency ≤ 100 ms, at the default
  configuration and at a light one (which shows what the transport itself sustains).

All on loopback, each against a service started for it. `python -m benchmarks.transport
[--quick]`.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import orjson

from benchmarks.floor import recv_frame, send_frame
from clients.client.rest import RestClient
from clients.client.zenoh_client import ZenohClient
from clients.testing import RunningService, free_port, start_service, wait_ready

OBS: dict[str, Any] = {
    "t": 1.2,
    "ego": {"p": 16.8, "v": 13.9, "a": -0.4},
    "vehicles": [{"id": "car-7", "p": 41.0, "v": 9.5}],
    "fov_end": 50.0,
}
LIGHT = {"levels": 3, "bins": 8, "samples": 16}
TINY = {"levels": 1, "bins": 1, "samples": 2}  # a plan of ~0.2 ms: no idle time between calls
RATE_HZ = 5.0
_RUNS = itertools.count()
P99_LIMIT_MS = 100.0


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def round_trips(call: Callable[[], dict[str, Any]], n: int) -> dict[str, float]:
    """Round trip minus the plan time the service reports, in ms."""
    for _ in range(5):
        call()
    over, plan = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        doc = call()
        rt = (time.perf_counter() - t0) * 1e3
        over.append(rt - doc["stats"]["plan_ms"])
        plan.append(doc["stats"]["plan_ms"])
    return {"p50": _pct(over, 50), "p99": _pct(over, 99), "plan_p50": _pct(plan, 50), "n": n}


def idle_round_trips(call: Callable[[], Any], gap_ms: float, n: int) -> dict[str, float]:
    """Round trips of `call` (ms), each after `gap_ms` of idling, as a plan of that length
    leaves the transports idle."""
    for _ in range(5):
        call()
    lat = []
    for _ in range(n):
        time.sleep(gap_ms / 1e3)
        t0 = time.perf_counter()
        call()
        lat.append((time.perf_counter() - t0) * 1e3)
    return {"p50": _pct(lat, 50), "p99": _pct(lat, 99), "n": n}


@contextlib.contextmanager
def echo_server(body: bytes) -> Iterator[tuple[str, str, int]]:
    """`benchmarks.floor` in a process of its own: `(url, zenoh endpoint, TCP port)`."""
    port, zport, tport = free_port(), free_port(), free_port()
    with tempfile.TemporaryDirectory() as tmp:
        path, log_path = Path(tmp) / "plan.json", Path(tmp) / "echo.log"
        path.write_bytes(body)
        endpoint = f"tcp/127.0.0.1:{zport}"
        cmd = [
            sys.executable,
            "-m",
            "benchmarks.floor",
            "--port",
            str(port),
            "--zenoh-listen",
            endpoint,
            "--tcp-port",
            str(tport),
            "--body",
            str(path),
        ]
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=Path(__file__).resolve().parents[1],
            )
        echo = RunningService(f"http://127.0.0.1:{port}", endpoint, "hopeplan", proc, cmd, log_path)
        try:
            wait_ready(proc, echo.url, endpoint, timeout=30.0, log=echo.log)
            yield echo.url, endpoint, tport
        finally:
            echo.stop(10.0)


def floors(body: bytes, gap_ms: float, n: int) -> dict[str, dict[str, float]]:
    """The same clients against an echo server that answers `body` at once (no service behind
    it), after the same idle gap: what the machine and the libraries cost by themselves; and a
    plain TCP echo of the same bytes (`tcp`), what the machine costs without the libraries."""
    request = orjson.dumps({"observation": OBS})
    with (
        echo_server(body) as (url, endpoint, tport),
        RestClient(url) as rest,
        ZenohClient(endpoint) as z,
        socket.create_connection(("127.0.0.1", tport), timeout=10.0) as sock,
    ):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def tcp() -> None:
            send_frame(sock, request)
            if len(recv_frame(sock)) != len(body):
                raise ConnectionError("the TCP echo closed or answered short")

        return {
            "rest": idle_round_trips(lambda: rest.plan(OBS), gap_ms, n),
            "zenoh": idle_round_trips(lambda: z.plan(OBS), gap_ms, n),
            "tcp": idle_round_trips(tcp, gap_ms, n),
        }


def healthz_under_load(url: str, n: int, loaders: int = 2) -> dict[str, float]:
    """`/healthz` latency while `loaders` clients keep the planner busy."""
    stop = threading.Event()
    body = orjson.dumps({"observation": OBS})

    def load() -> None:
        with httpx.Client(base_url=url, timeout=30.0) as http:
            while not stop.is_set():
                http.post("/v1/plan", content=body, headers={"content-type": "application/json"})

    threads = [threading.Thread(target=load, daemon=True) for _ in range(loaders)]
    for t in threads:
        t.start()
    time.sleep(0.5)
    lat = []
    try:
        with httpx.Client(base_url=url, timeout=30.0) as http:
            for _ in range(n):
                t0 = time.perf_counter()
                http.get("/healthz")
                lat.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.01)
    finally:
        stop.set()
        for t in threads:
            t.join(30.0)
    return {"p50": _pct(lat, 50), "p99": _pct(lat, 99)}


def closed_loop_states() -> list[dict[str, Any]]:
    """The observations of the contingency planner's closed loop on `crest-free`, in order:
    realistic load (an ego that drove as planned), unlike made-up states whose trees die at
    once and plan in a fraction of the time."""
    from clients.sim.scenario import load_scenario
    from clients.sim.simulator import simulate

    trace = simulate(load_scenario("crest-free"), "contingency", record_observations=True)
    return [c["observation"] for c in trace["cycles"]]


def sessions_at_rate(
    client: ZenohClient,
    n: int,
    config: dict[str, Any],
    seconds: float,
    smoothing: bool,
    states: list[dict[str, Any]],
) -> dict[str, Any]:
    """`n` sessions each publishing an OBS every 1/RATE_HZ s for `seconds` (the closed-loop
    `states` in order); the latency from publication to the PLAN received."""
    tag = f"b{os.getpid()}x{n}r{next(_RUNS)}"
    ids = [f"{tag}-{i}" for i in range(n)]
    for sid in ids:
        client.create_session(sid, config=config, smoothing=smoothing)
    sent: dict[tuple[str, int], float] = {}
    got: dict[tuple[str, int], float] = {}
    late = [0]
    lock = threading.Lock()
    head = f"{client.prefix}/v1/sessions/"

    def on_plan(sample: Any) -> None:
        now = time.perf_counter()
        key = str(sample.key_expr)
        if not key.startswith(f"{head}{tag}-"):
            return
        doc = orjson.loads(sample.payload.to_bytes())
        k = round(doc["t0"] * RATE_HZ)
        with lock:
            got[(key[len(head) : -len("/plan")], k)] = now
            if "deadline" in doc.get("reason", ""):
                late[0] += 1

    sub = client.zenoh.declare_subscriber(f"{head}*/plan", on_plan)
    try:
        time.sleep(0.3)
        cycles = max(1, round(seconds * RATE_HZ))
        period = 1.0 / RATE_HZ
        start = time.perf_counter() + 0.05
        for k in range(cycles):
            for i, sid in enumerate(ids):
                due = start + k * period + i * period / n
                delay = due - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                obs = dict(states[k % len(states)], t=k * period)
                with lock:
                    sent[(sid, k)] = time.perf_counter()
                client.publish_observation(sid, obs)
        end = time.perf_counter() + 2.0
        while time.perf_counter() < end and len(got) < len(sent):
            time.sleep(0.02)
    finally:
        sub.undeclare()
        for sid in ids:
            client.delete_session(sid)
    with lock:
        lat = [(got[k] - t) * 1e3 if k in got else float("inf") for k, t in sent.items()]
        missing = sum(k not in got for k in sent)
    return {
        "n": n,
        "p50": _pct(lat, 50),
        "p99": _pct(lat, 99),
        "missing": missing,
        "late": late[0],
        "ok": missing == 0 and late[0] == 0 and _pct(lat, 99) <= P99_LIMIT_MS,
    }


def max_sessions(
    client: ZenohClient,
    config: dict[str, Any],
    smoothing: bool,
    ladder: list[int],
    seconds: float,
    states: list[dict[str, Any]],
    report: Callable[[str], None],
) -> tuple[int, list[dict[str, Any]]]:
    best, rows = 0, []
    for n in ladder:
        row = sessions_at_rate(client, n, config, seconds, smoothing, states)
        rows.append(row)
        report(
            f"    {n:4d} sessions: p50 {row['p50']:7.1f} ms  p99 {row['p99']:7.1f} ms  "
            f"late {row['late']}  missing {row['missing']}  {'ok' if row['ok'] else 'over'}"
        )
        if not row["ok"]:
            break
        best = n
    return best, rows


def run(report: Callable[[str], None] = print, quick: bool = False) -> dict[str, Any]:
    """Measure and print the transport figures; returns them."""
    n = 40 if quick else 300
    seconds = 2.0 if quick else 5.0
    out: dict[str, Any] = {"cores": len(os.sched_getaffinity(0))}
    report(f"hopeplan transports ({out['cores']} cores, loopback)")
    with start_service() as svc, RestClient(svc.url) as rest, ZenohClient(svc.zenoh) as z:
        out["rest"] = round_trips(lambda: rest.plan(OBS), n)
        out["zenoh"] = round_trips(lambda: z.plan(OBS), n)
        plan_doc = rest.plan(OBS)
        out["rest_tiny"] = round_trips(lambda: rest.plan(OBS, config=TINY, smoothing=False), n)
        out["zenoh_tiny"] = round_trips(lambda: z.plan(OBS, config=TINY, smoothing=False), n)
        out["healthz_under_load_workers"] = healthz_under_load(svc.url, n // 2)
        report("  round trip minus plan time   p50 ms   p99 ms   (plan p50 ms)  target p50")
        for key, target in (("rest", 2.0), ("zenoh", 1.0)):
            r = out[key]
            report(
                f"    {key:<26} {r['p50']:7.2f}  {r['p99']:7.2f}   ({r['plan_p50']:6.1f})"
                f"        ≤ {target:g}"
            )
        report("    back to back (a ~0.2 ms plan, so no idle wake-up in between):")
        for key in ("rest_tiny", "zenoh_tiny"):
            r = out[key]
            report(f"    {key:<26} {r['p50']:7.2f}  {r['p99']:7.2f}   ({r['plan_p50']:6.1f})")
        report(f"  sessions at {RATE_HZ:g} Hz (Zenoh pub/sub), p99 ≤ {P99_LIMIT_MS:g} ms:")
        states = closed_loop_states()  # one closed loop's observations, for every ladder
        report("    default configuration:")
        ladder = [1, 2, 4, 8, 16, 24, 32, 40, 50, 56, 64, 72] if not quick else [1, 2, 4, 8]
        out["sessions_default"], out["sessions_default_rows"] = max_sessions(
            z, {}, True, ladder, seconds, states, report
        )
        report(f"    light configuration {LIGHT}, no smoothing:")
        ladder = [8, 16, 32, 50, 64, 96, 128, 160, 192] if not quick else [8, 16, 32, 50]
        out["sessions_light"], out["sessions_light_rows"] = max_sessions(
            z, LIGHT, False, ladder, seconds, states, report
        )
    gap = out["rest"]["plan_p50"]
    out["floor"] = floors(orjson.dumps(plan_doc), gap, n)
    report(
        f"  the floor: an echo server on the same stack answering the same PLAN at once, "
        f"after the same idle gap ({gap:.1f} ms)"
    )
    for key in ("rest", "zenoh"):
        f, r = out["floor"][key], out[key]
        report(
            f"    {key + ' echo':<26} {f['p50']:7.2f}  {f['p99']:7.2f}   service overhead / "
            f"floor (p50): {r['p50'] / f['p50']:.2f}"
        )
    f = out["floor"]["tcp"]
    report(f"    {'tcp echo (no library)':<26} {f['p50']:7.2f}  {f['p99']:7.2f}")
    with (
        start_service(["--workers", "0"]) as svc,
        RestClient(svc.url) as rest,
        ZenohClient(svc.zenoh) as z,
    ):
        out["rest_inline"] = round_trips(lambda: rest.plan(OBS), n)
        out["zenoh_inline"] = round_trips(lambda: z.plan(OBS), n)
        out["healthz_under_load_inline"] = healthz_under_load(svc.url, n // 2)
    report("  the same with plans in the service process (--workers 0):")
    for key in ("rest_inline", "zenoh_inline"):
        r = out[key]
        report(f"    {key:<26} {r['p50']:7.2f}  {r['p99']:7.2f}   ({r['plan_p50']:6.1f})")
    report("  /healthz while plans run      p50 ms   p99 ms")
    for key, label in (
        ("healthz_under_load_workers", "planning workers"),
        ("healthz_under_load_inline", "in the service process"),
    ):
        r = out[key]
        report(f"    {label:<26} {r['p50']:7.2f}  {r['p99']:7.2f}")
    report(
        f"  concurrent sessions at {RATE_HZ:g} Hz with p99 ≤ {P99_LIMIT_MS:g} ms: "
        f"{out['sessions_default']} (default configuration), "
        f"{out['sessions_light']} (light configuration)"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples, shorter runs")
    run(quick=ap.parse_args(argv).quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
