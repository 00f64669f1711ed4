"""The `hopeplan` command line, run as a user would: exit codes, messages, outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HOPEPLAN = [sys.executable, "-m", "clients.cli"]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HOPEPLAN, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def test_simulate_builtin_writes_trace_and_plot(tmp_path):
    out, fig = tmp_path / "trace.json", tmp_path / "fig.png"
    r = run(
        "simulate", "crest-hidden", "--planner", "hope_only", "--out", str(out), "--plot", str(fig)
    )
    assert r.returncode == 0, r.stderr  # exit 0 even though the run collided
    assert "crest-hidden" in r.stdout and "yes" in r.stdout
    trace = json.loads(out.read_text())
    assert trace["summary"]["collision"] is True
    assert trace["planner"] == "hope_only"
    assert set(trace["ego"]) >= {"t", "p", "v", "a", "j", "fov_end"}
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_scenario_file(tmp_path):
    sc = {
        "name": "short",
        "duration": 2.0,
        "dt": 0.02,
        "ego": {"p": 0.0, "v": 10.0},
        "visibility": {"kind": "range", "r": 40},
        "vehicles": [{"id": "lead", "p": 30.0, "v": 8.0, "accel": [[0.0, 0.0], [1.0, -8.0]]}],
    }
    path = tmp_path / "s.json"
    path.write_text(json.dumps(sc))
    out = tmp_path / "t.json"
    r = run("simulate", str(path), "--no-smoothing", "--out", str(out))
    assert r.returncode == 0, r.stderr
    trace = json.loads(out.read_text())
    assert trace["scenario"] == "short" and trace["summary"]["collision"] is False
    assert len(trace["cycles"]) == 10


RANGE = '"visibility": {"kind": "range", "r": 40}'


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "not valid JSON"),
        ('{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}}', "visibility: Field required"),
        ('{"name": "x", "duration": 2, "ego": {"p": 0}, ' + RANGE + "}", "ego.v"),
        (
            '{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, "colour": 1, ' + RANGE + "}",
            "colour",
        ),
        ('{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, "dt": 0.03, ' + RANGE + "}", "dt"),
        (
            '{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, "vehicles": '
            '[{"id": "a", "p": 1, "v": -3}], ' + RANGE + "}",
            "vehicles.0.v",
        ),
        (
            '{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, "planner": {"bins": 0}, '
            + RANGE
            + "}",
            "planner.bins",
        ),
        (
            '{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, "visibility": {"kind": "fog"}}',
            "visibility.kind",
        ),
        (
            '{"name": "x", "duration": 2, "ego": {"p": 0, "v": 5}, '
            '"visibility": {"kind": "observed"}}',
            "visibility.kind",
        ),
    ],
)
def test_malformed_scenario_gives_one_line_error_naming_the_field(tmp_path, content, needle):
    path = tmp_path / "bad.json"
    path.write_text(content)
    r = run("simulate", str(path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("hopeplan: error:") and needle in lines[0]


def test_unknown_scenario_name_is_an_error():
    r = run("simulate", "no-such-scenario")
    assert r.returncode == 2 and "neither a built-in" in r.stderr


def test_unknown_planner_is_rejected_by_the_parser():
    r = run("simulate", "crest-free", "--planner", "reckless")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_compare_prints_table_and_writes_figure(tmp_path):
    r = run("compare", "--out", str(tmp_path / "res"))
    assert r.returncode == 0, r.stderr
    body = r.stdout.splitlines()
    rows = [ln for ln in body if ln.startswith(("crest-free", "crest-hidden"))]
    assert len(rows) == 6
    assert (tmp_path / "res" / "compare.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert summary["crest-hidden"]["hope_only"]["collision"] is True
    assert summary["crest-hidden"]["contingency"]["collision"] is False
    assert summary["crest-free"]["contingency"]["braking_now_violations"] == 0
    # then the occluded junction, with its own table, figure and summary
    junction = [ln for ln in body if ln.startswith("intersection-")]
    assert len(junction) == 6 and all(("no " in ln or "yes " in ln) for ln in junction)
    assert (tmp_path / "res" / "intersection.png").stat().st_size > 10_000
    crossed = json.loads((tmp_path / "res" / "intersection-summary.json").read_text())
    assert crossed["intersection-hidden"]["hope_only"]["zone_conflict"] is True
    assert crossed["intersection-hidden"]["contingency"]["zone_conflict"] is False
    assert crossed["intersection-free"]["contingency"]["braking_now_violations"] == 0


def test_url_without_the_rest_transport_is_an_error():
    r = run("simulate", "crest-free", "--url", "http://127.0.0.1:9")
    assert r.returncode == 2 and "--url" in r.stderr


def test_a_service_that_does_not_answer_is_one_line_and_exit_1():
    r = run("simulate", "crest-free", "--transport", "rest", "--url", "http://127.0.0.1:9")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "service error" in lines[0] and "127.0.0.1:9" in lines[0]


def test_bench_runs_the_checkout_s_benchmarks_from_anywhere(tmp_path):
    r = run("bench", "--quick", "--only", "smoothing", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "smoothed plan served in" in r.stdout


def test_simulate_a_junction_says_when_the_ego_crossed_and_draws_the_crossings(tmp_path):
    r = run(
        "simulate",
        "intersection-hidden",
        "--planner",
        "hope_only",
        "--out",
        str(tmp_path / "t.json"),
        "--plot",
        str(tmp_path / "t.png"),
    )
    assert r.returncode == 0, r.stderr
    assert "crossings: left not crossed, right not crossed; zone conflict: at 8.52 s" in r.stdout
    trace = json.loads((tmp_path / "t.json").read_text())
    assert trace["summary"]["zone_conflict"] and set(trace["crossings"]) == {"left", "right"}
    assert (tmp_path / "t.png").stat().st_size > 10_000
