"""Planner configuration: limits and the paper's parameters, validated on construction.

Every field has the paper's value as its default (Table I of the paper) but one: `min_gap`,
the standstill gap kept to every other participant, is 2 m (the paper's 0 stops millimetres
from a stopped car's bumper, which no simulator user expects). `PlannerConfig.paper()` is the
paper's exact configuration. Units are SI: m, s, m/s, m/s², m/s³.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from planner.errors import ConfigError, checked_number

# Bounds that keep one plan's size reasonable (a plan at all three maxima takes seconds);
# the service applies the same ones.
MAX_SAMPLES = 512
MAX_BINS = 64
MAX_LEVELS = 8
MAX_HORIZON = 30.0
# The least a limit may be: below these no vehicle is meant, and braking distances (v²/2|a|)
# and times would overflow a float.
LEAST_SPEED = 0.01  # [m/s], v_max
LEAST_ACCEL = 0.01  # [m/s²], |a_min| and a_max
LEAST_JERK = 0.01  # [m/s³], |j_min| and j_max
PAPER_MIN_GAP = 0.0  # [m] the paper's standstill gap (the default is 2 m)


def _finite(name: str, value: Any) -> float:
    return checked_number(name, value, -math.inf, math.inf)


def _integer(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, f"must be an integer, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise ConfigError(name, f"must be in [{lo}, {hi}], got {value}")
    return value


@dataclass(frozen=True, slots=True)
class Limits:
    """Velocity and acceleration bounds of one kind of participant.

    The lower velocity bound is always 0: participants never reverse.
    """

    v_max: float = 15.0
    a_min: float = -5.0
    a_max: float = 3.0

    def __post_init__(self) -> None:
        for name in ("v_max", "a_min", "a_max"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if not LEAST_SPEED <= self.v_max <= 100.0:
            raise ConfigError("v_max", f"must be in [{LEAST_SPEED}, 100] m/s, got {self.v_max}")
        if not -30.0 <= self.a_min <= -LEAST_ACCEL:
            raise ConfigError("a_min", f"must be in [-30, -{LEAST_ACCEL}] m/s², got {self.a_min}")
        if not LEAST_ACCEL <= self.a_max <= 30.0:
            raise ConfigError("a_max", f"must be in [{LEAST_ACCEL}, 30] m/s², got {self.a_max}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], prefix: str, base: Limits) -> Limits:
        return _from_dict(cls, data, prefix, base)


ENV_DEFAULT = Limits(v_max=20.0, a_min=-8.0, a_max=3.0)


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """All tunables of the tree planner and of the smoothing QP.

    `dt_out` is the step of the served trajectory; an acceleration jump (the brake action)
    costs `Δa² / dt_out`, the jerk integral of that jump when jerk is measured on the served
    samples.

    The smoothing QP weighs jerk `qp_w_jerk` times more than the tree does: with the tree's own
    weight (1) it spends the branch's jerk on speed as often as it removes it; at 5 it removes
    the jerk (median over the paper's states: ~55 % less ∫j², see `hopeplan bench`).

    The QP's grid `qp_dt` is one planning cycle (0.2 s) by default: at 0.1 s the served plans
    are a little smoother (median ∫j² reduction ~58 % rather than ~53 %) and a few more are
    served (the branch's projection onto a finer grid is closer to it), but the slowest solves
    (braking to a stop) take about 30 % longer; `hopeplan bench` measures all three.
    """

    v_des: float = 15.0
    lambda_v: float = 1.0
    t_p: float = 0.2
    horizon: float = 5.0
    levels: int = 5
    bins: int = 32
    samples: int = 128
    min_gap: float = 2.0  # [m] standstill gap; the paper's is 0 (`paper()`)
    ego_limits: Limits = field(default_factory=Limits)
    env_limits: Limits = ENV_DEFAULT
    dt_out: float = 0.02
    # Smoothing QP (planner.smoothing).
    j_min: float = -10.0
    j_max: float = 10.0
    qp_dt: float = 0.2
    qp_w_ref: float = 0.1
    qp_w_jerk: float = 5.0
    qp_time_limit: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float":
                object.__setattr__(self, f.name, _finite(f.name, value))
        _integer("levels", self.levels, 1, MAX_LEVELS)
        _integer("bins", self.bins, 1, MAX_BINS)
        _integer("samples", self.samples, 2, MAX_SAMPLES)
        if not isinstance(self.ego_limits, Limits):
            raise ConfigError("ego_limits", "must be a Limits")
        if not isinstance(self.env_limits, Limits):
            raise ConfigError("env_limits", "must be a Limits")
        if not 0.0 <= self.v_des <= self.ego_limits.v_max:
            raise ConfigError("v_des", f"must be in [0, ego_limits.v_max], got {self.v_des}")
        if not 0.0 <= self.lambda_v <= 1e6:
            raise ConfigError("lambda_v", f"must be in [0, 1e6], got {self.lambda_v}")
        if not 0.01 <= self.t_p <= 2.0:
            raise ConfigError("t_p", f"must be in [0.01, 2] s, got {self.t_p}")
        if not self.t_p < self.horizon <= MAX_HORIZON:
            raise ConfigError("horizon", f"must be in (t_p, {MAX_HORIZON}] s, got {self.horizon}")
        if not 0.0 <= self.min_gap <= 100.0:
            raise ConfigError("min_gap", f"must be in [0, 100] m, got {self.min_gap}")
        if not 0.001 <= self.dt_out <= self.t_p:
            raise ConfigError("dt_out", f"must be in [0.001, t_p] s, got {self.dt_out}")
        if not _divides(self.dt_out, self.t_p):
            raise ConfigError("dt_out", f"must divide t_p = {self.t_p} s, got {self.dt_out}")
        if self.horizon / self.dt_out > 20000:
            raise ConfigError("dt_out", "gives more than 20000 trajectory samples")
        if not -1000.0 <= self.j_min <= -LEAST_JERK:
            raise ConfigError("j_min", f"must be in [-1000, -{LEAST_JERK}] m/s³, got {self.j_min}")
        if not LEAST_JERK <= self.j_max <= 1000.0:
            raise ConfigError("j_max", f"must be in [{LEAST_JERK}, 1000] m/s³, got {self.j_max}")
        if not 0.01 <= self.qp_dt <= self.t_p or not _divides(self.qp_dt, self.t_p):
            raise ConfigError("qp_dt", f"must divide t_p and be ≥ 0.01 s, got {self.qp_dt}")
        if self.horizon / self.qp_dt > 500:
            raise ConfigError("qp_dt", "gives more than 500 QP knots")
        if not 0.0 <= self.qp_w_ref <= 1e6:
            raise ConfigError("qp_w_ref", f"must be in [0, 1e6], got {self.qp_w_ref}")
        if not 0.01 <= self.qp_w_jerk <= 1e6:
            raise ConfigError("qp_w_jerk", f"must be in [0.01, 1e6], got {self.qp_w_jerk}")
        if not 0.0 < self.qp_time_limit <= 10.0:
            raise ConfigError("qp_time_limit", f"must be in (0, 10] s, got {self.qp_time_limit}")

    @classmethod
    def paper(cls, **changes: Any) -> PlannerConfig:
        """The paper's exact configuration (`min_gap` 0), with `changes`."""
        return cls(**{"min_gap": PAPER_MIN_GAP, **changes})

    # Derived values -----------------------------------------------------------------------

    @property
    def level_durations(self) -> tuple[float, ...]:
        """First level one planning cycle, the others share the rest of the horizon evenly."""
        if self.levels == 1:
            return (self.horizon,)
        rest = (self.horizon - self.t_p) / (self.levels - 1)
        return (self.t_p,) + (rest,) * (self.levels - 1)

    @property
    def level_starts(self) -> tuple[float, ...]:
        starts = [0.0]
        for d in self.level_durations[:-1]:
            starts.append(starts[-1] + d)
        return tuple(starts)

    # Conversion ---------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any] | None, base: PlannerConfig | None = None
    ) -> PlannerConfig:
        """Build from a (possibly partial) JSON-like dict; unknown fields are an error."""
        return _from_dict(cls, data or {}, "", base or cls())

    def replace(self, **changes: Any) -> PlannerConfig:
        return replace(self, **changes)


def _divides(step: float, total: float) -> bool:
    n = round(total / step)
    return n >= 1 and abs(n * step - total) < 1e-9


def _from_dict(cls: type, data: Any, prefix: str, base: Any) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip(".") or "config", "must be an object")
    names = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(prefix + unknown[0], "is not a known field")
    changes: dict[str, Any] = {}
    for key, value in data.items():
        current = getattr(base, key)
        if isinstance(current, Limits):
            value = Limits.from_dict(value, f"{prefix}{key}.", current)
        changes[key] = value
    try:
        return replace(base, **changes)
    except ConfigError as exc:
        if prefix and not exc.field.startswith(prefix):
            raise ConfigError(prefix + exc.field, exc.reason) from None
        raise
