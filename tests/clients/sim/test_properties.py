"""Safety over randomized closed loops within the model's assumptions (hypothesis).

Every run: no collision, and braking now is safe at every cycle start (clients.sim.audit). The
larger sweep is `hopeplan sweep --runs 2000` (`make sweep`).
"""

from __future__ import annotations

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from clients.sim.sweep import Hidden, Lead, build_scenario, check_run

hidden_st = st.builds(
    Hidden,
    beyond=st.floats(0, 60),
    v=st.one_of(st.just(0.0), st.floats(0, 4)),
    t_stop=st.floats(0, 8),
)
lead_st = st.builds(
    Lead, ahead=st.floats(5, 60), v=st.floats(0, 20), a=st.floats(-1, 3), t_brake=st.floats(0, 8)
)


@st.composite
def scenarios(draw):
    r_max = draw(st.floats(30, 80))
    sc = build_scenario(
        v0=draw(st.floats(0, 15)),
        r_max=r_max,
        r_crest=draw(st.floats(8, min(25, r_max))),
        p_crest=draw(st.floats(20, 120)),
        hidden=draw(st.lists(hidden_st, max_size=2)),
        leads=draw(st.lists(lead_st, max_size=2)),
        duration=8.0,
    )
    assume(sc is not None)
    return sc


SETTINGS = settings(
    max_examples=110,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@SETTINGS
@given(scenarios())
def test_contingency_is_safe_in_random_closed_loops(scenario):
    assert check_run(scenario, "contingency") == []


@SETTINGS
@given(scenarios())
def test_safety_filter_is_safe_in_random_closed_loops(scenario):
    assert check_run(scenario, "safety_filter") == []
