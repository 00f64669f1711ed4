"""The `hopeplan` command line: simulate, sumo, compare, sweep, serve, bench."""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from clients.client.errors import ServiceError
from clients.sim.errors import ScenarioError, SumoError
from clients.sim.scenario import BUILTINS, load_scenario
from clients.sim.summary import HEADER, crossing_line, notes, summary_line
from planner import ConfigError, HopeplanError, visibility_from_dict

PLANNERS = ("hope_only", "safety_filter", "contingency")


def _progress(label: str):  # pragma: no cover - cosmetic
    if not sys.stderr.isatty():
        return None

    def show(frac: float) -> None:
        print(f"\r{label}: {100 * frac:5.1f} %", end="", file=sys.stderr, flush=True)

    return show


@contextlib.contextmanager
def _transport(args: argparse.Namespace) -> Iterator[Any]:
    """The simulator's transport; for REST or Zenoh without an address, a service of its own."""
    if args.transport == "inproc":
        from clients.sim.transport import InprocTransport

        yield InprocTransport()
        return
    from clients.client.transport import RestTransport, ZenohTransport
    from clients.testing import start_service

    with contextlib.ExitStack() as stack:
        address = args.url if args.transport == "rest" else args.zenoh_connect
        if not address:
            svc = stack.enter_context(start_service())
            address = svc.url if args.transport == "rest" else svc.zenoh
        kind = RestTransport if args.transport == "rest" else ZenohTransport
        transport = kind(address, deadline_ms=args.deadline_ms)
        stack.callback(transport.close)
        yield transport


def _write_json(path: Path, data: Any) -> None:
    from clients.sim.simulator import finite_json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(finite_json(data)) + "\n", encoding="utf-8")


def json_arg(flag: str, text: str) -> Any:
    """A JSON document given inline or as a file's path."""
    path = Path(text)
    try:
        raw = path.read_text(encoding="utf-8") if path.is_file() else text
        return json.loads(raw)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(
            f"{flag}: neither a JSON document nor a file holding one ({exc})"
        ) from None


def _deadline_needs_a_service(args: argparse.Namespace) -> None:
    if args.deadline_ms is not None and args.transport == "inproc":
        raise ScenarioError(
            "--deadline-ms: only with --transport rest or zenoh (in process the "
            "simulator waits for every plan)"
        )


def cmd_simulate(args: argparse.Namespace) -> int:
    from clients.sim.simulator import simulate

    if args.url and args.transport != "rest":
        raise ScenarioError("--url: only with --transport rest")
    if args.zenoh_connect and args.transport != "zenoh":
        raise ScenarioError("--zenoh-connect: only with --transport zenoh")

    _deadline_needs_a_service(args)
    scenario = load_scenario(args.scenario)
    told = None
    if args.planner_visibility:
        told = json_arg("--planner-visibility", args.planner_visibility)
        visibility_from_dict(told)  # a bad model is refused here, naming its field
    with _transport(args) as transport:
        trace = simulate(
            scenario,
            args.planner,
            smoothing=not args.no_smoothing,
            transport=transport,
            progress=_progress(scenario.name),
            planner_visibility=told,
        )
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(HEADER)
    print(summary_line(trace))
    if (line := crossing_line(trace)) is not None:
        print(line)
    _finish(trace, args, "trace_figure")
    return 0


def cmd_sumo(args: argparse.Namespace) -> int:
    from clients.sim import sumo

    cfg, shipped_vis = sumo.scenario_files(args.config)
    if args.visibility is None and shipped_vis is None:
        raise ScenarioError(
            "--visibility: is required for a SUMO configuration of your own "
            '(e.g. \'{"kind": "range", "r": 50}\')'
        )
    visibility = json_arg("--visibility", args.visibility or str(shipped_vis))
    if visibility_from_dict(visibility).kind == "observed":
        raise ScenarioError(
            "--visibility: must model the world's view (crest, range or "
            "table); 'observed' is for --planner-visibility"
        )
    told = (
        json_arg("--planner-visibility", args.planner_visibility)
        if args.planner_visibility
        else None
    )
    config = json_arg("--config", args.planner_config) if args.planner_config else {}
    crossings = (
        json_arg("--crossings", args.crossings)
        if args.crossings
        else sumo.scenario_crossings(args.config)
    )
    args.transport = {"inprocess": "inproc"}.get(args.transport, args.transport)
    _deadline_needs_a_service(args)
    with _transport(args) as transport:
        trace = sumo.run_sumo(
            cfg,
            args.ego,
            visibility,
            transport,
            args.planner,
            config,
            smoothing=not args.no_smoothing,
            until=args.until,
            libsumo=not args.traci,
            progress=_progress(cfg.stem),
            planner_visibility=told,
            crossings=crossings,
        )
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(HEADER)
    print(summary_line(trace))
    if (line := crossing_line(trace)) is not None:
        print(line)
    s = trace["summary"]["sumo"]
    print(
        f"SUMO: {s['collisions']} collisions involving {args.ego}, {s['teleports']} "
        f"teleports, {s['arrived']} arrived"
    )
    if not s.get("counts_collisions", True):
        print(
            "note: the SUMO configuration's collision.action is 'none': SUMO counts no "
            "collisions (use 'warn')"
        )
    _finish(trace, args, "sumo_figure")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from clients.sim.compare import compare

    compare(Path(args.out), smoothing=not args.no_smoothing)
    return 0


def _finish(trace: dict[str, Any], args: argparse.Namespace, figure: str) -> None:
    """The notes on a closed loop's trace, then `--out` and `--plot` (with `figure`, the
    name of a `clients.sim.plots` function: matplotlib is imported only when asked)."""
    for line in notes(trace):
        print(line)
    if args.out:
        _write_json(Path(args.out), trace)
        print(f"trace written to {args.out}")
    if args.plot:
        from clients.sim import plots

        getattr(plots, figure)(trace, Path(args.plot))
        print(f"figure written to {args.plot}")


def cmd_sweep(args: argparse.Namespace) -> int:
    from clients.sim import campaign as cmp
    from clients.sim import report as rep

    if args.report:
        out = Path(args.report)
        text, bad = rep.report(out)
        print(text)
        _sweep_plot(out, args.plot)
        return 1 if bad else 0
    families = args.family_list
    planners = ("safety_filter", "contingency") if args.planner == "both" else (args.planner,)
    campaign = cmp.Campaign(args.runs, args.seed, tuple(families), planners, not args.no_smoothing)
    out = Path(args.out)
    backend: Callable[..., Iterator[dict[str, Any]]] = cmp.run_local
    if args.backend == "ray":
        backend = functools.partial(cmp.run_ray, address=args.ray_address, num_cpus=args.ray_cpus)
    start = time.monotonic()
    rows = cmp.run_campaign(campaign, out, backend, timeout_s=args.timeout_s)
    bad = sum(r["result"] != "passed" for r in rows)
    print(
        f"{len(rows) - bad} passed, {bad} not passed ({args.runs} scenarios of "
        f"{', '.join(families)} × {', '.join(planners)}, {args.backend}, "
        f"{time.monotonic() - start:.0f} s); runs in {out / cmp.RUNS_FILE}"
    )
    text, _ = rep.report(out)
    (out / "report.txt").write_text(text + "\n", encoding="utf-8")
    print(text)
    _sweep_plot(out, args.plot)
    return 1 if bad else 0


def _sweep_plot(out: Path, plot: str | None) -> None:
    from clients.sim import report as rep

    path = Path(plot) if plot else out / "report.png"
    try:
        rep.plot(out, path)
    except ModuleNotFoundError as exc:
        if plot or exc.name != "matplotlib":
            raise
        return  # no figure without the plot extra, unless asked for
    print(f"figure written to {path}")


def cmd_serve(args: argparse.Namespace, rest: list[str]) -> int:
    from service.main import main as serve_main

    return serve_main(rest)


def cmd_bench(args: argparse.Namespace) -> int:
    """The benchmarks of a source checkout (`benchmarks/` is not part of the package): run as
    `python -m benchmarks` there, in a process of their own."""
    root = Path(__file__).resolve().parents[1]
    if not (root / "benchmarks" / "plan.py").is_file():
        raise ScenarioError(
            "bench: the benchmarks live in the source tree (benchmarks/), not "
            "in the installed package: run it from a checkout (make bench)"
        )
    cmd = [sys.executable, "-m", "benchmarks"]
    cmd += ["--quick"] if args.quick else []
    cmd += ["--only", args.only] if args.only else []
    return subprocess.call(cmd, cwd=root)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hopeplan", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run one closed loop")
    sim.add_argument("scenario", help=f"a built-in ({', '.join(BUILTINS)}) or a scenario file")
    sim.add_argument("--planner", choices=PLANNERS, default="contingency")
    sim.add_argument("--transport", choices=("inproc", "rest", "zenoh"), default="inproc")
    sim.add_argument("--url", help="REST base URL of a running service (else one is started)")
    sim.add_argument("--zenoh-connect", help="Zenoh endpoint of a running service")
    sim.add_argument(
        "--deadline-ms",
        type=float,
        default=None,
        help="with rest or zenoh: a plan later than this is braking (default: "
        "none; the simulator waits for every plan, lock-step)",
    )
    sim.add_argument("--no-smoothing", action="store_true", help="serve the tree's branch as is")
    sim.add_argument(
        "--planner-visibility",
        metavar="JSON_OR_FILE",
        help='the visibility model the planner is told, e.g. \'{"kind": '
        "\"observed\"}' (only the view's end each observation brings); "
        "default: the scenario's own",
    )
    sim.add_argument("--out", help="write the trace (JSON) here")
    sim.add_argument("--plot", help="write a velocity/acceleration figure (PNG) here")
    sm = sub.add_parser("sumo", help="drive a SUMO vehicle with the planner (lock-step)")
    sm.add_argument(
        "config",
        help="a SUMO configuration (.sumocfg) or a shipped scenario (crest, traffic, merge, "
        "junction)",
    )
    sm.add_argument("--ego", default="ego", help="the SUMO vehicle to drive (default ego)")
    sm.add_argument(
        "--visibility",
        metavar="JSON_OR_FILE",
        help="the view's model in route coordinates (a shipped scenario has its own)",
    )
    sm.add_argument(
        "--planner-visibility",
        metavar="JSON_OR_FILE",
        help="what the planner is told (default: the same model)",
    )
    sm.add_argument(
        "--crossings",
        metavar="JSON_OR_FILE",
        help="crossing roads with priority traffic: [{id, lanes, view[, v_max]}] "
        "(clients/sim/sumo_scenarios/README.md; a shipped scenario has its own)",
    )
    sm.add_argument("--planner", choices=PLANNERS, default="contingency")
    sm.add_argument(
        "--config",
        dest="planner_config",
        metavar="JSON_OR_FILE",
        help="planner configuration fields (docs/CONTRACTS.md)",
    )
    sm.add_argument(
        "--transport", choices=("inprocess", "inproc", "rest", "zenoh"), default="inprocess"
    )
    sm.add_argument("--url", help="REST base URL of a running service (else one is started)")
    sm.add_argument("--zenoh-connect", help="Zenoh endpoint of a running service")
    sm.add_argument(
        "--deadline-ms",
        type=float,
        default=None,
        help="with rest or zenoh: a plan later than this is braking (default: none, lock-step)",
    )
    sm.add_argument("--no-smoothing", action="store_true")
    sm.add_argument("--until", type=float, help="stop at this simulation time [s]")
    sm.add_argument(
        "--traci",
        action="store_true",
        help="run SUMO as a process over TraCI (default: libsumo, in process)",
    )
    sm.add_argument("--out", help="write the trace (JSON) here")
    sm.add_argument("--plot", help="write a figure of the run (PNG) here")
    cmp_ = sub.add_parser("compare", help="both paper scenarios × three planners")
    cmp_.add_argument("--out", default="results", help="directory for traces and the figure")
    cmp_.add_argument("--no-smoothing", action="store_true")
    sw = sub.add_parser(
        "sweep",
        help="a safety campaign: randomized closed loops, kept run by run, resumable",
        description="Randomized closed loops of the sweep's families (clients.sim.sweep), "
        "each run seeded on its own; rows in OUT/runs.jsonl as they finish, a failing run's "
        "scenario in OUT/scenarios/; the same command resumes an interrupted campaign.",
    )
    from clients.sim.sweep import add_campaign_args

    add_campaign_args(sw, runs=500, seed=1)
    sw.add_argument("--planner", choices=("safety_filter", "contingency", "both"), default="both")
    sw.add_argument("--no-smoothing", action="store_true")
    sw.add_argument("--out", default="results/campaign", help="the campaign's directory")
    sw.add_argument("--backend", choices=("local", "ray"), default="local")
    sw.add_argument(
        "--ray-address",
        help="a running Ray cluster (e.g. HEAD:6379; its nodes need hopeplan installed); "
        "default: start Ray on this machine",
    )
    sw.add_argument(
        "--ray-cpus", type=int, help="CPUs of the Ray started here (default: the machine's)"
    )
    sw.add_argument(
        "--timeout-s", type=float, default=120.0, help="a run taking longer is recorded so"
    )
    sw.add_argument("--report", metavar="DIR", help="only report on the campaign in DIR")
    sw.add_argument("--plot", help="the report's figure (PNG; default OUT/report.png)")
    sub.add_parser(
        "serve", help="REST and Zenoh planning service (see `hopeplan serve -h`)", add_help=False
    )
    bench = sub.add_parser("bench", help="performance figures")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    bench.add_argument("--only", choices=("plan", "smoothing", "transport"), default=None)
    return ap


# Which extra brings a module the command needs (pyproject.toml).
EXTRAS = {
    "fastapi": "service",
    "uvicorn": "service",
    "pydantic": "service",
    "starlette": "service",
    "httptools": "service",
    "uvloop": "service",
    "zenoh": "client",
    "orjson": "client",
    "matplotlib": "plot",
    "traci": "sumo",
    "libsumo": "sumo",
    "sumolib": "sumo",
    "ray": "campaign",
}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """A one-line error for a module that an extra of the package would bring, else None."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRAS.get(top)
    if extra is None:
        return None
    return (
        f"hopeplan: error: this needs the '{extra}' extra ({top} is not installed): "
        f"pip install 'hopeplan[{extra}]'"
    )


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except ModuleNotFoundError as exc:
        line = missing_extra(exc)
        if line is None:
            raise
        print(line, file=sys.stderr)
        return 2


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "serve":
        return cmd_serve(argparse.Namespace(), argv[1:])
    ap = parser()
    args = ap.parse_args(argv)
    if args.command == "sweep" and not args.report:
        from clients.sim.sweep import campaign_families

        args.family_list = campaign_families(ap, args)
    try:
        handler = {
            "simulate": cmd_simulate,
            "sumo": cmd_sumo,
            "compare": cmd_compare,
            "sweep": cmd_sweep,
            "bench": cmd_bench,
        }
        return handler[args.command](args)
    except (ScenarioError, ConfigError, HopeplanError, SumoError) as exc:
        print(f"hopeplan: error: {exc}", file=sys.stderr)
        return 2
    except ServiceError as exc:  # the service refused, or did not answer
        status = f" {exc.status}" if exc.status else ""
        print(f"hopeplan: service error{status}: {exc.detail}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
