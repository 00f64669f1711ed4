"""The smoothing QP (planner.smoothing) and the exact checks of its plans (planner.trajcheck)."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

from planner import EgoState, Observation, Planner, PlannerConfig, VehicleObs
from planner.checks import World, check_prepare
from planner.crossing_checks import check_first_level
from planner.planners import output_times
from planner.segments import Segments
from planner.smoothing import QPModel, QPSolution, QPSolver, Smoother, SmoothingStatus, qp_grid
from planner.trajcheck import (
    JerkProfile,
    feasible,
    first_level_failure,
    hope_clear,
    prepare_failure,
    prepare_instants,
)
from planner.visibility import PAPER_CREST

CFG = PlannerConfig.paper()
LIM = CFG.ego_limits
V_STAR = math.sqrt(151.0) - 1.0  # 0.2 v + v²/10 = 15


def scalar_profile(
    t: np.ndarray,
    p0: float,
    v0: float,
    a0: float,
    j: np.ndarray,
    times: np.ndarray,
    steps: int = 2000,
) -> np.ndarray:
    """Slow reference: integrate each piece in `steps` exact sub-steps, then read `p, v, a`."""
    out = []
    for tt in times:
        p, v, a = p0, v0, a0
        for k in range(len(j)):
            h = min(t[k + 1], tt) - t[k]
            if h <= 0:
                break
            dt = h / steps
            for _ in range(steps):
                p += v * dt + a * dt * dt / 2 + j[k] * dt**3 / 6
                v += a * dt + j[k] * dt * dt / 2
                a += j[k] * dt
        out.append((p, v, a))
    return np.array(out)


# Exact dynamics --------------------------------------------------------------------------------


def test_profile_matches_the_constant_jerk_closed_form_across_knots():
    t = np.linspace(0.0, 1.0, 11)
    prof = JerkProfile.simulate(t, 3.0, 10.0, -1.0, np.full(10, 2.5))
    for tt in (0.0, 0.05, 0.3, 0.77, 1.0):
        p, v, a = (float(z[0]) for z in prof.state_at(np.array([tt])))
        assert p == pytest.approx(3.0 + 10.0 * tt - 0.5 * tt**2 + 2.5 * tt**3 / 6, abs=1e-12)
        assert v == pytest.approx(10.0 - tt + 1.25 * tt**2, abs=1e-12)
        assert a == pytest.approx(-1.0 + 2.5 * tt, abs=1e-12)


def test_profile_matches_fine_integration_between_knots():
    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.1, 0.2, 0.35, 0.5])
    j = rng.uniform(-10, 10, size=4)
    times = np.array([0.03, 0.1, 0.17, 0.29, 0.5])
    want = scalar_profile(t, 1.0, 8.0, 0.5, j, times, steps=400)
    got = np.stack(JerkProfile.simulate(t, 1.0, 8.0, 0.5, j).state_at(times), axis=1)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_qp_dynamics_rows_hold_exactly_for_integrated_jerks():
    """Every knot state the QP sees is the exact integration of its jerks: the dynamics rows
    of the constraint matrix vanish on profiles integrated by JerkProfile.simulate."""
    sm = Smoother(CFG, PAPER_CREST, prepare=True, first_level=True)
    rng = np.random.default_rng(7)
    j = rng.uniform(-10, 10, size=sm.model.n)
    prof = JerkProfile.simulate(sm.model.t, 0.0, 0.0, 0.0, j)
    x = np.concatenate([prof.p, prof.v, prof.a, prof.j])
    residual = (sm.model.A @ x)[sm.model.sl["dyn"]]
    assert np.abs(residual).max() < 1e-12
    # A wrong integration (Euler) would not satisfy them.
    euler_v = np.concatenate([[0.0], np.cumsum(prof.a[:-1] * sm.model.h)])
    x_bad = np.concatenate([prof.p, euler_v, prof.a, prof.j])
    assert np.abs((sm.model.A @ x_bad)[sm.model.sl["dyn"]]).max() > 1e-4


def test_grid_has_the_planning_instants_as_knots():
    t = qp_grid(CFG)
    assert t[0] == 0.0 and t[-1] == pytest.approx(CFG.horizon)
    assert np.allclose(np.diff(t), CFG.qp_dt)
    for ti in prepare_instants(CFG):
        assert np.min(np.abs(t - ti)) < 1e-9


def test_served_samples_are_exact_at_dt_out_and_at_t_p():
    planner = Planner(CFG, PAPER_CREST)
    plan = planner.plan(Observation(0.0, EgoState(20.0, 12.0, -0.5)))
    assert plan.smoothing["applied"] is True
    times = output_times(CFG)
    k = round(CFG.t_p / CFG.dt_out)
    assert plan.trajectory.t[k] == pytest.approx(CFG.t_p)
    assert plan.trajectory.t[1] - plan.trajectory.t[0] == pytest.approx(CFG.dt_out)
    assert times.size == plan.trajectory.t.size


# Exact checks of piecewise-constant-jerk profiles ---------------------------------------------


def test_feasibility_sees_a_speed_dip_between_knots():
    """Knots at v ≥ 0, but the vertex inside the piece goes below zero."""
    t = np.array([0.0, 0.2])
    dense = np.linspace(0.0, 0.2, 2001)
    # v(s) = v0 - 2 s + 10 s²: its vertex at s = 0.1 is v0 - 0.1.
    dip = JerkProfile.simulate(t, 0.0, 0.08, -2.0, np.array([20.0]))
    assert dip.v.min() >= 0.0
    assert dip.state_at(dense)[1].min() < 0.0  # the dense reference sees the dip
    assert not feasible(dip, LIM)
    fine = JerkProfile.simulate(t, 0.0, 0.12, -2.0, np.array([20.0]))
    assert fine.state_at(dense)[1].min() > 0.0
    assert feasible(fine, LIM)


def test_hope_is_checked_between_knots_not_only_at_them():
    t = np.array([0.0, 0.5, 1.0])
    # Faster than the other, then braking very hard: ahead of its prediction between knots.
    prof = JerkProfile.simulate(t, 0.0, 10.0, 0.0, np.array([-150.0, 150.0]))
    x, u = 1.0, 2.0
    dense_t = np.linspace(0.0, 1.0, 5001)
    dense_p = prof.state_at(dense_t)[0]
    assert np.all(prof.p <= x + u * prof.t)  # the knots pass
    assert (dense_p > x + u * dense_t).any()  # the trajectory does not
    assert not hope_clear(prof, x, u, 0.0)
    assert hope_clear(prof, x + 1.0, u, 0.0)
    assert bool(np.all(dense_p <= x + 1.0 + u * dense_t))


@pytest.mark.parametrize("v", [V_STAR - 0.05, V_STAR - 1e-4, V_STAR + 1e-4, V_STAR + 0.05])
def test_prepare_and_first_level_agree_with_the_tree_on_constant_speed(v):
    """A constant-speed plan is both a quartic segment chain and a zero-jerk profile: the
    tree's checks and these must give the same verdict, close to the boundary v*."""
    p0 = 60.0  # past the crest: fov_end = p + 15
    world = World(np.zeros(0), np.zeros(0), float(PAPER_CREST.fov_end(p0)))
    prof = JerkProfile.simulate(qp_grid(CFG), p0, v, 0.0, np.zeros(qp_grid(CFG).size - 1))
    h = np.array([world.h0])
    tree_ok = True
    for start, dur in zip(CFG.level_starts, CFG.level_durations, strict=True):
        seg = Segments(
            np.array([p0 + v * start]),
            np.array([v]),
            np.zeros(1),
            np.zeros(1),
            np.zeros(1),
            np.array([dur]),
            dur,
        )
        ok, h, _ = check_prepare(seg, start, h, world, CFG, PAPER_CREST)
        tree_ok &= bool(ok[0])
        if start == 0.0:
            first = bool(check_first_level(seg, world, CFG)[0])
    assert (prepare_failure(prof, world, CFG, PAPER_CREST) == "") == tree_ok
    assert (first_level_failure(prof, world, CFG) == "") == first
    assert tree_ok == (v < V_STAR)


# The smoother in the planner ------------------------------------------------------------------


def test_smoothed_plan_is_served_and_much_smoother_than_its_branch():
    planner = Planner(CFG, PAPER_CREST)
    plan = planner.plan(Observation(0.0, EgoState(0.0, 14.0, 0.0)))
    assert plan.smoothing["applied"] is True
    assert plan.smoothing["status"] == "solved"
    times = output_times(CFG)
    from planner import Trajectory

    p, v, a = plan.branch.sample(times, joints="right")
    branch = Trajectory.from_samples(CFG.dt_out, times, p, v, a)
    assert plan.trajectory.jerk_cost() < 0.7 * branch.jerk_cost()


def test_the_qp_model_is_set_up_once_per_configuration(monkeypatch):
    from planner.smoothing.model import shared_model

    shared_model.cache_clear()
    built = []
    original = QPModel._build
    monkeypatch.setattr(QPModel, "_build", lambda self: built.append(1) or original(self))
    planner = Planner(CFG, PAPER_CREST)
    for k in range(3):
        planner.plan(Observation(0.2 * k, EgoState(2.8 * k, 14.0, 0.0)))
    assert built == [1]
    again = Planner(CFG, PAPER_CREST)  # another session of the same configuration
    assert again.plan(Observation(0.0, EgoState(0.0, 14.0, 0.0))).smoothing["applied"] is True
    assert built == [1]
    Planner(CFG.replace(qp_w_jerk=CFG.qp_w_jerk + 1.0), PAPER_CREST)  # another configuration
    assert built == [1, 1]
    assert (
        Planner(CFG, PAPER_CREST, smoothing=False)
        .plan(Observation(0.0, EgoState(0.0, 14.0)))
        .smoothing["status"]
        == "disabled"
    )


def _hair_solution(
    model: QPModel, ego: tuple[float, float, float], ref: JerkProfile, excess: float
) -> QPSolution:
    """A 'solution' that accelerates over two pieces to `v_max + excess` and holds it."""
    h = model.h[0]
    jump = (LIM.v_max + excess - ego[1]) / (h * h)
    j = np.zeros(model.n)
    j[0], j[1] = jump, -jump
    prof = JerkProfile.simulate(model.t, *ego, j)
    x = np.concatenate([prof.p - ref.p, prof.v - ref.v, prof.a - ref.a, j - ref.j])
    return QPSolution(SmoothingStatus.SOLVED, x, 1, 0.1, np.zeros(model.m))


@pytest.mark.parametrize(("excess", "served"), [(1e-7, False), (-1e-7, True)])
def test_a_solution_a_hair_beyond_a_bound_is_refused_and_the_branch_served(
    monkeypatch, excess, served
):
    planner = Planner(CFG, PAPER_CREST, variant="hope_only")
    obs = Observation(0.0, EgoState(0.0, 14.9, 0.0))

    def fake(self, q, lo, hi, t0, ego, ref):
        return _hair_solution(self.model, ego, ref, excess), np.zeros(self.m, dtype=bool)

    monkeypatch.setattr(QPSolver, "_solve_working_set", fake)
    plan = planner.plan(obs)
    assert plan.smoothing["applied"] is served
    times = output_times(CFG)
    if served:
        assert plan.trajectory.v.max() == pytest.approx(LIM.v_max - 1e-7, abs=1e-12)
    else:
        assert "feasibility" in plan.smoothing["reason"]
        np.testing.assert_array_equal(plan.trajectory.v, plan.branch.sample(times)[1])


def test_an_infeasible_qp_serves_the_branch(monkeypatch):
    planner = Planner(CFG, PAPER_CREST)
    obs = Observation(0.0, EgoState(20.0, 12.0, 0.0))
    original = Smoother.bounds

    def impossible(self, ref, world, vis=None):
        lo, hi = original(self, ref, world, vis)
        hi[self.model.sl["p"].stop - 1] = -1000.0  # end 1 km behind the branch in 5 s: impossible
        return lo, hi

    monkeypatch.setattr(Smoother, "bounds", impossible)
    plan = planner.plan(obs)
    assert plan.status == "nominal"
    assert plan.smoothing["applied"] is False
    assert plan.smoothing["status"] in {"infeasible", "time_limit", "max_iter", "inaccurate"}
    np.testing.assert_array_equal(plan.trajectory.p, plan.branch.sample(output_times(CFG))[0])


def test_crossed_bounds_never_reach_the_solver_and_nothing_is_printed(monkeypatch, capfd):
    """A speed row whose lower limit lies above its upper one (no point meets it): OSQP would
    refuse the update and print an error; the smoother says infeasible without asking it."""
    planner = Planner(CFG, PAPER_CREST)
    obs = Observation(0.0, EgoState(20.0, 12.0, 0.0))
    original = Smoother.bounds

    def crossed(self, ref, world, vis=None):
        lo, hi = original(self, ref, world, vis)
        row = self.model.sl["v"].start + 3
        lo[row], hi[row] = hi[row] + 0.5, hi[row]
        return lo, hi

    monkeypatch.setattr(Smoother, "bounds", crossed)
    monkeypatch.setattr(
        planner._smoother.solver._solver,
        "update",
        lambda **kw: pytest.fail("crossed bounds reached OSQP"),
    )
    plan = planner.plan(obs)
    assert plan.status == "nominal" and plan.smoothing["applied"] is False
    assert plan.smoothing["status"] == "infeasible"
    assert re.fullmatch(
        r"bounds cross \(lower above upper\) in row v\[\d+\]", plan.smoothing["reason"]
    )
    assert capfd.readouterr() == ("", "")


def test_a_solver_error_or_time_out_serves_the_branch(monkeypatch):
    obs = Observation(0.0, EgoState(20.0, 12.0, 0.0))
    planner = Planner(CFG, PAPER_CREST)

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(planner._smoother.solver._solver, "solve", boom)
    plan = planner.plan(obs)
    assert plan.smoothing == {
        "applied": False,
        "status": "failed",
        "solve_ms": 0.0,
        "reason": "solver error: solver exploded",
    }
    np.testing.assert_array_equal(plan.trajectory.p, plan.branch.sample(output_times(CFG))[0])
    slow = Planner(CFG.replace(qp_time_limit=1e-7), PAPER_CREST).plan(obs)
    assert slow.smoothing["applied"] is False
    assert slow.smoothing["status"] == "time_limit"


def test_warm_start_is_the_previous_solution_shifted_by_the_elapsed_time(monkeypatch):
    planner = Planner(CFG, PAPER_CREST, smoothing=False)
    world = World(np.zeros(0), np.zeros(0), 50.0)
    ego1, ego2 = (10.0, 13.0, -0.8), (12.6, 12.85, -0.7)
    b1 = planner.plan(Observation(0.0, EgoState(*ego1)), 50.0).branch
    b2 = planner.plan(Observation(0.0, EgoState(*ego2)), 50.0).branch
    sm = Smoother(CFG, PAPER_CREST, prepare=True, first_level=True)
    r1 = sm.smooth(ego1, b1, world, t0=0.0)
    assert r1.status == SmoothingStatus.SOLVED
    starts: list[np.ndarray] = []
    real = sm.solver._solver.warm_start

    def record(x: np.ndarray, y: np.ndarray) -> None:
        starts.append(np.array(x))
        real(x=x, y=y)

    monkeypatch.setattr(sm.solver._solver, "warm_start", record)
    knots = 2
    r2 = sm.smooth(ego2, b2, world, t0=knots * CFG.qp_dt)
    assert r2.status == SmoothingStatus.SOLVED and len(starts) == 1
    n = sm.model.n
    ref2 = sm.reference(ego2, b2)
    j_start = ref2.j + starts[0][3 * n + 3 :]
    assert r1.profile is not None
    np.testing.assert_allclose(j_start, np.concatenate([r1.profile.j[knots:], np.zeros(knots)]))
    sm.smooth(ego2, b2, world, t0=knots * CFG.qp_dt + 0.013)  # not a whole number of knots
    assert len(starts) == 1  # no shifted start: OSQP keeps its last iterate


def test_the_served_plan_passes_the_checks_of_its_variant_near_a_stopped_vehicle():
    obs = Observation(3.0, EgoState(40.0, 11.0, -1.0), (VehicleObs("stopped", 70.0, 0.0),))
    served = 0
    for variant in ("hope_only", "safety_filter", "contingency"):
        plan = Planner(CFG, PAPER_CREST, variant=variant).plan(obs, 55.0)
        if not plan.smoothing["applied"]:
            continue
        served += 1
        assert plan.trajectory.p.max() <= 70.0
        assert plan.trajectory.v.min() >= 0.0
        assert plan.trajectory.a.min() >= LIM.a_min - 1e-9
        if variant != "hope_only":  # braking from the next instant stays behind the vehicle
            k = round(CFG.t_p / CFG.dt_out)
            p, v = plan.trajectory.p[k], plan.trajectory.v[k]
            assert p + v * v / (-2.0 * LIM.a_min) <= 70.0
    assert served >= 2  # the test is about served smoothed plans: some must be served


# The exact step (DAQP) ---------------------------------------------------------------------


def _planner_problem(
    variant: str,
    t: float,
    ego: tuple[float, float, float],
    vehicles: tuple[VehicleObs, ...],
    hidden: float,
):
    """The smoother `variant`'s planner uses, and its QP for the planner's branch."""
    obs = Observation(t, EgoState(*ego), vehicles, None if math.isinf(hidden) else hidden)
    planner = Planner(CFG, PAPER_CREST, variant=variant)
    sm = planner._smoother
    plan = Planner(CFG, PAPER_CREST, variant=variant, smoothing=False).plan(obs, hidden)
    world = World(np.array([v.p for v in vehicles]), np.array([v.v for v in vehicles]), hidden)
    ref = sm.reference(ego, plan.branch)
    lo, hi = sm.bounds(ref, world)
    return sm, sm.linear_cost(ref), lo, hi


def _cost(sm: Smoother, q: np.ndarray, x: np.ndarray) -> float:
    """The QP's objective at `x` (OSQP holds the upper triangle of `P`)."""
    full = sm.model.P + sm.model.P.T - sp.diags(sm.model.P.diagonal())
    return float(0.5 * x @ (full @ x) + q @ x)


def _stopping_problem():
    """A smoother and its QP for an ego braking towards a stopped vehicle (many active rows)."""
    return _planner_problem(
        "contingency", 3.0, (40.0, 11.0, -1.0), (VehicleObs("stopped", 70.0, 0.0),), 55.0
    )


def _tight(sm: Smoother, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Any:
    """OSQP to 1e-10 with its polish: the optimum to compare against."""
    import osqp

    tight = osqp.OSQP()
    tight.setup(
        sm.model.P,
        q,
        sm.model.A,
        lo,
        hi,
        verbose=False,
        eps_abs=1e-10,
        eps_rel=1e-10,
        max_iter=200000,
        polishing=True,
    )
    res = tight.solve(raise_error=False)
    assert res.info.status in ("solved", "solved inaccurate")
    return res


def _assert_optimal(sm: Smoother, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, dj, best):
    x = sm.model.M @ dj
    z = sm.model.A @ x
    assert np.all(z <= hi + 1e-9) and np.all(z >= lo - 1e-9)  # every row, dynamics included
    least = _cost(sm, q, np.array(best.x))
    assert _cost(sm, q, x) <= least + 1e-7 * max(1.0, abs(least))  # none better than it
    np.testing.assert_allclose(x, best.x, atol=1e-5)


def test_exact_step_reaches_the_optimum_from_any_starting_set():
    sm, q, lo, hi = _stopping_problem()
    best = _tight(sm, q, lo, hi)
    sm.solver._deadline = math.inf  # the exact step alone, without a solve's time limit
    rng = np.random.default_rng(5)
    guesses = {
        "nothing": np.zeros(sm.model.m),
        "osqp's optimum": np.array(best.y),
        "random signs": rng.choice([-1.0, 0.0, 1.0], size=sm.model.m),
        "every row": np.ones(sm.model.m),  # far more rows than jerks
    }
    for why, y in guesses.items():
        dj, status, _ = sm.solver._exact(q, lo, hi, y)
        assert status is SmoothingStatus.SOLVED, why
        _assert_optimal(sm, q, lo, hi, dj, best)


def test_exact_step_reports_an_infeasible_qp_as_infeasible():
    sm, q, lo, hi = _stopping_problem()
    hi = hi.copy()
    hi[sm.model.sl["p"].stop - 1] = -1000.0  # end 1 km behind the branch: no point meets it
    sm.solver._deadline = math.inf
    dj, status, _ = sm.solver._exact(q, lo, hi, np.zeros(sm.model.m))
    assert dj is None and status is SmoothingStatus.INFEASIBLE


def test_margins_keep_a_reference_at_a_limit_feasible():
    sm = Smoother(CFG, PAPER_CREST, prepare=False, first_level=False)
    free = World(np.zeros(0), np.zeros(0), 1e3)
    braking = JerkProfile.simulate(
        sm.model.t, 0.0, 14.0, LIM.a_min, np.zeros(sm.model.n)
    )  # a = a_min
    lo, hi = sm.bounds(braking, free)
    a_rows = sm.model.sl["a"]
    assert np.all(lo[a_rows] == 0.0)  # a_min itself, not a_min + margin: the reference is allowed
    assert np.all(hi[a_rows] > 7.0)
    cruise = JerkProfile.simulate(
        sm.model.t, 0.0, LIM.v_max, 0.0, np.zeros(sm.model.n)
    )  # v = v_max
    _, hi_c = sm.bounds(cruise, free)
    assert np.all(hi_c[sm.model.sl["v"]] == 0.0)
    stop = JerkProfile.simulate(sm.model.t, 0.0, 0.0, 0.0, np.zeros(sm.model.n))  # standing still
    lo_s, _ = sm.bounds(stop, free)
    assert np.all(lo_s[sm.model.sl["v"]] == 0.0)
    moving = JerkProfile.simulate(
        sm.model.t, 0.0, 5.0, 0.0, np.zeros(sm.model.n)
    )  # far from the limits
    lo_m, hi_m = sm.bounds(moving, free)
    np.testing.assert_allclose(lo_m[sm.model.sl["v"]], 1e-6 - 5.0)  # the margin is kept elsewhere
    np.testing.assert_allclose(hi_m[sm.model.sl["v"]], LIM.v_max - 1e-6 - 5.0)


def test_a_branch_that_stops_between_knots_gives_a_reference_at_rest():
    # A state of the crest-hidden closed loop: the branch brakes at a_min to a stop between
    # two knots; its knot accelerations alone would end at a speed below zero.
    planner = Planner(CFG, PAPER_CREST, variant="safety_filter", smoothing=False)
    ego = (56.81, 10.475, 1.589)
    obs = Observation(5.2, EgoState(*ego), (VehicleObs("stopped", 70.0, 0.0),))
    branch = planner.plan(obs, 71.81).branch
    sm = Smoother(CFG, PAPER_CREST, prepare=False, first_level=True)
    _, v_b, a_b = branch.sample(sm.model.t, joints="right")
    assert v_b[-1] <= 1e-9  # the branch brakes to a stop
    raw = JerkProfile.simulate(
        sm.model.t, *ego, np.diff(np.concatenate([[ego[2]], a_b[1:]])) / sm.model.h
    )
    assert raw.v.min() < -1e-3  # the overshoot this is about
    ref = sm.reference(ego, branch)
    assert ref.v.min() >= 0.0  # no overshoot below zero
    rest = np.flatnonzero(ref.v == 0.0)
    assert rest.size and np.all(ref.v[rest[0] :] == 0.0) and np.all(ref.a[rest[0] :] == 0.0)


def test_a_branch_that_stops_and_pulls_away_gives_a_reference_at_rest_then_moving():
    # A state of the crest-hidden closed loop: the branch brakes at a_min to a stop between
    # two knots, waits, and pulls away; its knot accelerations alone would stay below zero
    # until it does (every speed row broken: the QP was then inaccurate, the branch served).
    ego = (63.417, 7.127, -5.0)
    obs = Observation(6.0, EgoState(*ego), (VehicleObs("stopped", 70.0, 0.0),), 78.417)
    branch = (
        Planner(CFG, PAPER_CREST, variant="contingency", smoothing=False).plan(obs, 78.417).branch
    )
    sm = Smoother(CFG, PAPER_CREST, prepare=True, first_level=True)
    _, v_b, a_b = branch.sample(sm.model.t, joints="right")
    assert v_b[8:13].max() <= 1e-9 and v_b[-1] > 0.5  # at rest, then pulling away
    raw = JerkProfile.simulate(
        sm.model.t, *ego, np.diff(np.concatenate([[ego[2]], a_b[1:]])) / sm.model.h
    )
    assert raw.v[8:13].max() < -0.1  # the overshoot this is about
    ref = sm.reference(ego, branch)
    assert ref.v.min() >= 0.0
    rest = np.flatnonzero(ref.v == 0.0)
    assert rest.size >= 5 and np.all(ref.a[rest] == 0.0)
    moving = np.flatnonzero(v_b > 1e-9)
    after = moving[moving > rest[-1]]
    assert after.size >= 8
    np.testing.assert_allclose(ref.v[after], v_b[after], atol=0.01)  # with the branch again
    again = JerkProfile.simulate(sm.model.t, *ego, ref.j)  # the exact zeros are the jerks' own
    np.testing.assert_allclose(again.v, ref.v, atol=1e-12)
    np.testing.assert_allclose(again.a, ref.a, atol=1e-12)


def test_a_branch_that_stops_where_its_knot_accelerations_fall_short_gives_a_reference_at_rest():
    # Approaching a stopped car, the branch comes to rest between knots; its knot
    # accelerations alone leave the reference creeping on (above zero to the horizon's end),
    # past where the branch stands: every later hope row broken.
    ego = (70.0 - 1.74**2 / 10 - 1.5, 1.74, 0.0)
    obs = Observation(5.2, EgoState(*ego), (VehicleObs("stopped", 70.0, 0.0),), ego[0] + 15)
    branch = Planner(CFG, PAPER_CREST, variant="contingency", smoothing=False).plan(obs).branch
    sm = Smoother(CFG, PAPER_CREST, prepare=True, first_level=True)
    p_b, v_b, a_b = branch.sample(sm.model.t, joints="right")
    raw = JerkProfile.simulate(
        sm.model.t, *ego, np.diff(np.concatenate([[ego[2]], a_b[1:]])) / sm.model.h
    )
    assert v_b[-1] <= 1e-9 and raw.v[-1] > 0.02  # the creep this is about
    assert raw.p[-1] - p_b[-1] > 0.1
    ref = sm.reference(ego, branch)
    at_rest = int(np.flatnonzero(v_b <= 1e-9)[0])
    np.testing.assert_allclose(ref.v[at_rest:], 0.0, atol=1e-12)  # at rest from there on
    np.testing.assert_allclose(ref.a[at_rest:], 0.0, atol=1e-12)
    assert ref.v.min() >= 0.0
    assert ref.p[-1] - p_b[-1] < 0.05  # it stands within centimetres of the branch


def test_served_speeds_a_rounding_error_below_zero_are_zero():
    from planner import Trajectory

    t = np.array([0.0, 0.02, 0.04])
    traj = Trajectory.from_samples(
        0.02, t, np.zeros(3), np.array([1.0, -4e-16, -1e-3]), np.zeros(3)
    )
    assert traj.v[1] == 0.0
    assert traj.v[2] == -1e-3  # a real negative speed is not hidden


@pytest.mark.parametrize(
    ("variant", "t", "ego", "vehicles", "hidden"),
    [
        # Crest-free, reaching v_max: steps of rounding size were blocked, again and again, by
        # rows met to rounding.
        pytest.param("hope_only", 0.6, (7.57, 14.06, 0.2), (), math.inf, id="rounding-size-steps"),
        # Crest-hidden, braking to a stop behind the stopped vehicle: releasing every
        # wrong-signed row at once was undone at once, by a step of length zero.
        pytest.param(
            "contingency",
            6.6,
            (66.68494622615832, 4.6182244583630965, -4.489843110993825),
            (VehicleObs("stopped", 70.0, 0.0),),
            81.68494622615832,
            id="one-wrong-row-at-a-time",
        ),
    ],
)
def test_exact_step_reaches_the_optimum_from_a_loose_iterate(variant, t, ego, vehicles, hidden):
    """States of the paper's closed loops where the former home-made polish, from OSQP's
    first-stage iterate, once ran out of rounds."""
    import osqp

    sm, q, lo, hi = _planner_problem(variant, t, ego, vehicles, hidden)
    best = _tight(sm, q, lo, hi)
    loose = osqp.OSQP()  # what OSQP's stage hands the exact step
    loose.setup(
        sm.model.P,
        q,
        sm.model.A,
        lo,
        hi,
        verbose=False,
        eps_abs=1e-3,
        eps_rel=1e-3,
        max_iter=25,
        polishing=False,
    )
    res = loose.solve(raise_error=False)
    sm.solver._deadline = math.inf
    dj, status, _ = sm.solver._exact(q, lo, hi, np.array(res.y))
    assert status is SmoothingStatus.SOLVED
    _assert_optimal(sm, q, lo, hi, dj, best)


def test_a_reference_that_passes_the_prepare_check_gets_prepare_budgets_it_meets(monkeypatch):
    # Behind a corner the lead is tracked, and the check raises its lowest position to what the
    # ego will have seen by then; budgets from its raw position would ask for slack the
    # reference does not need (and the QP was infeasible where the branch was fine).
    from clients.sim.simulator import simulate
    from clients.sim.sweep import corner_scenario, plateau_scenario

    seen = {"checked": 0, "tracked": 0, "unmet": []}
    original = Smoother.smooth

    def spy(self, ego, branch, world, t0=None, vis=None):
        ref = self.reference(ego, branch)
        vis_ = vis if vis is not None else self.visibility
        if (
            self.prepare
            and prepare_failure(ref, world, self.cfg, vis_) == ""
            and feasible(ref, self.cfg.ego_limits)
        ):
            _, hi = self.bounds(ref, world, vis_)
            seen["checked"] += 1
            seen["tracked"] += bool(world.tracked_x.size)
            rows = np.r_[self.model.sl["q"], self.model.sl["q_rel"], self.model.sl["w"]]
            if np.any(hi[rows] < 0.0):
                seen["unmet"].append((ego, float(hi[rows].min())))
        return original(self, ego, branch, world, t0, vis)

    monkeypatch.setattr(Smoother, "smooth", spy)
    rng = np.random.default_rng(5)
    for make in (corner_scenario, plateau_scenario, corner_scenario, plateau_scenario):
        simulate(make(rng), "contingency", smoothing=True)
    assert seen["tracked"] >= 20  # the case this is about is there
    assert seen["unmet"] == []
