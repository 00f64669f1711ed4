"""Campaign throughput, the Ray backend against the local one, side by side in one run:

    python -m benchmarks.campaign [--runs 40] [--rounds 3] [--seed 7] [--cpus N]

The same seeds on both backends, in alternating rounds (the machine's noise falls on both):
the rows must agree on every column a seed fixes. Throughput is runs per second from the
first row to the last of a round (steady state: Ray is started once, before the rounds, and
its start-up is printed on its own), per core: the local backend plans on one core, Ray on
`--cpus` (default: the machine's). Each process plans with one BLAS thread, as Ray's workers
do (OMP_NUM_THREADS=1): numpy's second thread would make the local backend ~3 % faster on two
cores, and no longer one core's work. Medians over the rounds, and their ratio.

A third line, `pool ×N`, runs the same rows in N plain processes (multiprocessing, no Ray):
what this machine gives per core with N cores busy, so that Ray's own share of the ratio can
be told from the machine's.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

from clients.sim import campaign as cmp  # noqa: E402
from clients.sim.sweep import FAMILIES  # noqa: E402

Backend = Callable[[Sequence[cmp.RunSpec], float | None], Iterator[dict[str, Any]]]


def round_of(backend: Backend, campaign: cmp.Campaign) -> tuple[float, float, dict]:
    """One campaign on `backend`: its steady throughput [runs/s], the mean time a run took
    [s], and its rows by key."""
    arrivals: list[float] = []

    def timed(specs: Sequence[cmp.RunSpec], timeout_s: float | None) -> Iterator[dict]:
        for row in backend(specs, timeout_s):
            arrivals.append(time.perf_counter())
            yield row

    with tempfile.TemporaryDirectory() as tmp:
        rows = cmp.run_campaign(campaign, Path(tmp), timed, progress=False)
    steady = (len(rows) - 1) / (arrivals[-1] - arrivals[0])
    run_s = statistics.fmean(r["seconds"] for r in rows)
    return steady, run_s, {(r["index"], r["planner"]): r for r in rows}


def pool_backend(pool: Any) -> Backend:
    def run(specs: Sequence[cmp.RunSpec], timeout_s: float | None) -> Iterator[dict]:
        yield from pool.imap_unordered(cmp.execute, specs)

    return run


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.campaign", description=__doc__)
    ap.add_argument("--runs", type=int, default=40, help="scenarios a round (× 2 planners)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    import ray

    campaign = cmp.Campaign(
        args.runs, args.seed, tuple(FAMILIES), ("safety_filter", "contingency"), True
    )
    start = time.perf_counter()
    cmp.start_ray(num_cpus=args.cpus)
    started = time.perf_counter() - start
    try:
        # Warm both (imports, the QP model built once per process) on a round of their own.
        warm = cmp.Campaign(2, args.seed + 1, ("crest",), ("contingency",), True)
        round_of(cmp.run_local, warm)
        warm_all = cmp.Campaign(2 * args.cpus, args.seed + 1, ("crest",), ("contingency",), True)
        round_of(cmp.run_ray, warm_all)
        pool = multiprocessing.get_context("spawn").Pool(args.cpus)
        on_pool = pool_backend(pool)
        round_of(on_pool, warm_all)
        local: list[tuple[float, float]] = []
        on_ray: list[tuple[float, float]] = []
        pooled: list[tuple[float, float]] = []
        same = total = 0
        for _ in range(args.rounds):
            l_rate, l_run, l_rows = round_of(cmp.run_local, campaign)
            r_rate, r_run, r_rows = round_of(cmp.run_ray, campaign)
            p_rate, p_run, _ = round_of(on_pool, campaign)
            local.append((l_rate, l_run))
            on_ray.append((r_rate / args.cpus, r_run))
            pooled.append((p_rate / args.cpus, p_run))
            total += len(l_rows)
            same += sum(
                all(l_rows[k].get(c) == r_rows[k].get(c) for c in cmp.DETERMINISTIC) for k in l_rows
            )
        pool.close()
    finally:
        ray.shutdown()
    print(
        f"campaign rounds: {args.runs} scenarios × 2 planners, seed {args.seed}, "
        f"{args.rounds} rounds; Ray ({args.cpus} CPUs) started in {started:.1f} s"
    )
    print(f"{'backend':<14} {'runs/s per core (rounds)':<30} {'median':>7} {'s a run':>8}")
    rows = (("local", local), (f"ray ×{args.cpus}", on_ray), (f"pool ×{args.cpus}", pooled))
    for name, got in rows:
        rates = " ".join(f"{r:.2f}" for r, _ in got)
        print(
            f"{name:<14} {rates:<30} {statistics.median(r for r, _ in got):7.2f} "
            f"{statistics.median(s for _, s in got):8.3f}"
        )

    def median(got: list[tuple[float, float]]) -> float:
        return statistics.median(r for r, _ in got)

    print(f"ray per core / local per core (medians): {median(on_ray) / median(local):.3f}")
    print(f"ray per core / pool per core (medians): {median(on_ray) / median(pooled):.3f}")
    print(f"pool per core / local per core (the machine): {median(pooled) / median(local):.3f}")
    print(f"rows equal on every seed-fixed column: {same}/{total}")


if __name__ == "__main__":
    main()
