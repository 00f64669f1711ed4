"""Safety campaigns: the sweep's closed loops by the thousand, on this machine or on a Ray
cluster, kept run by run, resumable, with a report.

    hopeplan sweep --runs 2000 --seed 7 --out results/campaign
    hopeplan sweep --runs 100000 --backend ray --ray-address HEAD:6379 --out results/big
    hopeplan sweep --report results/campaign

Every run has a seed of its own, derived from the campaign's seed and the run's index: its
scenario is the family's (`clients.sim.sweep.FAMILIES`) drawn from that seed, and the loop is
lock-step with no wall clock in it (the smoothing's time limit is set to its largest,
`QP_TIME_LIMIT`, so that a busy machine cannot change a plan), so a finished run's figures
(the columns of `DETERMINISTIC`) depend on nothing but its seed, on either backend — as far as
the machines compute floating point alike. Runs go to `OUT/runs.jsonl`, one JSON object a line, as
they finish (pandas, polars and duckdb read it); `OUT/campaign.json` holds what the campaign is,
so that running the same command again resumes it, redoing no finished run. A failing run's
scenario is written to `OUT/scenarios/`, to replay with `hopeplan simulate`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from clients.sim.audit import audit_trace
from clients.sim.errors import ScenarioError
from clients.sim.scenario import Scenario, scenario_from_dict
from clients.sim.simulator import finite_json, simulate
from clients.sim.sweep import FAMILIES, check_trace

QP_TIME_LIMIT = 10.0  # [s] the planner's largest: no smoothing solve of a campaign is cut short
RUNS_FILE = "runs.jsonl"
LOCK_FILE = ".lock"
CAMPAIGN_FILE = "campaign.json"
SCENARIO_DIR = "scenarios"
# The columns a run's seed fixes (the rest are timings of the machine that ran it).
DETERMINISTIC = (
    "index",
    "seed",
    "family",
    "planner",
    "smoothing",
    "result",
    "problems",
    "collision",
    "zone_conflict",
    "audit_violations",
    "min_gap",
    "min_a",
    "jerk_cost",
    "mean_v",
    "fallbacks",
    "interventions",
    "cycles",
)


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One closed loop of a campaign: the `index`-th scenario (of `family`, drawn from `seed`)
    driven by `planner`."""

    index: int
    seed: int
    family: str
    planner: str
    smoothing: bool = True

    @property
    def key(self) -> tuple[int, str]:
        return (self.index, self.planner)

    def scenario(self) -> Scenario:
        """The run's scenario, its planner's smoothing given all the time it needs."""
        drawn = FAMILIES[self.family](np.random.default_rng(self.seed)).to_dict()
        drawn["planner"] = {**drawn["planner"], "qp_time_limit": QP_TIME_LIMIT}
        return scenario_from_dict(drawn)


def run_seed(campaign_seed: int, index: int) -> int:
    """The seed of run `index` (64 bits: no two runs of a campaign of 10⁶ share one but by a
    chance of ~3e-8), from the entropy of (campaign seed, index)."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1, np.uint64)[0])


def plan_runs(
    runs: int, seed: int, families: Sequence[str], planners: Sequence[str], smoothing: bool
) -> list[RunSpec]:
    """The campaign's runs: scenario `i` is of family `families[i % len(families)]`, driven by
    every planner."""
    return [
        RunSpec(i, run_seed(seed, i), families[i % len(families)], planner, smoothing)
        for i in range(runs)
        for planner in planners
    ]


class RunTimeout(BaseException):
    """A run's time is up. Not an Exception: the planner's own handlers (a failed smoothing
    solve serves the branch) must not swallow it and carry on without a limit."""


@contextlib.contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Raise RunTimeout after `seconds` of wall time (in the main thread, where signals are
    delivered — Ray runs tasks there; elsewhere no limit)."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expired(signum: int, frame: Any) -> None:
        raise RunTimeout(f"did not finish within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def execute(spec: RunSpec, timeout_s: float | None = None) -> dict[str, Any]:
    """One run's row: its spec, `result` (passed, failed, error, timeout), the problems found
    (`clients.sim.sweep.check_trace`) and the trace's figures. Never raises for the run's own
    failures: a run is never lost."""
    row: dict[str, Any] = asdict(spec)
    start = time.perf_counter()
    try:
        with _time_limit(timeout_s):
            trace = simulate(spec.scenario(), spec.planner, smoothing=spec.smoothing)
            audit = audit_trace(trace)
            problems = check_trace(trace, audit)
    except RunTimeout as exc:
        row.update(result="timeout", problems=[str(exc)])
    except Exception as exc:  # the run's failure, recorded with its seed
        row.update(result="error", problems=[f"{type(exc).__name__}: {exc}"])
    else:
        s = trace["summary"]
        plan_ms = [c["plan_ms"] for c in trace["cycles"]]
        row.update(
            result="failed" if problems else "passed",
            problems=problems,
            collision=s["collision"],
            zone_conflict=s.get("zone_conflict"),  # None: no crossings
            audit_violations=len(audit),
            min_gap=s["min_gap"],
            min_a=s["min_a"],
            jerk_cost=s["jerk_cost"],
            mean_v=s["mean_v"],
            fallbacks=s["fallbacks"],
            interventions=s["interventions"],
            cycles=len(plan_ms),
            plan_ms_p50=float(np.percentile(plan_ms, 50)) if plan_ms else None,
            plan_ms_p99=float(np.percentile(plan_ms, 99)) if plan_ms else None,
        )
    row["seconds"] = time.perf_counter() - start
    row["host"] = os.uname().nodename
    row["pid"] = os.getpid()
    return finite_json(row)


# Backends: each yields rows as runs finish, in any order. ----------------------------------


def run_local(specs: Iterable[RunSpec], timeout_s: float | None) -> Iterator[dict[str, Any]]:
    """In this process, one run after another."""
    for spec in specs:
        yield execute(spec, timeout_s)


def start_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to the Ray cluster at `address`, or start one on this machine with `num_cpus`
    (default: its cores), on loopback, without the dashboard or usage reports."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reporting home
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            log_to_driver=False,
            _node_ip_address="127.0.0.1",
        )


def run_ray(
    specs: Sequence[RunSpec],
    timeout_s: float | None,
    address: str | None = None,
    num_cpus: int | None = None,
) -> Iterator[dict[str, Any]]:
    """Each run a Ray task (one CPU), a bounded number in flight; a task Ray loses (its worker
    died, retries spent) is a row with result `error`. Uses the Ray this process is connected
    to, else `start_ray(address, num_cpus)` for the campaign's time. Ray's workers stay up
    between tasks, so each builds the planner's QP model once."""
    import ray

    owned = not ray.is_initialized()
    if owned:
        start_ray(address, num_cpus)
    try:
        task = ray.remote(num_cpus=1, max_retries=1)(execute)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending: dict[Any, RunSpec] = {}
        todo = iter(specs)
        while True:
            while len(pending) < 4 * cpus and (spec := next(todo, None)) is not None:
                pending[task.remote(spec, timeout_s)] = spec
            if not pending:
                return
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                spec = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # the task itself was lost
                    row = asdict(spec)
                    row.update(result="error", problems=[f"{type(exc).__name__}: {exc}"])
                    yield row
    finally:
        if owned:
            ray.shutdown()


# The campaign: what it is, what is done, progress. ----------------------------------------


@dataclass(frozen=True, slots=True)
class Campaign:
    runs: int
    seed: int
    families: tuple[str, ...]
    planners: tuple[str, ...]
    smoothing: bool = True

    def specs(self) -> list[RunSpec]:
        return plan_runs(self.runs, self.seed, self.families, self.planners, self.smoothing)

    def identity(self) -> dict[str, Any]:
        """What a resumed campaign must share with the one it continues (`runs` may grow)."""
        return {
            "seed": self.seed,
            "families": list(self.families),
            "planners": list(self.planners),
            "smoothing": self.smoothing,
        }


def read_rows(out: Path) -> list[dict[str, Any]]:
    """The runs recorded in `out`, one row per (index, planner): the last recorded (a run that
    raised or timed out is run again when the campaign resumes)."""
    path = out / RUNS_FILE
    if not path.exists():
        return []
    rows: dict[tuple[int, str], dict[str, Any]] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            raise ScenarioError(f"{path}:{n}: not a JSON row") from None
        rows[(row["index"], row["planner"])] = row
    return list(rows.values())


RETRIED = ("error", "timeout")  # results of the machine, not of the run: resuming retries them


def _prepare(out: Path, campaign: Campaign) -> set[tuple[int, str]]:
    """Make `out` this campaign's (or check that it already is); the keys of finished runs."""
    meta = out / CAMPAIGN_FILE
    if meta.exists():
        had = json.loads(meta.read_text(encoding="utf-8"))
        if {k: had.get(k) for k in campaign.identity()} != campaign.identity():
            raise ScenarioError(
                f"{out} holds another campaign ({json.dumps(had)}); resume it with the same "
                "--seed, --families, --planner and smoothing, or choose another --out"
            )
        runs = max(campaign.runs, int(had.get("runs", 0)))
    else:
        runs = campaign.runs
    from planner import __version__

    doc = {**campaign.identity(), "runs": runs, "version": __version__}
    _write_atomic(meta, json.dumps(doc, indent=1) + "\n")
    path = out / RUNS_FILE
    if path.exists():  # a line cut short by a crash goes: the file stays JSON lines
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(path, "rb+") as f:
                f.truncate(data.rfind(b"\n") + 1)
    return {(r["index"], r["planner"]) for r in read_rows(out) if r["result"] not in RETRIED}


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """One campaign process per directory: a second one is refused, not interleaved."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK_FILE, "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ScenarioError(f"{out}: another hopeplan sweep is running there") from None
        yield


def _record(out: Path, row: dict[str, Any], spec: RunSpec | None) -> None:
    """The row, after the scenario of a run that did not pass (a crash between the two leaves
    a scenario without its row, which the resumed campaign runs again)."""
    if row["result"] != "passed" and spec is not None:
        with contextlib.suppress(Exception):  # a scenario that cannot be drawn is in the row
            doc = spec.scenario().to_dict()
            path = out / SCENARIO_DIR / scenario_file(row)
            path.parent.mkdir(exist_ok=True)
            _write_atomic(path, json.dumps(finite_json(doc)) + "\n")
    with open(out / RUNS_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")


def scenario_file(row: dict[str, Any]) -> str:
    return f"run-{row['index']:06d}-{row['family']}.json"


class Progress:
    """One line on stderr: runs done of all, failures, rate, time left."""

    def __init__(self, total: int, done: int, stream: Any = sys.stderr) -> None:
        self.total, self.done, self.failed, self.stream = total, done, 0, stream
        self.start, self.counted, self.last = time.monotonic(), 0, 0.0
        self.live = getattr(stream, "isatty", lambda: False)()

    def add(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.counted += 1
        self.failed += row["result"] != "passed"
        now = time.monotonic()
        if now - self.last >= (0.5 if self.live else 10.0) or self.done == self.total:
            self.last = now
            rate = self.counted / max(now - self.start, 1e-9)
            left = (self.total - self.done) / rate if rate > 0 else math.inf
            line = (
                f"{self.done}/{self.total} runs, {self.failed} not passed, "
                f"{rate:.2f} runs/s, {duration_text(left)} left"
            )
            print(
                ("\r" + line) if self.live else line,
                end="" if self.live else "\n",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.live:
            print(file=self.stream)


def duration_text(seconds: float) -> str:
    """`42 s`, `3.5 min`, `2.1 h` (`?` for a time not known yet)."""
    if not math.isfinite(seconds):
        return "?"
    if seconds >= 5400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.1f} min" if seconds >= 90 else f"{seconds:.0f} s"


def run_campaign(
    campaign: Campaign,
    out: Path,
    backend: Callable[[Sequence[RunSpec], float | None], Iterator[dict[str, Any]]] = run_local,
    timeout_s: float | None = 120.0,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run what `out` does not hold yet of `campaign`, recording each row as it arrives;
    returns every row of the campaign."""
    if timeout_s is not None and not timeout_s > 0:
        raise ScenarioError(f"--timeout-s must be positive, got {timeout_s}")
    with _locked(out):
        done = _prepare(out, campaign)
        specs = campaign.specs()
        todo = [s for s in specs if s.key not in done]
        by_key = {s.key: s for s in todo}
        bar = Progress(len(specs), len(specs) - len(todo)) if progress else None
        try:
            for row in backend(todo, timeout_s):
                _record(out, row, by_key.get((row["index"], row["planner"])))
                if bar:
                    bar.add(row)
        finally:
            if bar:
                bar.close()
    wanted = {s.key for s in specs}
    return [r for r in read_rows(out) if (r["index"], r["planner"]) in wanted]
