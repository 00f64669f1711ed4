"""Campaigns (`hopeplan sweep`): runs seeded one by one, recorded as they finish, never lost,
resumed without redoing, the same on Ray as here, reported failures first with their replay."""

from __future__ import annotations

import json
import shlex
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from clients.cli import main as cli
from clients.sim import campaign as cmp
from clients.sim import report as rep
from clients.sim.errors import ScenarioError

SHORT = cmp.Campaign(4, 11, ("crest", "plateau"), ("contingency",), smoothing=False)


def counting(seen: list[cmp.RunSpec]):
    def backend(specs: Sequence[cmp.RunSpec], timeout_s: float | None) -> Iterator[dict]:
        for spec in specs:
            seen.append(spec)
            yield cmp.execute(spec, timeout_s)

    return backend


def deterministic(rows: list[dict[str, Any]]) -> dict[tuple[int, str], dict[str, Any]]:
    return {(r["index"], r["planner"]): {c: r.get(c) for c in cmp.DETERMINISTIC} for r in rows}


def test_every_run_has_its_own_seed_and_the_families_take_turns():
    specs = cmp.Campaign(6, 3, ("crest", "corner", "gentle"), ("a", "b")).specs()
    assert [s.family for s in specs[::2]] == ["crest", "corner", "gentle"] * 2
    assert [s.planner for s in specs[:2]] == ["a", "b"]
    seeds = [s.seed for s in specs[::2]]
    assert len(set(seeds)) == 6 and specs[0].seed == specs[1].seed  # one scenario, two planners
    assert seeds == [cmp.run_seed(3, i) for i in range(6)]
    assert max(cmp.run_seed(0, i) for i in range(64)) >= 2**32  # 64-bit seeds
    assert cmp.run_seed(3, 0) != cmp.run_seed(4, 0)
    # A run's scenario depends on its seed only, not on the runs before it, and its
    # smoothing has all the time it needs (no wall clock in a campaign's runs).
    assert specs[4].scenario().to_dict() == specs[4].scenario().to_dict()
    assert specs[4].scenario().planner["qp_time_limit"] == cmp.QP_TIME_LIMIT


def test_a_campaign_records_each_run_and_resumes_without_redoing_any(tmp_path):
    seen: list[cmp.RunSpec] = []
    rows = cmp.run_campaign(SHORT, tmp_path, counting(seen), progress=False)
    assert len(seen) == 4 and len(rows) == 4
    assert all(r["result"] == "passed" for r in rows), rows
    lines = (tmp_path / cmp.RUNS_FILE).read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(x)["seed"] for x in lines)
    again: list[cmp.RunSpec] = []
    assert len(cmp.run_campaign(SHORT, tmp_path, counting(again), progress=False)) == 4
    assert again == []  # nothing redone
    # A crash mid-write leaves a cut line: resuming removes it (the file stays JSON lines
    # for every tool), and the campaign can grow.
    with open(tmp_path / cmp.RUNS_FILE, "a") as f:
        f.write('{"index": 9, "plan')
    more = cmp.Campaign(6, 11, ("crest", "plateau"), ("contingency",), smoothing=False)
    grown: list[cmp.RunSpec] = []
    rows = cmp.run_campaign(more, tmp_path, counting(grown), progress=False)
    assert [s.index for s in grown] == [4, 5] and len(rows) == 6
    lines = (tmp_path / cmp.RUNS_FILE).read_text().splitlines()
    assert len(lines) == 6 and all(json.loads(x)["result"] == "passed" for x in lines)
    # A smaller --runs later reports on what it asked for; the directory keeps the largest.
    assert len(cmp.run_campaign(SHORT, tmp_path, counting([]), progress=False)) == 4
    assert json.loads((tmp_path / cmp.CAMPAIGN_FILE).read_text())["runs"] == 6


def test_runs_that_raised_or_timed_out_are_run_again_on_resume(tmp_path):
    campaign = cmp.Campaign(2, 11, ("corner",), ("contingency",), smoothing=False)
    flaky: list[cmp.RunSpec] = []

    def first_times_out(specs, timeout_s):
        for spec in specs:
            flaky.append(spec)
            row = cmp.execute(spec, timeout_s)
            if spec.index == 1:
                row.update(result="timeout", problems=["did not finish within 1 s"])
            yield row

    cmp.run_campaign(campaign, tmp_path, first_times_out, progress=False)
    again: list[cmp.RunSpec] = []
    rows = cmp.run_campaign(campaign, tmp_path, counting(again), progress=False)
    assert [s.index for s in again] == [1]
    assert sorted(r["result"] for r in rows) == ["passed", "passed"]  # the last row counts


def test_one_campaign_process_a_directory_and_a_positive_time_limit(tmp_path):
    seen: list[cmp.RunSpec] = []

    def meanwhile(specs, timeout_s):
        with pytest.raises(ScenarioError, match="another hopeplan sweep is running"):
            cmp.run_campaign(SHORT, tmp_path, counting(seen), progress=False)
        yield from counting(seen)(specs, timeout_s)

    cmp.run_campaign(SHORT, tmp_path, meanwhile, progress=False)
    assert len(seen) == 4
    with pytest.raises(ScenarioError, match="--timeout-s must be positive"):
        cmp.run_campaign(SHORT, tmp_path, timeout_s=-1.0, progress=False)


def test_another_campaign_in_the_same_directory_is_refused(tmp_path):
    cmp.run_campaign(
        cmp.Campaign(1, 11, ("crest",), ("contingency",), False), tmp_path, progress=False
    )
    other = cmp.Campaign(1, 12, ("crest",), ("contingency",), False)
    with pytest.raises(ScenarioError, match="another campaign"):
        cmp.run_campaign(other, tmp_path, progress=False)


def test_a_run_that_times_out_or_breaks_is_a_row_with_its_seed():
    slow = cmp.execute(cmp.RunSpec(0, 5, "crest", "contingency", True), timeout_s=0.05)
    assert slow["result"] == "timeout" and slow["seed"] == 5
    assert "did not finish within 0.05 s" in slow["problems"][0]
    broken = cmp.execute(cmp.RunSpec(1, 6, "crest", "no_such_planner", False))
    assert broken["result"] == "error" and broken["seed"] == 6 and broken["problems"]


def test_a_failing_run_is_kept_with_a_scenario_that_replays_it(tmp_path, capsys):
    """hope_only ignores what it cannot see: over crests with hidden stopped cars it collides.
    The report lists that run first, and its replay command reproduces the collision."""
    campaign = cmp.Campaign(8, 2, ("crest",), ("hope_only",), smoothing=False)
    rows = cmp.run_campaign(campaign, tmp_path, progress=False)
    failed = [r for r in rows if r["result"] == "failed"]
    assert failed, "hope_only collided nowhere: the test needs a seed where it does"
    text, bad = rep.report(tmp_path)
    assert bad == len(failed)
    assert text.index("Not passed:") < text.index("family       planner")
    first = min(failed, key=lambda r: r["index"])
    replay = next(line for line in text.splitlines() if "replay: hopeplan simulate" in line)
    argv = shlex.split(replay.split("replay: hopeplan ", 1)[1])
    assert Path(argv[1]).name == cmp.scenario_file(first)
    capsys.readouterr()
    cli([*argv, "--no-smoothing", "--out", str(tmp_path / "replay.json")])
    trace = json.loads((tmp_path / "replay.json").read_text())
    assert trace["summary"]["collision"] == first["collision"]
    assert trace["summary"]["min_gap"] == pytest.approx(first["min_gap"])


def test_ray_gives_the_same_rows_as_the_local_backend(tmp_path):
    """Smoothing included: its time limit is the largest in a campaign, so no solve is cut
    short by a busy machine."""
    pytest.importorskip("ray")
    campaign = cmp.Campaign(3, 5, ("corner", "plateau", "gentle"), ("contingency",), True)
    local = cmp.run_campaign(campaign, tmp_path / "local", progress=False)

    def on_ray(specs, timeout_s):
        return cmp.run_ray(specs, timeout_s, num_cpus=2)

    ray_rows = cmp.run_campaign(campaign, tmp_path / "ray", on_ray, progress=False)
    assert deterministic(ray_rows) == deterministic(local)
    assert all(r["result"] == "passed" for r in ray_rows)


def test_the_command_runs_reports_and_draws(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["sweep", "--runs", "2", "--families", "corner", "--planner", "contingency"]
    assert cli([*argv, "--no-smoothing", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "2 passed, 0 not passed" in printed and "corner       contingency" in printed
    assert (out / "report.png").stat().st_size > 10_000
    assert (out / "report.txt").read_text().startswith(f"campaign {out}: seed 1")
    assert cli(["sweep", "--report", str(out), "--plot", str(tmp_path / "r.png")]) == 0
    assert (tmp_path / "r.png").exists()
    with pytest.raises(SystemExit) as bad:
        cli(["sweep", "--families", "roundabout", "--out", str(out)])
    assert bad.value.code == 2
    assert "unknown roundabout" in capsys.readouterr().err
