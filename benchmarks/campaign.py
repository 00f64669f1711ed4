"""Campaign throughput, the Ray backend against the local one, side by side in one run:

    python -m benchmarks.campaign [--runs 40] [--rounds 3] [--seed 7] [--cpus N]

The same seeds on both backends, in alternating rounds (the machine's noise falls on both):
the rows must agree on every column a seed fixes. Throughput is runs per second in the steady
state: from the first row of a round to the row after which fewer runs remain than there are
cores (a campaign of thousands of runs has no such tail; a round's tail is one run's duration
on one core, and `busy` shows it). Ray is started once, before the rounds, and its start-up is
printed on its own. Throughput is per core: the local backend plans on one core, Ray on
`--cpus` (default: the machine's). Each process plans with one BLAS thread, as Ray's workers
do (OMP_NUM_THREADS=1): numpy's second thread would make the local backend ~3 % faster on two
cores, and no longer one core's work. Medians over the rounds.

A third line, `pool ×N`, runs the same rows in N plain processes (multiprocessing, no Ray):
what this machine gives per core with N cores busy, so that Ray's own share of the ratio can
be told from the machine's. On a shared machine the rates of whole rounds drift by ±15 %, so
the ratios are also given round by round (each round runs the three backends back to back,
in an order that alternates) and their median is the figure: a drift between rounds cancels.
The last line gives the ratio over whole rounds, start and tail included, for comparison.
`busy` is the share of the cores' time the runs themselves took (their `seconds` over wall
time × cores): below 1 where a core waited for work (start of a round, its tail, Ray's
scheduling); `s a run` above local's where runs themselves ran slower (the machine, or Ray's
daemons on the same cores).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

from clients.sim import campaign as cmp  # noqa: E402
from clients.sim.sweep import FAMILIES  # noqa: E402

Backend = Callable[[Sequence[cmp.RunSpec], float | None], Iterator[dict[str, Any]]]


@dataclass(frozen=True, slots=True)
class Round:
    rate: float  # steady throughput per core [runs/s], while every core has a run to do
    whole: float  # the round's throughput per core [runs/s], start and tail included
    run_s: float  # the mean time a run took [s]
    busy: float  # the runs' own time over wall time × cores
    rows: dict


def round_of(backend: Backend, campaign: cmp.Campaign, cores: int) -> Round:
    """One campaign on `backend`, which plans on `cores`."""
    arrivals: list[float] = []

    def timed(specs: Sequence[cmp.RunSpec], timeout_s: float | None) -> Iterator[dict]:
        for row in backend(specs, timeout_s):
            arrivals.append(time.perf_counter())
            yield row

    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rows = cmp.run_campaign(campaign, Path(tmp), timed, progress=False)
    # From the first row to the one after which fewer runs remain than there are cores: the
    # cores all had work throughout, as in a campaign far longer than a round.
    if len(rows) <= cores:
        raise SystemExit(f"a round of {len(rows)} runs on {cores} cores has no steady state")
    last = len(rows) - cores
    steady = last / (arrivals[last] - arrivals[0])
    work = sum(r["seconds"] for r in rows)
    return Round(
        steady / cores,
        len(rows) / ((arrivals[-1] - start) * cores),
        work / len(rows),
        work / ((arrivals[-1] - start) * cores),
        {(r["index"], r["planner"]): r for r in rows},
    )


def pool_backend(pool: Any) -> Backend:
    def run(specs: Sequence[cmp.RunSpec], timeout_s: float | None) -> Iterator[dict]:
        yield from pool.imap_unordered(cmp.execute, specs)

    return run


def main() -> None:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.campaign",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--runs", type=int, default=40, help="scenarios a round (× 2 planners)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    import ray

    n = args.cpus
    campaign = cmp.Campaign(
        args.runs, args.seed, tuple(FAMILIES), ("safety_filter", "contingency"), True
    )
    start = time.perf_counter()
    cmp.start_ray(num_cpus=n)
    started = time.perf_counter() - start
    names = ("local", f"ray ×{n}", f"pool ×{n}")
    got: dict[str, list[Round]] = {name: [] for name in names}
    same = total = 0
    try:
        pool = multiprocessing.get_context("spawn").Pool(n)
        backends: dict[str, Backend] = {
            names[0]: cmp.run_local,
            names[1]: cmp.run_ray,
            names[2]: pool_backend(pool),
        }
        cores = {names[0]: 1, names[1]: n, names[2]: n}
        # Warm all (imports, the QP model built once per process) on a round of their own.
        warm = cmp.Campaign(2 * n, args.seed + 1, ("crest",), ("contingency",), True)
        for name in names:
            round_of(backends[name], warm, cores[name])
        for k in range(args.rounds):
            order = names if k % 2 == 0 else names[::-1]
            for name in order:
                got[name].append(round_of(backends[name], campaign, cores[name]))
            local, on_ray = got[names[0]][-1].rows, got[names[1]][-1].rows
            total += len(local)
            same += sum(
                all(local[key].get(c) == on_ray[key].get(c) for c in cmp.DETERMINISTIC)
                for key in local
            )
        pool.close()
    finally:
        ray.shutdown()
    print(
        f"campaign rounds: {args.runs} scenarios × 2 planners, seed {args.seed}, "
        f"{args.rounds} rounds; Ray ({n} CPUs) started in {started:.1f} s"
    )
    head = ("backend", "runs/s per core (rounds)", "median", "s a run", "busy")
    print(f"{head[0]:<10} {head[1]:<34} {head[2]:>7} {head[3]:>8} {head[4]:>6}")
    for name in names:
        rates = " ".join(f"{r.rate:.2f}" for r in got[name])
        print(
            f"{name:<10} {rates:<34} {statistics.median(r.rate for r in got[name]):7.2f} "
            f"{statistics.median(r.run_s for r in got[name]):8.3f} "
            f"{statistics.median(r.busy for r in got[name]):6.2f}"
        )

    def ratios(a: str, b: str) -> str:
        each = [x.rate / y.rate for x, y in zip(got[a], got[b], strict=True)]
        return f"{statistics.median(each):.3f} (rounds: {' '.join(f'{r:.2f}' for r in each)})"

    print(f"ray per core / local per core, median of rounds: {ratios(names[1], names[0])}")
    print(f"ray per core / pool per core, median of rounds: {ratios(names[1], names[2])}")
    print(f"pool per core / local per core (the machine): {ratios(names[2], names[0])}")
    whole = [x.whole / y.whole for x, y in zip(got[names[1]], got[names[0]], strict=True)]
    print(
        "ray / local per core over whole rounds, start and tail included: "
        f"{statistics.median(whole):.3f} (rounds: {' '.join(f'{r:.2f}' for r in whole)})"
    )
    print(f"rows equal on every seed-fixed column: {same}/{total}")


if __name__ == "__main__":
    main()
