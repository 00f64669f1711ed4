"""The executed-comfort measure: its figures from known jerks, and on a real closed loop."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from clients.sim.comfort import COMFORT_JERK, comfort, main
from clients.sim.scenario import load_scenario
from clients.sim.simulator import simulate

DT = 0.02


def _trace(j: np.ndarray, cycle_every: int = 10, a_min: float = -5.0) -> dict[str, Any]:
    """A trace whose executed acceleration has the jerks `j` (one per step after the first)."""
    a = np.concatenate([[0.0], np.cumsum(j) * DT])
    t = np.arange(a.size) * DT
    jj = np.concatenate([[0.0], np.diff(a) / DT])
    cycles = [
        {"t": float(t[k]), "status": "nominal", "smoothed": k % (2 * cycle_every) == 0}
        for k in range(0, a.size - 1, cycle_every)
    ]
    return {
        "ego": {"t": t.tolist(), "a": a.tolist(), "j": jj.tolist()},
        "cycles": cycles,
        "config": {"ego_limits": {"a_min": a_min}},
    }


def test_constant_jerk_gives_its_exact_integral_and_percentile():
    c = comfort(_trace(np.full(100, 2.0)))  # 2 s at 2 m/s³, a from 0 to 4 (never at a_min)
    assert math.isclose(c.jerk_cost, 4.0 * 2.0, rel_tol=1e-9)  # ∫ j² dt = j² T
    assert math.isclose(c.jerk_p95, 2.0, rel_tol=1e-9)
    assert c.above_share == 0.0 and c.limit_share == 0.0
    assert math.isclose(c.smoothed_share, 0.5)  # every other cycle served smoothed


def test_jerks_above_the_comfort_bound_count_by_their_time():
    j = np.concatenate([np.full(30, 5.0), np.full(30, -5.0), np.zeros(40)])  # 0.6 s above
    c = comfort(_trace(j, a_min=-8.0))
    assert math.isclose(c.above_share, 60 / 100)
    assert COMFORT_JERK < 5.0 and math.isclose(c.jerk_p95, 5.0)
    assert math.isclose(c.jerk_cost, 25.0 * 1.2, rel_tol=1e-9)


def test_cycles_braking_at_the_limit_leave_the_percentile_but_not_the_integral():
    # Down to a_min = -5 at -25 m/s³ within one cycle (10 steps), held there; then gentle.
    j = np.concatenate([np.full(10, -25.0), np.zeros(30), np.full(60, 0.5)])
    c = comfort(_trace(j))
    assert math.isclose(c.jerk_cost, 625.0 * 0.2 + 0.25 * 1.2, rel_tol=1e-9)
    # The steps of the cycles that reach or hold a_min are out: what is left is 0.5 m/s³,
    # and the first gentle cycle (which starts at a_min) is out too.
    assert math.isclose(c.jerk_p95, 0.5)
    assert math.isclose(c.limit_share, 50 / 100)


def test_on_a_closed_loop_the_integral_is_the_summary_s():
    trace = simulate(load_scenario("crest-hidden"), "contingency", smoothing=True)
    c = comfort(trace)
    assert c.jerk_cost == pytest.approx(trace["summary"]["jerk_cost"], rel=1e-12)
    assert 0.0 < c.limit_share < 1.0  # it brakes at the limit for the revealed vehicle


def test_the_command_prints_a_table_per_family(capsys):
    assert main(["--runs", "2", "--seed", "3", "--families", "corner,crest"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out[2:]] == ["corner", "crest", "all"]
    with pytest.raises(SystemExit):
        main(["--families", "nowhere"])


def test_the_first_step_after_limit_braking_is_counted_where_it_belongs():
    # Cycles of 10 steps: 0 brakes to a_min, 1 holds it, 2 releases (it starts at a_min: out
    # too) and ends with one hard step, 3 jerks at 5 m/s³ (above the bound), the rest is
    # still. Left: cycles 3 to 9, 70 steps, 10 of them above (the hard step is not theirs).
    j = np.concatenate(
        [
            np.full(10, -25.0),
            np.zeros(10),
            np.full(9, 0.5),
            [10.0],
            np.full(10, 5.0),
            np.zeros(60),
        ]
    )
    c = comfort(_trace(j))
    assert math.isclose(c.limit_share, 30 / 100)
    assert math.isclose(c.above_share, 10 / 70)


def test_the_smoothed_share_counts_nominal_cycles_only():
    trace = _trace(np.zeros(100))  # 10 nominal cycles, every other one smoothed
    trace["cycles"] += [{"t": 2.0, "status": "fallback", "smoothed": False}] * 10
    assert math.isclose(comfort(trace).smoothed_share, 0.5)
