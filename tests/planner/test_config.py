"""Planner configuration: the paper's defaults, derived values and validation naming fields."""

from __future__ import annotations

import dataclasses
import math

import pytest

from planner.config import ENV_DEFAULT, Limits, PlannerConfig
from planner.errors import ConfigError, HopeplanError


def test_defaults_are_the_papers_values_but_for_a_standstill_gap() -> None:
    cfg = PlannerConfig()
    assert (cfg.v_des, cfg.lambda_v, cfg.t_p, cfg.horizon) == (15.0, 1.0, 0.2, 5.0)
    assert (cfg.levels, cfg.bins, cfg.samples, cfg.min_gap) == (5, 32, 128, 2.0)
    assert cfg.ego_limits == Limits(v_max=15.0, a_min=-5.0, a_max=3.0)
    assert cfg.env_limits == Limits(v_max=20.0, a_min=-8.0, a_max=3.0) == ENV_DEFAULT
    assert PlannerConfig.paper() == cfg.replace(min_gap=0.0)
    assert PlannerConfig.paper(bins=8).bins == 8


def test_first_level_lasts_one_cycle_and_the_rest_share_the_horizon() -> None:
    cfg = PlannerConfig()
    assert cfg.level_durations == pytest.approx((0.2, 1.2, 1.2, 1.2, 1.2))
    assert cfg.level_starts == pytest.approx((0.0, 0.2, 1.4, 2.6, 3.8))
    assert sum(cfg.level_durations) == pytest.approx(cfg.horizon)
    assert PlannerConfig(levels=1).level_durations == (5.0,)


def test_derived_values_follow_a_replaced_field() -> None:
    cfg = PlannerConfig().replace(horizon=8.2, levels=3)
    assert cfg.level_durations == pytest.approx((0.2, 4.0, 4.0))


def test_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PlannerConfig().bins = 3  # type: ignore[misc]


def field_of(data: dict) -> str:
    with pytest.raises(ConfigError) as err:
        PlannerConfig.from_dict(data)
    return err.value.field


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"bins": 0}, "bins"),
        ({"bins": 1.5}, "bins"),
        ({"bins": True}, "bins"),
        ({"samples": 1}, "samples"),
        ({"levels": 13}, "levels"),
        ({"v_des": "fast"}, "v_des"),
        ({"v_des": math.nan}, "v_des"),
        ({"v_des": 16.0}, "v_des"),
        ({"t_p": 0.0}, "t_p"),
        ({"horizon": 0.1}, "horizon"),
        ({"dt_out": 0.03}, "dt_out"),
        ({"min_gap": -1.0}, "min_gap"),
        ({"ego_limits": {"a_min": 1.0}}, "ego_limits.a_min"),
        ({"ego_limits": {"v_max": 0.0}}, "ego_limits.v_max"),
        ({"env_limits": {"a_max": -1.0}}, "env_limits.a_max"),
        ({"ego_limits": {"jerk": 1.0}}, "ego_limits.jerk"),
        ({"ego_limits": 5}, "ego_limits"),
        ({"warp_speed": 9}, "warp_speed"),
        # Lowering the ego's top speed below v_des makes v_des the offending field.
        ({"ego_limits": {"v_max": 10.0}}, "v_des"),
    ],
)
def test_invalid_values_raise_a_config_error_naming_the_field(data: dict, field: str) -> None:
    assert field_of(data) == field


def test_config_error_is_a_value_error_and_a_hopeplan_error() -> None:
    with pytest.raises(ConfigError) as err:
        PlannerConfig(bins=0)
    assert isinstance(err.value, ValueError) and isinstance(err.value, HopeplanError)
    assert str(err.value).startswith("bins:")


def test_from_dict_changes_only_the_given_fields() -> None:
    cfg = PlannerConfig.from_dict({"bins": 8, "ego_limits": {"a_min": -6.0}})
    assert cfg.bins == 8
    assert cfg.ego_limits == Limits(v_max=15.0, a_min=-6.0, a_max=3.0)
    assert cfg.replace(bins=32, ego_limits=Limits()) == PlannerConfig()


def test_to_dict_round_trips() -> None:
    cfg = PlannerConfig(bins=7, samples=20, env_limits=Limits(18.0, -7.0, 2.0))
    assert PlannerConfig.from_dict(cfg.to_dict()) == cfg


def test_integers_are_accepted_for_float_fields_and_stored_as_floats() -> None:
    cfg = PlannerConfig.from_dict({"v_des": 12, "ego_limits": {"a_min": -4}})
    assert isinstance(cfg.v_des, float) and cfg.v_des == 12.0
    assert isinstance(cfg.ego_limits.a_min, float)
