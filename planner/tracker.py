"""Sequential tracking of the participants the ego does not see now.

What the tracker believes has two parts.

- **Untracked** (`intervals`): a union of closed intervals of the lane where a participant of
  which nothing else is known may be, at any speed in `[0, v_max]`. Between observations every
  interval grows forwards by `v_max Δt` (participants never reverse); at every observation the
  visible region `[p_ego, fov_end]` is cut out of it (perception is perfect there); entry points
  feed it while they are occluded. In one lane without entries it is the ray
  `[max fov_end, ∞)`: the paper's `h(t) = max(h(t-), fov_end(p_ego(t)))`, also for a view that
  shrinks — what was seen empty stays empty, nothing can reach it backwards.
- **Tracked** (`tracked`): a participant seen at `(x, u)` at `t_s` and not seen now keeps its own
  reachable set from that observation, given the environment's limits. At `t_s + τ` its rear
  lies in `[lower, upper]` and its speed is at least `v_lower`: `lower`, `v_lower` brake at
  `a_min` from `(x, u)` to a standstill, `upper` accelerates at `a_max` to `v_max`. Every
  observation that does not see it raises `lower` to the view's end (it is beyond it: a
  participant is seen iff `x ≤ fov_end`) and to the ego's front; from such a raised point it
  brakes on with `v_lower`. It leaves `tracked` when it is seen again; when the view reaches
  past `upper` (it showed every place the participant could be: it has left the lane); or when
  `lower` reaches the untracked set's lower end, where `[lower, upper]` joins the untracked set
  (a participant standing at that lower end is the worse case already).

A seen participant is only a seen one: its own reachable set enters the belief when it vanishes,
not before (a lead that is still in view is not also a phantom standing where it was).

**Guarantee (containment).** Assume that every participant moves forwards with a speed in
`[0, v_max']` and an acceleration in `[a_min, a_max]` of the environment, where `v_max'` is the
larger of `env_limits.v_max` and every speed observed so far (a participant seen faster widens
it, and the belief says so: `speed_above_limit`); that a participant keeps its `id` across
observations; that perception is perfect inside the view; that positions and the view's end
are exact to `POSITION_SLACK`; and that time stamps are exact. Then after every `update` every
participant ahead of the ego that is not seen lies inside `intervals`, or inside
`[lower, upper]` of its `tracked` entry with a speed of at least `v_lower` (which is where the
planner's fallback checks look for it: braking from `(lower, v_lower)` bounds it from below at
every later time). With stamps off by up to `TIME_SLACK` each, the untracked set and `upper`
still contain it, and it is at most the margin below behind `lower` and below `v_lower`.
`tests/planner/test_tracker.py` and `tests/clients/sim/test_views_that_shrink.py` check this over
random worlds; the second against the simulator's own vehicles.

**Margins.**
- `POSITION_SLACK` (1 mm): the untracked set keeps this much of the view's end (a participant
  that rounding puts just inside the view's end may not have been reported seen); a tracked
  participant is raised to this short of the view's end; `upper` gets it, and the view must pass
  `upper` by it before the participant is dropped.
- `TIME_SLACK` (1 ms a stamp): `upper` and the growth of the untracked intervals are taken over
  the elapsed time plus twice this.
- `lower` and `v_lower` get neither: they are exactly what the planner's first-level check
  assumed of the participant when it was last seen (braking from its observed state), so that a
  participant that vanishes leaves the next cycle all the room this cycle's check guaranteed
  (the next cycle always has its braking plan). Stamps off by `δ` each put a participant at
  most `2 δ v_max` behind `lower` and `2 δ |a_min|` below `v_lower`, which `min_gap` must cover
  (4 cm at 20 m/s for δ = 1 ms).

Observations the assumptions do not explain are reported, not ignored (`Belief.warnings`):
`speed_above_limit`, `implausible_motion` (a participant seen outside the reachable set of its
previous observation) and `unexpected_participant` (a new participant where nothing could hide).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from planner.config import Limits
from planner.crossing import CrossingBelief
from planner.errors import ConfigError
from planner.margins import POSITION_SLACK, SPEED_SLACK, TIME_SLACK

INF = math.inf
MAX_INTERVALS = 64


@dataclass(frozen=True, slots=True)
class Interval:
    lo: float
    hi: float


@dataclass(frozen=True, slots=True)
class BeliefWarning:
    """An observation that the tracker's assumptions do not explain (see the module doc)."""

    code: str
    message: str

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


@dataclass(frozen=True, slots=True)
class TrackedBound:
    """What the planner needs of a tracked participant now: it is at `p_min` or beyond, at a
    speed of at least `v_min`, and at most at `p_max` [m, m/s]; last seen at `t_seen` [s]."""

    id: str
    p_min: float
    v_min: float
    p_max: float
    t_seen: float

    def to_dict(self) -> dict[str, float | str]:
        return {
            "id": self.id,
            "p_min": self.p_min,
            "v_min": self.v_min,
            "p_max": self.p_max,
            "t_seen": self.t_seen,
        }


@dataclass(frozen=True, slots=True)
class Belief:
    """Where the participants the ego does not see may be: the untracked set's lower end
    `lower` [m] (inf: nothing), the tracked participants, what did not fit the assumptions, and
    each crossing's hidden set and seen vehicles (`planner.crossing`)."""

    lower: float
    tracked: tuple[TrackedBound, ...] = ()
    warnings: tuple[BeliefWarning, ...] = ()
    crossings: tuple[CrossingBelief, ...] = ()  # one per crossing of the session

    @property
    def nearest(self) -> float:
        """The lowest position any participant the ego does not see may occupy [m]."""
        return min([self.lower, *(b.p_min for b in self.tracked)])


def brake_lower(x: float, u: float, tau: float, a_min: float) -> tuple[float, float]:
    """Position and speed after `tau` of braking at `a_min` from `(x, u)`, at rest after a
    standstill: the lowest a participant can be (the same arithmetic as
    `planner.reach.other_lower`, so that both give the same number)."""
    s = min(tau, u / -a_min)
    return x + u * s + 0.5 * a_min * s * s, max(u + a_min * tau, 0.0)


def reach_upper(x: float, u: float, tau: float, a_max: float, v_cap: float) -> tuple[float, float]:
    """Position and speed after `tau` of accelerating at `a_max` from `(x, u)` up to `v_cap`
    (`u ≤ v_cap`): the highest a participant can be."""
    s = min(tau, max(v_cap - u, 0.0) / a_max)
    return x + u * s + 0.5 * a_max * s * s + v_cap * (tau - s), min(u + a_max * tau, v_cap)


@dataclass(frozen=True, slots=True)
class Tracked:
    """A participant seen at `(x_seen, v_seen)` at `t_seen` and hidden since; at `t_ref` it was
    at `x_ref` or beyond (its last observation, or a later view that did not show it).

    Its reachable set is taken with the limits `env` it is asked with — the tracker's, whose
    speed limit widens with every faster speed observed, also after this one vanished — and
    never below its own observed speed."""

    id: str
    t_seen: float
    x_seen: float
    v_seen: float
    t_ref: float
    x_ref: float

    @classmethod
    def seen(cls, vid: str, t: float, x: float, u: float) -> Tracked:
        return cls(vid, t, x, u, t, x)

    def v_cap(self, env: Limits) -> float:
        return max(env.v_max, self.v_seen)

    def v_lower(self, t: float, env: Limits) -> float:
        return max(self.v_seen + env.a_min * (t - self.t_seen), 0.0)

    def lower(self, t: float, env: Limits) -> float:
        return brake_lower(self.x_ref, self.v_lower(self.t_ref, env), t - self.t_ref, env.a_min)[0]

    def upper(self, t: float, env: Limits) -> float:
        tau = t - self.t_seen + 2.0 * TIME_SLACK
        return (
            reach_upper(self.x_seen, self.v_seen, tau, env.a_max, self.v_cap(env))[0]
            + POSITION_SLACK
        )

    def admits(self, t: float, x: float, u: float, env: Limits) -> bool:
        """Whether `(x, u)` at `t` lies in the reachable set (within the margins, and a stamp
        off by `TIME_SLACK` either way)."""
        tau = t - self.t_seen
        slack_p = POSITION_SLACK + self.v_cap(env) * 2.0 * TIME_SLACK
        lo = self.lower(t, env) - slack_p
        v_lo = max(self.v_seen + env.a_min * (tau + 2.0 * TIME_SLACK), 0.0) - SPEED_SLACK
        v_hi = (
            reach_upper(
                self.x_seen, self.v_seen, tau + 2.0 * TIME_SLACK, env.a_max, self.v_cap(env)
            )[1]
            + SPEED_SLACK
        )
        return lo <= x <= self.upper(t, env) + slack_p and v_lo <= u <= v_hi

    def bound(self, t: float, env: Limits) -> TrackedBound:
        return TrackedBound(
            self.id, self.lower(t, env), self.v_lower(t, env), self.upper(t, env), self.t_seen
        )


def _merge(intervals: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    # Too many pieces: close the smallest gaps (a superset, so still conservative).
    while len(out) > MAX_INTERVALS:
        k = min(range(len(out) - 1), key=lambda i: out[i + 1][0] - out[i][1])
        out[k : k + 2] = [(out[k][0], out[k + 1][1])]
    return out


def _subtract(
    intervals: Sequence[tuple[float, float]], lo: float, hi: float
) -> list[tuple[float, float]]:
    """Remove the visible region from closed intervals; its upper end `hi` stays (the hidden
    set stays closed there), its lower end only where a hidden interval continues below it."""
    out = []
    for a, b in intervals:
        if b <= lo or a >= hi:
            out.append((a, b))
            continue
        if a < lo:
            out.append((a, lo))
        if b > hi:
            out.append((hi, b))
    return out


def _inside(intervals: Sequence[tuple[float, float]], x: float, slack: float) -> bool:
    return any(a - slack <= x <= b + slack for a, b in intervals)


class HiddenTracker:
    """The belief about participants the ego does not see (see the module doc).

    `env` are the environment's limits; `intervals` the untracked set to start from; `entries`
    positions where participants may appear at any time.
    """

    def __init__(
        self,
        env: Limits,
        intervals: Iterable[tuple[float, float]] = (),
        entries: Iterable[float] = (),
        t: float | None = None,
    ) -> None:
        if not isinstance(env, Limits):
            raise ConfigError("env_limits", "must be a Limits")
        self.env = env  # what the planner assumes
        self.limits = env  # what the tracker reaches with: env, widened by faster speeds seen
        self.entries = tuple(float(e) for e in entries)
        self.t = t
        self._intervals = _merge((float(a), float(b)) for a, b in intervals)
        self._tracked: dict[str, Tracked] = {}
        self._last_seen: dict[str, tuple[float, float]] = {}

    @classmethod
    def beyond(cls, env: Limits, fov_end: float, t: float | None = None) -> HiddenTracker:
        """Nothing known beyond `fov_end`: anything may hide anywhere past it."""
        return cls(env, [(float(fov_end), INF)], t=t)

    @property
    def intervals(self) -> list[Interval]:
        return [Interval(a, b) for a, b in self._intervals]

    @property
    def tracked(self) -> list[Tracked]:
        return list(self._tracked.values())

    @property
    def v_max(self) -> float:
        """The speed limit the tracker assumes now: `env.v_max` or the fastest speed seen."""
        return self.limits.v_max

    @property
    def lower(self) -> float:
        """Lowest position of the untracked set (inf when nothing can hide there)."""
        return self._intervals[0][0] if self._intervals else INF

    def belief(self) -> Belief:
        """The belief at the last update's time."""
        t = self.t if self.t is not None else 0.0
        return Belief(self.lower, tuple(tr.bound(t, self.limits) for tr in self._tracked.values()))

    def update(
        self,
        t: float,
        visible: tuple[float, float],
        seen: Iterable[tuple[str, float, float]] = (),
        ahead_of: float | None = None,
    ) -> Belief:
        """Advance to time `t` and take one observation: the visible region `(lo, hi)` and the
        participants seen in it, as `(id, rear position, speed)`.

        With `ahead_of` (the ego's front), nothing is believed behind it: every participant is
        ahead of the ego, and in one lane none can get ahead again without passing through it.
        Returns the belief at `t`.
        """
        dt = 0.0 if self.t is None else t - self.t
        if dt < 0:
            raise ConfigError("t", f"must not go back in time ({t} < {self.t})")
        now = {vid: (float(x), float(u)) for vid, x, u in seen}
        warnings: list[BeliefWarning] = []
        for vid, (_, u) in now.items():
            if u > self.env.v_max:
                warnings.append(
                    BeliefWarning(
                        "speed_above_limit",
                        f"vehicle {vid}: its speed {u} m/s exceeds "
                        f"env_limits.v_max = {self.env.v_max} m/s; assumed possible for every "
                        "participant from now on",
                    )
                )
                if u > self.limits.v_max:
                    self.limits = replace(self.limits, v_max=u)
        env = self.limits
        grow = self.v_max * (dt + 2.0 * TIME_SLACK) + POSITION_SLACK if dt > 0 else 0.0
        pieces = [(a, b + grow) for a, b in self._intervals]
        if dt > 0:
            pieces += [(e, e + grow) for e in self.entries]
        t_prev = self.t if self.t is not None else t
        previous = {vid: Tracked.seen(vid, t_prev, x, u) for vid, (x, u) in self._last_seen.items()}
        for vid, (x, u) in now.items():
            before = self._tracked.pop(vid, None) or previous.get(vid)
            if before is not None:
                if not before.admits(t, x, u, env):
                    warnings.append(
                        BeliefWarning(
                            "implausible_motion",
                            f"vehicle {vid}: at {x} m, {u} m/s it is outside "
                            f"what env_limits allow since it was seen at t = {before.t_seen} s",
                        )
                    )
            elif not (
                _inside(pieces, x, POSITION_SLACK)
                or any(
                    tr.lower(t, env) - POSITION_SLACK <= x <= tr.upper(t, env)
                    for tr in self._tracked.values()
                )
            ):
                warnings.append(
                    BeliefWarning(
                        "unexpected_participant",
                        f"vehicle {vid}: it appeared at {x} m, where no participant could hide",
                    )
                )
        for vid, tr in previous.items():
            if vid not in now:
                self._tracked[vid] = tr
        lo, hi = visible
        cut_hi = hi - POSITION_SLACK

        def unseen(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
            """What of `intervals` this observation did not show (nor lies behind the ego)."""
            kept = _subtract(intervals, lo, cut_hi) if cut_hi > lo else intervals
            if ahead_of is not None:
                kept = [(max(a, ahead_of), b) for a, b in kept if b > ahead_of]
            return kept

        self._intervals = _merge(unseen(_merge(pieces)))
        floor = -INF if ahead_of is None else ahead_of
        joined = []
        for vid, tr in list(self._tracked.items()):
            low = max(tr.lower(t, env), floor)
            if lo <= low <= cut_hi:  # the view showed where it was lowest: it is beyond
                if tr.upper(t, env) <= cut_hi:
                    del self._tracked[vid]  # ... beyond every place it could be: gone
                    continue
                low = cut_hi
            if low > tr.lower(t, env):
                tr = self._tracked[vid] = replace(tr, t_ref=t, x_ref=low)
            if low >= self.lower:  # no lower than the untracked set: it joins that
                joined.append((low, tr.upper(t, env)))
                del self._tracked[vid]
        if joined:
            self._intervals = _merge(self._intervals + unseen(joined))
        self._last_seen = now
        self.t = t
        belief = self.belief()
        return Belief(belief.lower, belief.tracked, tuple(warnings))

    def to_dict(self) -> dict[str, Any]:
        return {
            "lower": self.lower,
            "intervals": [[a, b] for a, b in self._intervals],
            "tracked": [b.to_dict() for b in self.belief().tracked],
            "t": self.t,
        }
