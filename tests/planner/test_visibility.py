"""Visibility models: the crest formula, constant range, and tables."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import ConfigError
from planner.visibility import (
    DEFAULT_VISIBILITY,
    PAPER_CREST,
    CrestVisibility,
    ObservedVisibility,
    RangeVisibility,
    TableVisibility,
    visibility_from_dict,
)


@pytest.mark.parametrize(
    ("p", "fov"),
    [(0.0, 50.0), (20.0, 50.0), (35.0, 50.0), (40.0, 55.0), (60.0, 75.0)],
)
def test_crest_fov_end_at_the_papers_positions(p: float, fov: float) -> None:
    """min(p + 50, 50) before 35 m (range shrinking 50 → 15 m), then p + 15."""
    assert float(CrestVisibility().fov_end(p)) == pytest.approx(fov)


def test_crest_range_shrinks_linearly_then_stays_at_r_crest() -> None:
    vis = CrestVisibility()
    p = np.linspace(0.0, 100.0, 201)
    rng = vis.fov_end(p) - p
    np.testing.assert_allclose(rng, np.where(p < 35.0, 50.0 - p, 15.0), atol=1e-12)
    assert np.all(np.diff(vis.fov_end(p)) >= 0.0)  # continuous and never moving back


def test_crest_array_and_scalar_evaluations_agree() -> None:
    vis = CrestVisibility(r_max=40.0, r_crest=10.0, p_crest=70.0)
    p = np.array([-5.0, 20.0, 59.9, 60.0, 80.0])
    np.testing.assert_array_equal(vis.fov_end(p), [float(vis.fov_end(x)) for x in p])
    np.testing.assert_allclose(vis.fov_end(p), [35.0, 60.0, 70.0, 70.0, 90.0])


def test_without_a_model_nothing_but_the_observed_view_is_assumed() -> None:
    """The default is no model: the observation's view's end, its range held for one plan;
    asked for a view's end it cannot know, it names the field that must bring it."""
    assert ObservedVisibility() == DEFAULT_VISIBILITY
    assert visibility_from_dict({"kind": "observed"}) == DEFAULT_VISIBILITY
    with pytest.raises(ConfigError) as err:
        DEFAULT_VISIBILITY.fov_end(0.0)
    assert err.value.field == "fov_end"
    held = DEFAULT_VISIBILITY.at(52.0, 12.0)
    assert held == RangeVisibility(40.0) and held.fov_end(30.0) == 70.0
    assert DEFAULT_VISIBILITY.at(10.0, 12.0) == RangeVisibility(0.0)  # a view behind the ego


def test_the_papers_crest_is_the_paper_s_numbers() -> None:
    assert CrestVisibility(r_max=50.0, r_crest=15.0, p_crest=50.0) == PAPER_CREST


def test_range_visibility_adds_its_range() -> None:
    np.testing.assert_allclose(RangeVisibility(30.0).fov_end(np.array([0.0, 12.5])), [30.0, 42.5])


def test_table_interpolates_linearly_and_holds_its_ends() -> None:
    vis = TableVisibility(((0.0, 50.0), (20.0, 40.0), (40.0, 80.0)))
    assert vis.fov_end(10.0) == pytest.approx(45.0)
    assert vis.fov_end(30.0) == pytest.approx(60.0)
    assert vis.fov_end(-100.0) == 50.0  # held before the first point
    assert vis.fov_end(1000.0) == 80.0  # held after the last
    np.testing.assert_allclose(vis.fov_end(np.array([0.0, 20.0, 40.0])), [50.0, 40.0, 80.0])


def test_single_point_table_is_constant() -> None:
    vis = TableVisibility(((5.0, 30.0),))
    assert vis.fov_end(0.0) == vis.fov_end(99.0) == 30.0


@pytest.mark.parametrize(
    ("points", "field"),
    [
        ((), "visibility.points"),
        (((0.0, 50.0), (0.0, 60.0)), "visibility.points.1.0"),
        (((0.0, 50.0), (10.0, 5.0)), "visibility.points.1"),
        (((0.0, 50.0), (10.0,)), "visibility.points.1"),
        (((0.0, "far"),), "visibility.points.0.1"),
    ],
)
def test_invalid_tables_name_the_offending_point(points: tuple, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        TableVisibility(points)
    assert err.value.field == field


def test_crest_shorter_than_its_crest_range_is_rejected() -> None:
    with pytest.raises(ConfigError) as err:
        CrestVisibility(r_max=10.0, r_crest=15.0)
    assert err.value.field == "visibility.r_crest"


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"kind": "fog"}, "visibility.kind"),
        ({"kind": "range", "r_max": 3}, "visibility.r_max"),
        ({"kind": "table"}, "visibility.points"),
        ({"kind": "range", "r": -1.0}, "visibility.r"),
        ([], "visibility"),
    ],
)
def test_visibility_from_dict_names_the_offending_field(data: object, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        visibility_from_dict(data)
    assert err.value.field == field


@pytest.mark.parametrize(
    "vis",
    [
        CrestVisibility(45.0, 12.0, 80.0),
        RangeVisibility(22.0),
        TableVisibility(((0.0, 10.0), (5.0, 30.0))),
    ],
)
def test_visibility_round_trips_through_its_dict(vis) -> None:
    back = visibility_from_dict(vis.to_dict())
    assert back.to_dict() == vis.to_dict()
    p = np.linspace(-10.0, 100.0, 23)
    np.testing.assert_array_equal(back.fov_end(p), vis.fov_end(p))


@pytest.mark.parametrize(
    ("vis", "monotone"),
    [
        (CrestVisibility(), True),
        (CrestVisibility(r_max=15.0, r_crest=15.0), True),
        (RangeVisibility(30.0), True),
        (TableVisibility(((0.0, 40.0), (30.0, 45.0), (50.0, 60.0))), True),
        (TableVisibility(((0.0, 40.0), (30.0, 80.0), (50.0, 60.0))), False),
        (TableVisibility(((0.0, 40.0),)), True),
    ],
)
def test_monotone_says_whether_the_view_can_shrink_ahead(vis, monotone) -> None:
    """`monotone` lets the tree take the view from a stretch's end as its farthest: it must
    hold wherever it is claimed (checked densely) and be denied where the view shrinks."""
    assert vis.monotone is monotone
    p = np.linspace(-50.0, 150.0, 20001)
    assert bool(np.all(np.diff(vis.fov_end(p)) >= 0.0)) is monotone


@pytest.mark.parametrize(
    ("vis", "narrowing"),
    [
        (CrestVisibility(), True),
        (CrestVisibility(r_max=15.0, r_crest=15.0), True),
        (CrestVisibility(r_max=60.0, r_crest=5.0, p_crest=-20.0), True),
        (RangeVisibility(30.0), True),
        (TableVisibility(((0.0, 40.0), (30.0, 45.0), (50.0, 65.0))), True),  # a slope of 1
        (TableVisibility(((0.0, 50.0), (20.0, 40.0), (40.0, 60.0))), True),  # shrinks, slope ≤ 1
        (TableVisibility(((0.0, 40.0), (30.0, 45.0), (50.0, 65.5))), False),
        (TableVisibility(((0.0, 40.0),)), True),
    ],
)
def test_range_nonincreasing_says_whether_the_view_can_reach_farther_ahead(vis, narrowing) -> None:
    """`range_nonincreasing` lets the tree take a stretch's end as where the view leaves the
    least room ahead: `fov_end(p) - p` must never grow wherever it is claimed (checked
    densely, to rounding) and must grow somewhere where it is denied."""
    assert vis.range_nonincreasing is narrowing
    p = np.linspace(-50.0, 150.0, 20001)
    assert bool(np.all(np.diff(vis.fov_end(p) - p) <= 1e-9)) is narrowing
