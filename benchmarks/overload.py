"""Real-time sessions at 5 Hz over Zenoh against one service, at several loads, in one run:

    python -m benchmarks.overload [N ...] [--seconds 12] [-- SERVICE FLAGS]

For each N (default 10 20 24 30): a fresh `hopeplan serve --workers 2` (plus SERVICE FLAGS,
e.g. `--admit-utilisation 0` for no admission control), N sessions asked for (smoothing on,
the service's deadline), each fed the closed loop's observations at 5 Hz, staggered over the
cycle. Prints how many were admitted and refused (503), the nominal plans served per second,
and the share of nominal plans of the worst and the median admitted session.
"""

from __future__ import annotations

import argparse
import collections
import threading
import time
from typing import Any

import orjson

from benchmarks.transport import RATE_HZ, closed_loop_states
from clients.client.errors import ServiceError
from clients.client.zenoh_client import ZenohClient
from clients.testing import start_service


def run(n: int, seconds: float, extra: list[str], states: list[dict[str, Any]]) -> None:
    with start_service(["--workers", "2", *extra]) as svc, ZenohClient(svc.zenoh) as z:
        ids, refused = [], 0
        for i in range(n):
            sid = f"load{n}-{i}"
            try:
                z.create_session(sid, smoothing=True)
                ids.append(sid)
            except ServiceError as exc:
                if exc.status != 503:
                    raise
                refused += 1
        per: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        lock = threading.Lock()
        head = f"{z.prefix}/v1/sessions/"

        def on_plan(sample: Any) -> None:
            key = str(sample.key_expr)
            doc = orjson.loads(sample.payload.to_bytes())
            with lock:
                per[key[len(head) : -len("/plan")]][doc["status"]] += 1

        sub = z.zenoh.declare_subscriber(f"{head}*/plan", on_plan)
        time.sleep(0.3)
        period, cycles = 1.0 / RATE_HZ, round(seconds * RATE_HZ)
        start = time.perf_counter() + 0.05
        for k in range(cycles):
            for i, sid in enumerate(ids):
                wait = start + k * period + i * period / max(len(ids), 1) - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                z.publish_observation(sid, dict(states[k % len(states)], t=k * period))
        time.sleep(2.0)
        sub.undeclare()
        with lock:
            shares = sorted(per[s]["nominal"] / cycles for s in ids)
            nominal = sum(per[s]["nominal"] for s in ids)
    worst = f"{shares[0]:.1%}" if shares else "-"
    median = f"{shares[len(shares) // 2]:.1%}" if shares else "-"
    print(
        f"{n:3d} asked: {len(ids)} admitted, {refused} refused (503); nominal plans/s "
        f"{nominal / seconds:.1f}; nominal share of an admitted session: worst {worst}, "
        f"median {median}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.overload", description=__doc__)
    ap.add_argument("sessions", nargs="*", type=int, default=[10, 20, 24, 30])
    ap.add_argument("--seconds", type=float, default=12.0)
    args, extra = ap.parse_known_args()
    extra = [a for a in extra if a != "--"]
    states = closed_loop_states()
    for n in args.sessions:
        run(n, args.seconds, extra, states)


if __name__ == "__main__":
    main()
