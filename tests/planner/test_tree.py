"""Tree behaviours at the edges of the state space."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import (
    ConfigError,
    EgoState,
    Observation,
    Planner,
    PlannerConfig,
    PlanningSession,
    VehicleObs,
)
from planner.tree import prune
from planner.visibility import PAPER_CREST


def paper_planner() -> Planner:
    """The paper's planner (its crest, no standstill gap), without smoothing."""
    return Planner(PlannerConfig.paper(), PAPER_CREST, smoothing=False)


def test_root_acceleration_outside_the_limits_leaves_only_braking():
    cfg = PlannerConfig.paper()
    plan = Planner(cfg, PAPER_CREST, smoothing=False).plan(
        Observation(0.0, EgoState(0.0, 10.0, -6.0))
    )
    assert plan.status == "nominal"
    assert plan.levels[0]["kept"] == 1  # the brake action alone
    assert plan.trajectory.a[1] == pytest.approx(cfg.ego_limits.a_min)


def test_first_level_accepts_a_close_but_faster_lead():
    """A lead 3.5 cm ahead driving away faster than the ego: braking now is safe, so the
    first-level check must not be blinded by its own sampling grid."""
    obs = Observation(0.0, EgoState(0.0, 8.1, 0.0), (VehicleObs("lead", 0.035, 11.9),))
    plan = paper_planner().plan(obs, hidden_lower=math.inf)
    assert plan.status == "nominal"
    assert plan.levels[0]["prepared"] > 1


def test_every_kept_node_includes_a_brake_action_candidate():
    plan = paper_planner().plan(Observation(0.0, EgoState(0.0, 14.0, 0.0)))
    cfg = PlannerConfig.paper()
    assert plan.levels[0]["candidates"] == cfg.samples + 1
    for prev, lvl in zip(plan.levels, plan.levels[1:], strict=False):
        assert lvl["candidates"] == prev["kept"] * (cfg.samples + 1)


def test_plan_trajectory_has_a_sample_at_the_next_planning_instant():
    cfg = PlannerConfig.paper()
    plan = Planner(cfg, PAPER_CREST, smoothing=False).plan(
        Observation(3.0, EgoState(10.0, 12.0, 0.5))
    )
    t = plan.trajectory.t
    assert np.any(np.isclose(t, 3.0 + cfg.t_p, atol=1e-12))
    assert t[0] == 3.0 and t[-1] == pytest.approx(3.0 + cfg.horizon)
    assert plan.trajectory.p[0] == 10.0 and plan.trajectory.v[0] == 12.0
    assert plan.trajectory.a[0] == 0.5


def test_no_branch_means_fallback_braking_from_the_current_state():
    # 5 m of sight at 14 m/s: nothing but braking is safe, and even braking is not.
    obs = Observation(0.0, EgoState(0.0, 14.0, 0.0), fov_end=5.0)
    plan = paper_planner().plan(obs)
    assert plan.status == "fallback"
    assert plan.reason
    assert np.allclose(plan.trajectory.a[:10], -5.0)


def test_followers_and_vehicles_in_other_lanes_change_nothing_in_the_plan():
    ego = EgoState(10.0, 12.0, 0.0, lane=1, length=4.5)
    lead = VehicleObs("lead", 40.0, 8.0, lane="1")  # lanes compare as text
    alone = Observation(0.0, ego, (lead,), fov_end=60.0)
    busy = Observation(
        0.0,
        ego,
        (
            lead,
            VehicleObs("follower", 2.0, 14.0, lane=1),
            VehicleObs("beside", 20.0, 3.0, lane=2),
            VehicleObs("no-lane-behind", 4.0, 9.0),
        ),
        fov_end=60.0,
    )
    assert busy.ahead == (lead,)
    assert [(i.id, i.reason) for i in busy.ignored] == [
        ("follower", "behind"),
        ("beside", "other lane"),
        ("no-lane-behind", "behind"),
    ]
    want, got = paper_planner().plan(alone), paper_planner().plan(busy)
    for k in ("p", "v", "a"):
        np.testing.assert_array_equal(getattr(got.trajectory, k), getattr(want.trajectory, k))
    assert got.to_dict()["ignored"][0] == {"id": "follower", "reason": "behind"}


def test_a_vehicle_overlapping_the_ego_is_a_contact_and_the_plan_brakes():
    ego = EgoState(10.0, 12.0, 0.0, length=4.5)
    beside = VehicleObs("beside", 8.0, 12.0)  # its rear beside the ego: overlapping
    obs = Observation(0.0, ego, (beside,), fov_end=60.0)
    assert obs.contacts == ("beside",) and obs.ahead == ()
    plan = paper_planner().plan(obs)
    assert plan.status == "fallback" and "beside" in plan.reason
    assert [w.code for w in plan.warnings] == ["contact"]
    # without lengths a vehicle is its rear, the ego its front: behind, not a contact
    assert Observation(0.0, EgoState(10.0, 12.0), (beside,)).contacts == ()


def test_lanes_and_lengths_are_validated_naming_the_field():
    with pytest.raises(ConfigError) as err:
        VehicleObs("a", 1.0, 1.0, length=-1.0)
    assert err.value.field == "length"
    with pytest.raises(ConfigError) as err:
        EgoState(0.0, 1.0, lane=True)  # type: ignore[arg-type]
    assert err.value.field == "ego.lane"


def test_a_hidden_bound_behind_the_ego_is_refused():
    with pytest.raises(ConfigError) as err:
        paper_planner().plan(Observation(0.0, EgoState(10.0, 5.0)), hidden_lower=5.0)
    assert err.value.field == "hidden_lower"


def test_session_hidden_set_never_reaches_behind_the_ego():
    """The hidden set is cut at the ego front: one odd view cannot poison later plans."""
    session = PlanningSession(paper_planner())
    session.step(Observation(0.0, EgoState(10.0, 5.0), fov_end=10.0))  # nothing seen ahead
    plan = session.step(Observation(0.2, EgoState(11.0, 5.0), fov_end=60.0))
    assert session.tracker.lower == pytest.approx(60.0, abs=2e-3)  # POSITION_SLACK
    assert plan.status == "nominal"


def test_braking_at_standstill_applies_no_acceleration():
    plan = paper_planner().plan(Observation(0.0, EgoState(0.0, 0.0, 0.0), fov_end=0.0))
    assert plan.status == "fallback"
    assert np.all(plan.trajectory.a == 0.0) and np.all(plan.trajectory.j == 0.0)


def test_branch_samples_left_or_right_limits_at_a_joint():
    """A brake action starting at the second level: the joint reads the first level's end
    acceleration from the left and a_min from the right, also a rounding error away."""
    cfg = PlannerConfig.paper()
    plan = Planner(cfg, PAPER_CREST, smoothing=False).plan(
        Observation(0.0, EgoState(0.0, 10.0, 0.0))
    )
    branch = plan.branch
    seg0 = branch.segments[0]
    first_end_a = seg0.end_state()[2][0]
    assert abs(first_end_a - cfg.ego_limits.a_min) > 1.0  # the two sides differ
    brake = type(seg0)(
        *(np.array([x]) for x in (1.0, 9.0, cfg.ego_limits.a_min, 0.0, 0.0, 1.0)),
        T=branch.segments[1].T,
    )
    branch.segments[1] = brake
    t = np.array([cfg.t_p, cfg.t_p + 1e-12, cfg.t_p - 1e-12])
    _, _, a_left = branch.sample(t)
    _, _, a_right = branch.sample(t, joints="right")
    assert np.allclose(a_left, first_end_a)
    assert np.allclose(a_right, cfg.ego_limits.a_min)


@pytest.mark.parametrize("joints", ["left", "right"])
def test_branch_samples_each_time_from_its_own_level(joints):
    """Sampled at once, every time (joints a rounding error either side, before the start and
    past the horizon too) reads the segment of its level, exactly as that segment alone."""
    cfg = PlannerConfig.paper()
    obs = Observation(0.0, EgoState(0.0, 12.0, 0.5), (VehicleObs("lead", 40.0, 8.0),))
    branch = Planner(cfg, PAPER_CREST, smoothing=False).plan(obs).branch
    starts = branch.starts
    offsets = (-2e-9, -1e-9, -1e-12, 0.0, 1e-12, 1e-9, 2e-9)  # ±1e-9: on the rule's edge
    joint_times = [s + d for s in starts[1:] for d in offsets]
    t = np.sort(np.concatenate([np.linspace(-0.5, cfg.horizon + 0.5, 301), joint_times]))
    got = branch.sample(t, joints)
    tol = 1e-9 if joints == "left" else -1e-9
    for i, ti in enumerate(t):
        k = sum(ti > s + tol if joints == "left" else ti >= s + tol for s in starts[1:])
        seg = branch.segments[k]
        local = np.array([[min(max(ti - starts[k], 0.0), seg.T)]])
        want = [float(x[0, 0]) for x in seg.state_at(local)]
        assert [float(x[i]) for x in got] == want, (ti, k)


def _prune_by_hand(v_end: list[float], cost: list[float], bins: int) -> list[int]:
    """Per bin of `[min v, max v]` the cheapest candidate, the first of equally cheap ones."""
    lo, hi = min(v_end), max(v_end)
    width = (hi - lo) / bins
    best: dict[int, int] = {}
    for i, (v, c) in enumerate(zip(v_end, cost, strict=True)):
        k = 0 if width <= 1e-12 else min(int((v - lo) / width), bins - 1)
        if k not in best or c < cost[best[k]]:
            best[k] = i
    return [best[k] for k in sorted(best)]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([0.0, 3.0, 7.5, 7.5000001, 20.0]),
            st.sampled_from([0.0, 1.0, 1.0, 2.5, 1e6]),
        ),
        min_size=0,
        max_size=40,
    ),
    st.integers(1, 8),
)
def test_prune_keeps_the_first_cheapest_candidate_of_each_bin(cands, bins) -> None:
    v = np.array([c[0] for c in cands])
    cost = np.array([c[1] for c in cands])
    got = prune(v, cost, bins).tolist()
    assert got == (_prune_by_hand(v.tolist(), cost.tolist(), bins) if cands else [])


def test_keep_chain_adds_the_brake_chain_only_where_pruning_dropped_it():
    from planner.tree import keep_chain

    rows = np.array([0, 3, 5, 9, 12])  # the candidates that passed
    keep = np.array([0, 2])  # pruning kept rows[0] and rows[2]
    kept, at = keep_chain(keep, rows, 9)  # the chain's brake action is candidate 9 = rows[3]
    assert kept.tolist() == [0, 2, 3] and at == 2
    kept, at = keep_chain(keep, rows, 5)  # already kept
    assert kept.tolist() == [0, 2] and at == 1
    kept, at = keep_chain(keep, rows, 7)  # it failed a check: the chain ends
    assert kept.tolist() == [0, 2] and at is None
    kept, at = keep_chain(keep, rows, None)
    assert kept.tolist() == [0, 2] and at is None
