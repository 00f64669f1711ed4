"""Sequential tracking of where hidden participants may be.

The hidden set is a union of closed intervals of the lane. Between observations it grows only
forwards (participants never reverse, and move at most `v_max` of the environment); at each
observation the visible region is cut out of it (perception is perfect there). Seen
participants that leave the view stay covered: their last positions are propagated into the set
too. Entry points, where a participant may appear at any time, feed the set while occluded.

For the fallback check only the lowest point matters: the worst hidden participant stands still
there (`lower`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from planner.errors import ConfigError

INF = math.inf
MAX_INTERVALS = 64


@dataclass(frozen=True, slots=True)
class Interval:
    lo: float
    hi: float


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


class HiddenTracker:
    """Interval-set tracker of possible hidden-participant positions (forward-only motion).

    `v_max` is the environment's speed limit [m/s]; `entries` are positions where participants
    may appear at any time.
    """

    def __init__(
        self,
        v_max: float,
        intervals: Iterable[tuple[float, float]] = (),
        entries: Iterable[float] = (),
        t: float | None = None,
    ) -> None:
        if not (math.isfinite(v_max) and v_max > 0):
            raise ConfigError("env_limits.v_max", "must be a positive finite speed")
        self.v_max = float(v_max)
        self.entries = tuple(float(e) for e in entries)
        self.t = t
        self._intervals = _merge((float(a), float(b)) for a, b in intervals)
        self._seen: tuple[float, ...] = ()

    @classmethod
    def beyond(cls, v_max: float, fov_end: float, t: float | None = None) -> HiddenTracker:
        """Nothing known beyond `fov_end`: anything may hide anywhere past it."""
        return cls(v_max, [(float(fov_end), INF)], t=t)

    @property
    def intervals(self) -> list[Interval]:
        return [Interval(a, b) for a, b in self._intervals]

    @property
    def lower(self) -> float:
        """Lowest position a hidden participant may occupy (inf when none can hide)."""
        return self._intervals[0][0] if self._intervals else INF

    def update(
        self,
        t: float,
        visible: tuple[float, float],
        seen_positions: Iterable[float] = (),
        ahead_of: float | None = None,
    ) -> float:
        """Advance to time `t`, then cut out the visible region `(lo, hi)`.

        `seen_positions` are the participants seen at `t`; should they disappear later, their
        reachable positions join the hidden set. With `ahead_of` (the ego's front), the set
        is cut below it: every participant is ahead of the ego, and in one lane none can get
        ahead again without passing through it. Returns the new lower bound.
        """
        dt = 0.0 if self.t is None else t - self.t
        if dt < 0:
            raise ConfigError("t", f"must not go back in time ({t} < {self.t})")
        grow = self.v_max * dt
        pieces = [(a, b + grow) for a, b in self._intervals]
        pieces += [(x, x + grow) for x in self._seen]
        if dt > 0:
            pieces += [(e, e + grow) for e in self.entries]
        lo, hi = visible
        kept = _subtract(_merge(pieces), lo, hi)
        if ahead_of is not None:
            kept = [(max(a, ahead_of), b) for a, b in kept if b > ahead_of]
        self._intervals = _merge(kept)
        self._seen = tuple(float(x) for x in seen_positions)
        self.t = t
        return self.lower

    def to_dict(self) -> dict[str, object]:
        return {
            "lower": self.lower,
            "intervals": [[a, b] for a, b in self._intervals],
            "t": self.t,
        }
