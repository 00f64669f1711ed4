"""Wire schemas (pydantic v2): unknown fields are an error, numbers must be finite, types strict.

Request models check shapes and types and bound the size of the work a request may ask for;
physical ranges are checked once more when the request becomes planner objects
(`service.convert`), so both layers name the offending field.

The configuration model takes its defaults from `planner.PlannerConfig`; a test holds its
fields to the planner's, so that one added there cannot be missing here.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    WithJsonSchema,
)

from planner import PlannerConfig
from planner.config import (
    LEAST_ACCEL,
    LEAST_JERK,
    LEAST_SPEED,
    MAX_BINS,
    MAX_HORIZON,
    MAX_LEVELS,
    MAX_SAMPLES,
)
from planner.crossing import D_MAX, MAX_CROSSINGS, VEHICLE_LENGTH
from planner.visibility import P_MODEL, R_MAX

STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

# Bounds on the work one plan may ask for: the planner's own, plus the total below.
MAX_TREE_WORK = 131_072  # levels × bins × samples (the default is 20 480)
MAX_TRAJECTORY_SAMPLES = 5_000  # horizon / dt_out (the default is 250)
MAX_VEHICLES = 64
MAX_TABLE_POINTS = 1_000
SESSION_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"


class Strict(BaseModel):
    model_config = STRICT


_D = PlannerConfig()  # the defaults, from the planner itself


def _whole(value: Any) -> Any:
    """JSON has one number type: `128.0` is the integer 128 (JSON Schema agrees), so counts
    accept it; `128.5`, strings and booleans stay refused."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
        return int(value)
    return value


Count = Annotated[int, BeforeValidator(_whole)]


class EgoLimitsIn(Strict):
    """The ego's bounds: velocity [m/s], acceleration [m/s²]; omitted fields keep these
    defaults."""

    v_max: float = Field(_D.ego_limits.v_max, ge=LEAST_SPEED, le=100.0, description="[m/s]")
    a_min: float = Field(_D.ego_limits.a_min, ge=-30.0, le=-LEAST_ACCEL, description="[m/s²]")
    a_max: float = Field(_D.ego_limits.a_max, ge=LEAST_ACCEL, le=30.0, description="[m/s²]")


class EnvLimitsIn(Strict):
    """What the planner assumes of the others: velocity [m/s], acceleration [m/s²]; omitted
    fields keep these defaults."""

    v_max: float = Field(_D.env_limits.v_max, ge=LEAST_SPEED, le=100.0, description="[m/s]")
    a_min: float = Field(_D.env_limits.a_min, ge=-30.0, le=-LEAST_ACCEL, description="[m/s²]")
    a_max: float = Field(_D.env_limits.a_max, ge=LEAST_ACCEL, le=30.0, description="[m/s²]")


class ConfigIn(Strict):
    """Planner configuration; every field optional, the defaults are the planner's (`GET
    /v1/defaults`). Bounds that tie fields together (v_des ≤ ego_limits.v_max, t_p < horizon,
    dt_out and qp_dt dividing t_p) are checked once the fields themselves are valid."""

    v_des: float = Field(_D.v_des, ge=0.0, le=100.0, description="desired speed [m/s]")
    lambda_v: float = Field(_D.lambda_v, ge=0.0, le=1e6, description="speed-error weight")
    t_p: float = Field(_D.t_p, ge=0.01, le=2.0, description="planning cycle [s]")
    horizon: float = Field(_D.horizon, gt=0.01, le=MAX_HORIZON, description="[s]")
    levels: Count = Field(_D.levels, ge=1, le=MAX_LEVELS)
    bins: Count = Field(_D.bins, ge=1, le=MAX_BINS)
    samples: Count = Field(_D.samples, ge=2, le=MAX_SAMPLES)
    min_gap: float = Field(_D.min_gap, ge=0.0, le=100.0, description="standstill gap [m]")
    ego_limits: EgoLimitsIn = Field(default_factory=EgoLimitsIn)
    env_limits: EnvLimitsIn = Field(default_factory=EnvLimitsIn)
    dt_out: float = Field(_D.dt_out, ge=0.001, le=2.0, description="output step [s]")
    j_min: float = Field(_D.j_min, ge=-1000.0, le=-LEAST_JERK, description="[m/s³]")
    j_max: float = Field(_D.j_max, ge=LEAST_JERK, le=1000.0, description="[m/s³]")
    qp_dt: float = Field(_D.qp_dt, ge=0.01, le=2.0, description="QP grid [s]")
    qp_w_ref: float = Field(_D.qp_w_ref, ge=0.0, le=1e6)
    qp_w_jerk: float = Field(_D.qp_w_jerk, ge=0.01, le=1e6)
    qp_time_limit: float = Field(_D.qp_time_limit, gt=0.0, le=10.0, description="[s]")


class CrestIn(Strict):
    """The paper's crest: range `r_max` shrinking to `r_crest` near `p_crest` [m]."""

    kind: Literal["crest"]
    r_max: float = Field(50.0, ge=0.0, le=R_MAX, description="[m]")
    r_crest: float = Field(15.0, ge=0.0, le=R_MAX, description="[m], at most r_max")
    p_crest: float = Field(50.0, ge=-P_MODEL, le=P_MODEL, description="[m]")


class RangeIn(Strict):
    """A constant sensor range `r` [m]."""

    kind: Literal["range"]
    r: float = Field(50.0, ge=0.0, le=R_MAX, description="[m]")


ModelPosition = Annotated[float, Field(ge=-P_MODEL, le=P_MODEL)]
Point = Annotated[list[ModelPosition], Field(min_length=2, max_length=2)]


class TableIn(Strict):
    """Piecewise linear `fov_end(p_ego)` through `[p_ego, fov_end]` points [m], held constant
    beyond its ends: p_ego increases strictly from point to point, and no fov_end lies behind
    its p_ego."""

    kind: Literal["table"]
    points: Annotated[list[Point], Field(min_length=1, max_length=MAX_TABLE_POINTS)]


class ObservedIn(Strict):
    """No model: every observation brings its `fov_end`, and the planner holds the range it
    sees now (the default: no road shape is assumed)."""

    kind: Literal["observed"]


def _visibility_kind(value: Any) -> str | None:
    if isinstance(value, dict):
        kind = value.get("kind")
        return kind if isinstance(kind, str) else None
    return getattr(value, "kind", None)


VisibilityIn = Annotated[
    Annotated[CrestIn, Tag("crest")]
    | Annotated[RangeIn, Tag("range")]
    | Annotated[TableIn, Tag("table")]
    | Annotated[ObservedIn, Tag("observed")],
    Discriminator(
        _visibility_kind,
        custom_error_type="visibility_kind",
        custom_error_message="must be one of 'crest', 'range', 'table', 'observed'",
    ),
]


def _observed() -> ObservedIn:
    return ObservedIn(kind="observed")


PlannerName = Literal["hope_only", "safety_filter", "contingency"]


# Ranges the planner accepts (`planner.state`), here too, so that one refusal names them all.
POSITION = 1e7  # [m], |p| and |t| [s]
SPEED_MAX = 100.0  # [m/s]
ACCEL_MAX = 30.0  # [m/s²], |a|
LENGTH_MAX = 100.0  # [m]

Position = Annotated[float, Field(ge=-POSITION, le=POSITION)]
Speed = Annotated[float, Field(ge=0.0, le=SPEED_MAX)]


def _lane_id(value: Any) -> str:
    """A lane id as text: a string of 1 to 128 characters, or an integer (`2` and `"2"` are one
    lane); one error, naming the field, for anything else."""
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise ValueError("must be a lane id (a string or an integer)")
    text = str(value)
    if not 1 <= len(text) <= 128:
        raise ValueError("must be a lane id of 1 to 128 characters")
    return text


LaneId = Annotated[
    str,
    BeforeValidator(_lane_id),
    WithJsonSchema(
        {"anyOf": [{"type": "string", "minLength": 1, "maxLength": 128}, {"type": "integer"}]}
    ),
]
Length = Annotated[float, Field(ge=0.0, le=LENGTH_MAX)]


class EgoIn(Strict):
    p: Position = Field(description="front position [m]")
    v: Speed = Field(description="velocity [m/s]")
    a: Annotated[float, Field(ge=-ACCEL_MAX, le=ACCEL_MAX)] = Field(
        0.0, description="acceleration [m/s²]"
    )
    lane: LaneId | None = Field(None, description="its lane (vehicles in others are ignored)")
    length: Length | None = Field(
        None, description="[m]; with it, a vehicle beside the ego is a contact"
    )


class VehicleIn(Strict):
    id: Annotated[str, Field(min_length=1, max_length=128)]
    p: Position = Field(description="rear position [m]")
    v: Speed = Field(description="velocity [m/s]")
    lane: LaneId | None = Field(
        None, description="its lane; in another than the ego's, the vehicle is ignored"
    )
    length: Length | None = Field(None, description="[m]; unknown: its rear only")


CrossingDistance = Annotated[float, Field(ge=-D_MAX, le=D_MAX)]
# `[p_ego, seen]`: a pair with a range of each its own. The document says so (`prefixItems`);
# validation takes a list (scenario files are validated from Python lists too) and leaves
# `seen`'s range to the planner's check (`service.convert`), which names `points.{k}.1`.
SeenPoint = Annotated[
    list[Annotated[float, Field(ge=-P_MODEL, le=P_MODEL)]],
    Field(min_length=2, max_length=2),
    WithJsonSchema(
        {
            "type": "array",
            "prefixItems": [
                {"type": "number", "minimum": -P_MODEL, "maximum": P_MODEL},
                {"type": "number", "minimum": 0.0, "maximum": D_MAX},
            ],
            "items": False,
            "minItems": 2,
            "maxItems": 2,
        }
    ),
]


class CrossingViewIn(Strict):
    """How far up the crossing road the ego sees [m from the zone's near edge], piecewise
    linear in the ego's front position through `[p_ego, seen]` points (p_ego increasing
    strictly, `seen` in [0, 10000]), held beyond its ends."""

    kind: Literal["table"]
    points: Annotated[list[SeenPoint], Field(min_length=1, max_length=MAX_TABLE_POINTS)]


class CrossingIn(Strict):
    """A crossing of the ego's path whose traffic has priority (docs/PLANNER.md §8): its
    conflict zone on the ego's path, its extent along the crossing road, the crossing
    traffic's speed limit and the ego's view up the crossing road."""

    id: Annotated[str, Field(min_length=1, max_length=128)]
    zone: Annotated[list[ModelPosition], Field(min_length=2, max_length=2)] = Field(
        description="[z_in, z_out] on the ego's path [m], z_out > z_in"
    )
    width: Annotated[float, Field(ge=0.0, le=1000.0)] = Field(
        description="the zone's extent along the crossing road [m]"
    )
    v_max: Annotated[float, Field(ge=0.01, le=SPEED_MAX)] = Field(
        description="the crossing traffic's speed limit [m/s]"
    )
    visibility: CrossingViewIn


class CrossingVehicleIn(Strict):
    id: Annotated[str, Field(min_length=1, max_length=128)]
    d: CrossingDistance = Field(description="its front's distance to the zone's near edge [m]")
    v: Speed = Field(description="its speed toward the zone [m/s]")
    length: Length = Field(VEHICLE_LENGTH, description="[m]")


class CrossingObsIn(Strict):
    """What an observation shows of one crossing of the session."""

    id: Annotated[str, Field(min_length=1, max_length=128)]
    seen: Annotated[float, Field(ge=0.0, le=D_MAX)] | None = Field(
        None,
        description="how far up the crossing road the view reaches now [m]; else the "
        "crossing's visibility table",
    )
    vehicles: Annotated[list[CrossingVehicleIn], Field(max_length=MAX_VEHICLES)] = []


class ObservationIn(Strict):
    """OBS: what the ego knows at time `t` [s]. Vehicles behind the ego or in another lane
    are accepted and ignored (the PLAN lists them)."""

    t: Position
    ego: EgoIn
    vehicles: Annotated[list[VehicleIn], Field(max_length=MAX_VEHICLES)] = []
    fov_end: Position | None = Field(
        None, description="end of the view [m]; required without a visibility model, else from it"
    )
    crossings: Annotated[list[CrossingObsIn], Field(max_length=MAX_CROSSINGS)] = Field(
        [], description="what is seen of each crossing of the session (by its id)"
    )


MAX_DEADLINE_MS = 600_000.0

DeadlineMs = Annotated[float, Field(gt=0.0, le=MAX_DEADLINE_MS)] | None
DEADLINE_DOC = (
    "[ms] a plan later than this is replaced by braking; null: no deadline (for a "
    "lock-step co-simulation whose clock waits for the plan); absent: the "
    "service's --deadline-ms"
)


class PlanRequest(Strict):
    """A stateless plan request."""

    planner: PlannerName = "contingency"
    config: ConfigIn = Field(default_factory=ConfigIn)
    visibility: VisibilityIn = Field(default_factory=_observed)
    observation: ObservationIn
    hidden_lower: Position | None = Field(
        None,
        description="lowest position a hidden participant may occupy [m], not behind the "
        "ego front; null: the hidden set starts at fov_end",
    )
    crossings: Annotated[list[CrossingIn], Field(max_length=MAX_CROSSINGS)] = Field(
        [], description="crossings of the ego's path with priority traffic (ids unique)"
    )
    smoothing: bool = True
    deadline_ms: DeadlineMs = Field(None, description=DEADLINE_DOC)


class SessionCreate(Strict):
    """Opens a planning session that keeps the hidden-participant tracker between calls."""

    planner: PlannerName = "contingency"
    config: ConfigIn = Field(default_factory=ConfigIn)
    visibility: VisibilityIn = Field(default_factory=_observed)
    crossings: Annotated[list[CrossingIn], Field(max_length=MAX_CROSSINGS)] = Field(
        [], description="crossings of the ego's path with priority traffic (ids unique)"
    )
    smoothing: bool = True
    deadline_ms: DeadlineMs = Field(
        None, description=DEADLINE_DOC + " — for every plan of the session"
    )
    entries: Annotated[list[Position], Field(max_length=MAX_VEHICLES)] = Field(
        [],
        description="positions [m] where a participant may enter the lane at any time "
        "(a junction): the tracker lets it appear there while occluded",
    )


# Responses (documentation; the service writes these documents itself) -------------------


class Health(BaseModel):
    status: Literal["ok"]
    version: str


class TrajectoryOut(BaseModel):
    dt: float
    t: list[float]
    p: list[float]
    v: list[float]
    a: list[float]
    j: list[float]


class TrackedOut(BaseModel):
    """A participant seen before and hidden now: where it may be (`planner.tracker`)."""

    id: str
    p_min: float = Field(description="it is here or beyond [m]")
    v_min: float = Field(description="at this speed or faster [m/s]")
    p_max: float = Field(description="and not beyond here [m]")
    t_seen: float = Field(description="when it was last seen [s]")


class CrossingVehicleOut(BaseModel):
    id: str
    d: float
    v: float
    length: float


class CrossingTrackedOut(BaseModel):
    id: str
    d_min: float = Field(
        description="its front is this far from the zone's near edge or farther [m]"
    )
    v_max: float = Field(description="at this speed or slower [m/s]")
    d_max: float = Field(description="and no farther than where it was last seen [m]")
    t_seen: float = Field(description="when it was last seen [s]")


class CrossingHiddenOut(BaseModel):
    id: str
    hidden: float = Field(
        description="hidden crossing traffic's fronts are this far from the "
        "zone's near edge or farther [m]"
    )
    v_max: float = Field(description="the speed limit assumed of it [m/s]")
    vehicles: list[CrossingVehicleOut] = Field(description="seen, not past the zone")
    tracked: list[CrossingTrackedOut] = Field(
        [], description="seen before and hidden now (a view that shrank): where each may be"
    )


class HiddenOut(BaseModel):
    lower: float | None = Field(
        description="lowest position any participant the ego does not "
        "see may occupy [m]; null when nothing can hide"
    )
    tracked: list[TrackedOut] = Field(description="participants seen before and hidden now")
    crossings: list[CrossingHiddenOut] = Field(
        [], description="per crossing: where hidden traffic may be, and the seen vehicles"
    )


class WarningOut(BaseModel):
    code: Literal[
        "speed_above_limit",
        "implausible_motion",
        "unexpected_participant",
        "ego_outside_limits",
        "unsafe_state",
        "contact",
    ]
    message: str


class StatsOut(BaseModel):
    plan_ms: float
    levels: list[dict[str, int]]


class IgnoredOut(BaseModel):
    id: str
    reason: Literal["other lane", "behind"]


class PlanOut(BaseModel):
    """PLAN: the served trajectory from `t0` over the horizon."""

    status: Literal["nominal", "fallback", "intervention"]
    t0: float
    reason: str = ""
    trajectory: TrajectoryOut
    smoothing: dict[str, Any]
    hidden: HiddenOut
    warnings: list[WarningOut] = Field(description="what the observation or state did not fit")
    ignored: list[IgnoredOut] = Field(
        description="vehicles of the observation not planned against, and why"
    )
    visibility: dict[str, Any] = Field(
        description="the visibility model this plan used, with "
        "the view's end (`fov_end`) it started from"
    )
    stats: StatsOut


class SessionOut(BaseModel):
    id: str
    config: dict[str, Any]
    planner: PlannerName
    visibility: dict[str, Any]
    smoothing: bool
    deadline_ms: float | None = Field(description="the session's deadline; null: none")
    entries: list[float] = Field(description="the session's entry points [m]")
    crossings: list[CrossingIn] = Field(
        [], description="the session's crossings, as it took them (in the request's order)"
    )


class HiddenSetOut(BaseModel):
    lower: float | None = Field(
        description="lower end of the untracked set; null: nothing can "
        "hide there (or nothing tracked yet)"
    )
    intervals: list[list[float | None]] = Field(
        description="the untracked set: [lo, hi]; hi null for infinity"
    )
    tracked: list[TrackedOut] = Field(description="participants seen before and hidden now")
    crossings: list[CrossingHiddenOut] = Field(
        [], description="per crossing: where hidden traffic may be, and the seen vehicles"
    )
    t: float | None


class SessionInfo(SessionOut):
    t: float | None = Field(description="time of the last observation, null before the first")
    hidden: HiddenSetOut | None
    expires_in: float = Field(description="seconds until the session expires unless used")


class StatusOut(BaseModel):
    sessions: int
    real_time_sessions: int = Field(description="sessions with a deadline (not lock-step)")
    admitted_load: float = Field(
        description="share of the workers' time the real-time sessions' plans take, one per "
        "cycle at the measured cost (a new one is refused past admit_utilisation)"
    )
    admit_utilisation: float
    workers: int
    busy: int = Field(description="workers planning now")
    queued: int = Field(description="plans waiting for a worker")
    plan_ms: float = Field(description="measured time a plan takes a worker (recent mean)")
    utilisation: float = Field(description="share of the workers' time spent planning, recently")
    plans_per_s: dict[str, float] = Field(
        description="over the last 10 s, by outcome: the planner's status (nominal, fallback, "
        "intervention) or why it was not planned (deadline, skipped_late, superseded, "
        "stopping, worker_failed, refused)"
    )
    plans: dict[str, int] = Field(description="the same, counted since the start")


class ErrorItem(BaseModel):
    field: str
    message: str


class ErrorOut(BaseModel):
    status: int
    detail: str
    field: str
    errors: list[ErrorItem]
    retry_after: float | None = Field(
        None, description="[s] with some 503s: when to try again (also the Retry-After header)"
    )
