"""The simulator's own mechanics: vehicle motion within limits, observation cut, collisions."""

from __future__ import annotations

import numpy as np
import pytest

from clients.sim.audit import KINEMATIC_TOL, kinematic_error
from clients.sim.scenario import load_scenario, scenario_from_dict
from clients.sim.simulator import advance, simulate
from clients.sim.transport import observation_from_dict
from planner import ConfigError


def test_advance_stops_exactly_at_zero_speed_within_a_step():
    p, v = advance(0.0, 1.0, -8.0, 0.5, 20.0)
    assert v == 0.0
    assert p == pytest.approx(1.0 / 16.0)  # v² / (2 |a|), not v dt + a dt² / 2 (negative)


def test_advance_caps_speed_at_v_max():
    p, v = advance(0.0, 19.0, 3.0, 1.0, 20.0)
    assert v == 20.0
    t_cap = 1.0 / 3.0
    assert p == pytest.approx(19.0 * t_cap + 1.5 * t_cap**2 + 20.0 * (1.0 - t_cap))


def _scenario(vehicles, duration=3.0, v0=10.0, r=30.0):
    return scenario_from_dict(
        {
            "name": "t",
            "duration": duration,
            "dt": 0.02,
            "ego": {"p": 0.0, "v": v0},
            "visibility": {"kind": "range", "r": r},
            "vehicles": vehicles,
        }
    )


def test_vehicles_are_seen_only_inside_the_field_of_view():
    tr = simulate(_scenario([{"id": "far", "p": 45.0, "v": 0.0}]), "contingency", smoothing=False)
    rows = tr["vehicles"]["far"]
    fov = tr["ego"]["fov_end"]
    assert rows["seen"][0] is False
    assert all(s == (x <= f) for s, x, f in zip(rows["seen"], rows["p"], fov, strict=True))
    assert any(rows["seen"])


def test_collision_is_detected_and_ends_the_run():
    # hope_only ignores what it cannot see: 15 m of sight at 15 m/s is too short to stop.
    tr = simulate(
        _scenario([{"id": "wall", "p": 40.0, "v": 0.0}], duration=6.0, v0=15.0, r=15.0),
        "hope_only",
        smoothing=False,
    )
    s = tr["summary"]
    assert s["collision"] is True
    assert s["min_gap"] < 0.0
    assert tr["ego"]["t"][-1] == pytest.approx(s["collision_t"])
    assert tr["ego"]["p"][-1] > tr["vehicles"]["wall"]["p"][-1]  # contact


def test_vehicle_commands_are_clipped_to_the_environment_limits():
    tr = simulate(
        _scenario([{"id": "lead", "p": 20.0, "v": 10.0, "accel": [[0.0, -50.0]]}]),
        "contingency",
        smoothing=False,
    )
    v = tr["vehicles"]["lead"]["v"]
    # clipped to -8 m/s²: 10 m/s takes 1.25 s to stop, not 0.2 s
    assert v[50] == pytest.approx(10.0 - 8.0 * 1.0)


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"ego": {"p": 0, "v": 1}}, "t"),
        ({"t": 0, "ego": {"p": 0}}, "ego.v"),
        ({"t": 0, "ego": {"p": 0, "v": 1}, "vehicles": [{"id": "a", "p": 3}]}, "vehicles.0.v"),
    ],
)
def test_in_process_observation_missing_a_field_names_it(doc, field):
    with pytest.raises(ConfigError) as err:
        observation_from_dict(doc)
    assert err.value.field == field


@pytest.mark.parametrize("planner", ["hope_only", "safety_filter", "contingency"])
@pytest.mark.parametrize("name", ["crest-free", "crest-hidden"])
def test_the_ego_moves_every_step_as_its_speeds_say(name, planner):
    """No frozen step at a replan: the displacement of every step is what its speeds and
    accelerations imply (to 2 mm), and the ego advances whenever it is moving."""
    tr = simulate(load_scenario(name), planner)
    assert kinematic_error(tr) <= KINEMATIC_TOL
    p, v = np.asarray(tr["ego"]["p"]), np.asarray(tr["ego"]["v"])
    moving = np.minimum(v[:-1], v[1:]) > 0.1  # at least 0.1 m/s over the whole step
    assert np.all(np.diff(p)[moving] > 0.5 * 0.1 * 0.02)


def test_kinematic_check_flags_a_frozen_step():
    tr = simulate(load_scenario("crest-free"), "contingency", smoothing=False)
    ego = tr["ego"]
    ego["p"][11] = ego["p"][10]  # the ego "waits" one step at 14 m/s
    assert kinematic_error(tr) > 0.2
