"""Visibility models: where the field of view ends, as a function of the ego position.

`fov_end(p)` is the absolute position beyond which nothing is seen; it accepts scalars and
numpy arrays alike. Without a model (`observed`, the default) the view's end comes with each
observation and the planner holds the range it sees now. The visible region of the lane is
`[p, fov_end(p)]`. A model is `monotone` when `fov_end` never decreases as `p` grows: then
the farthest view along a stretch the ego drives forward is the view from its end. It is
`range_nonincreasing` when the range ahead, `fov_end(p) - p`, never grows as `p` grows (the
view never reaches farther ahead of the ego as it drives on): then of a stretch, the view from
its end leaves the least room ahead. The tree uses both to skip work; a model that does not
say is taken to have neither.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from planner.errors import ConfigError
from planner.errors import checked_number as _num

R_MAX = 1e4  # [m] the longest range a model may have
P_MODEL = 1e6  # [m] |positions| a model is given in (p_crest, table points)


class Visibility(Protocol):
    """What the planner asks of a model (`monotone`, `range_nonincreasing`: see above; a model
    that cannot promise either says False)."""

    @property
    def kind(self) -> str: ...

    @property
    def monotone(self) -> bool: ...

    @property
    def range_nonincreasing(self) -> bool: ...

    def fov_end(self, p: Any) -> Any: ...

    def to_dict(self) -> dict[str, Any]: ...


@dataclass(frozen=True, slots=True)
class CrestVisibility:
    """The paper's crest: range `r_max` shrinking to `r_crest` as the ego nears `p_crest`.

    fov_end(p) = min(p + r_max, p_crest)  if p < p_crest - r_crest,  else p + r_crest.
    """

    r_max: float = 50.0
    r_crest: float = 15.0
    p_crest: float = 50.0
    kind: str = "crest"

    def __post_init__(self) -> None:
        object.__setattr__(self, "r_max", _num("visibility.r_max", self.r_max, 0.0, R_MAX))
        object.__setattr__(self, "r_crest", _num("visibility.r_crest", self.r_crest, 0.0, R_MAX))
        p_crest = _num("visibility.p_crest", self.p_crest, -P_MODEL, P_MODEL)
        object.__setattr__(self, "p_crest", p_crest)
        if self.r_crest > self.r_max:
            raise ConfigError("visibility.r_crest", "must not exceed r_max")

    def fov_end(self, p: Any) -> Any:
        before = np.minimum(p + self.r_max, self.p_crest)
        return np.where(p < self.p_crest - self.r_crest, before, p + self.r_crest)

    @property
    def monotone(self) -> bool:
        return True  # both branches grow with p and meet at p_crest (r_crest ≤ r_max)

    @property
    def range_nonincreasing(self) -> bool:
        return True  # the range is min(r_max, p_crest - p), then r_crest: it only shrinks

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "crest",
            "r_max": self.r_max,
            "r_crest": self.r_crest,
            "p_crest": self.p_crest,
        }


@dataclass(frozen=True, slots=True)
class RangeVisibility:
    """A constant sensor range `r`."""

    r: float = 50.0
    kind: str = "range"

    def __post_init__(self) -> None:
        object.__setattr__(self, "r", _num("visibility.r", self.r, 0.0, R_MAX))

    def fov_end(self, p: Any) -> Any:
        return p + self.r

    @property
    def monotone(self) -> bool:
        return True

    @property
    def range_nonincreasing(self) -> bool:
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "range", "r": self.r}


@dataclass(frozen=True)
class TableVisibility:
    """Piecewise linear `fov_end(p_ego)` through `points`, held constant beyond its ends."""

    points: tuple[tuple[float, float], ...]
    kind: str = "table"
    _xp: np.ndarray = field(init=False, repr=False, compare=False)
    _fp: np.ndarray = field(init=False, repr=False, compare=False)
    monotone: bool = field(init=False, repr=False, compare=False)
    range_nonincreasing: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = self.points
        if not isinstance(pts, list | tuple) or not 1 <= len(pts) <= 10000:
            raise ConfigError("visibility.points", "must be a list of 1 to 10000 [p_ego, fov_end]")
        clean: list[tuple[float, float]] = []
        for i, pt in enumerate(pts):
            if not isinstance(pt, list | tuple) or len(pt) != 2:
                raise ConfigError(f"visibility.points.{i}", "must be a pair [p_ego, fov_end]")
            p = _num(f"visibility.points.{i}.0", pt[0], -P_MODEL, P_MODEL)
            f = _num(f"visibility.points.{i}.1", pt[1], -P_MODEL, P_MODEL)
            if f < p:
                raise ConfigError(f"visibility.points.{i}", "fov_end must not lie behind p_ego")
            if clean and p <= clean[-1][0]:
                raise ConfigError(f"visibility.points.{i}.0", "p_ego must increase strictly")
            clean.append((p, f))
        xp = np.array([q[0] for q in clean])
        fp = np.array([q[1] for q in clean])
        dp, df = np.diff(xp), np.diff(fp)
        # (a frozen dataclass sets its derived fields once, here)
        object.__setattr__(self, "points", tuple(clean))
        object.__setattr__(self, "_xp", xp)
        object.__setattr__(self, "_fp", fp)
        object.__setattr__(self, "monotone", bool(np.all(df >= 0.0)))
        # Beyond the ends fov_end is held, so the range shrinks there; between points it never
        # grows where fov_end rises no faster than p (slopes at most 1).
        object.__setattr__(self, "range_nonincreasing", bool(np.all(df <= dp)))

    def fov_end(self, p: Any) -> Any:
        out = np.interp(p, self._xp, self._fp)
        return out if np.ndim(p) else float(out)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "table", "points": [list(q) for q in self.points]}


@dataclass(frozen=True, slots=True)
class ObservedVisibility:
    """No model of the road: every observation brings the view's end (`fov_end`), and the
    planner predicts the views it will have from the range it sees now, `r = fov_end - p_ego`,
    held as the ego drives on (`at`: a `RangeVisibility(r)` for one plan).

    This is safe whatever the road does next. Safety rests only on what is known now: the
    first-level check (braking after the first segment stays clear of everything that can be
    where the ego cannot see) and the tracker use the observed view, never a prediction. The
    prediction only enters prepare, the hoped-for world of the later levels; and because the
    braking branch passes prepare with any prediction once it passed first-level safety, a view
    that shrinks later than predicted costs harder braking, never the next cycle's plan. It is
    not needlessly slow: on an open road with a 40 m sensor it cruises at `v_des` (15 m/s needs
    `0.2 v + v²/10 ≈ 25.5 m`). Where the road is known (a crest, a corner ahead), a model
    plans for it earlier and more gently.
    """

    kind: str = "observed"

    def fov_end(self, p: Any) -> Any:
        raise ConfigError(
            "fov_end",
            "is required with visibility kind 'observed' (there is no model to compute it from)",
        )

    def at(self, fov_end: float, p_ego: float) -> RangeVisibility:
        """The model one plan uses: the range seen now, held — at most `R_MAX` (a prediction
        of less than is seen is on the safe side, and 10 km lie far beyond any horizon)."""
        return RangeVisibility(min(max(float(fov_end) - float(p_ego), 0.0), R_MAX))

    @property
    def monotone(self) -> bool:
        return True

    @property
    def range_nonincreasing(self) -> bool:
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "observed"}


def visibility_from_dict(data: Any) -> Visibility:
    """Build a visibility model from its JSON form (see docs/CONTRACTS.md)."""
    if not isinstance(data, dict):
        raise ConfigError("visibility", "must be an object with a 'kind'")
    kinds: dict[str, Any] = {
        "crest": CrestVisibility,
        "range": RangeVisibility,
        "table": TableVisibility,
        "observed": ObservedVisibility,
    }
    kind = data.get("kind")
    if kind not in kinds:
        raise ConfigError("visibility.kind", f"must be one of {sorted(kinds)}, got {kind!r}")
    cls = kinds[kind]
    allowed = {
        "crest": {"r_max", "r_crest", "p_crest"},
        "range": {"r"},
        "table": {"points"},
        "observed": set(),
    }[kind]
    unknown = sorted(set(data) - allowed - {"kind"})
    if unknown:
        raise ConfigError(f"visibility.{unknown[0]}", "is not a known field")
    if kind == "table" and "points" not in data:
        raise ConfigError("visibility.points", "is required")
    return cls(**{k: v for k, v in data.items() if k != "kind"})


PAPER_CREST = CrestVisibility()  # the paper's crest
DEFAULT_VISIBILITY = ObservedVisibility()  # without a model: only what is seen
