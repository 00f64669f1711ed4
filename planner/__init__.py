"""hopeplan's planner core: pure numerics (numpy; casadi and osqp for smoothing only)."""

from planner.config import ENV_DEFAULT, Limits, PlannerConfig
from planner.crossing import (
    Crossing,
    CrossingBelief,
    CrossingObs,
    CrossingVehicle,
    CrossingView,
    crossing_obs_from_dicts,
    crossings_from_dicts,
)
from planner.errors import ConfigError, HopeplanError, SmoothingError
from planner.planners import (
    Plan,
    Planner,
    PlanningSession,
    SessionTracker,
    Status,
    Trajectory,
    Variant,
    braking_plan,
)
from planner.state import EgoState, Observation, VehicleObs
from planner.tracker import Belief, BeliefWarning, HiddenTracker, TrackedBound
from planner.visibility import (
    CrestVisibility,
    ObservedVisibility,
    RangeVisibility,
    TableVisibility,
    Visibility,
    visibility_from_dict,
)

__version__ = "0.1.0"

__all__ = [
    "ENV_DEFAULT",
    "Belief",
    "BeliefWarning",
    "ConfigError",
    "CrestVisibility",
    "Crossing",
    "CrossingBelief",
    "CrossingObs",
    "CrossingVehicle",
    "CrossingView",
    "EgoState",
    "HiddenTracker",
    "HopeplanError",
    "Limits",
    "Observation",
    "ObservedVisibility",
    "Plan",
    "Planner",
    "PlannerConfig",
    "PlanningSession",
    "RangeVisibility",
    "SessionTracker",
    "SmoothingError",
    "Status",
    "TableVisibility",
    "TrackedBound",
    "Trajectory",
    "Variant",
    "VehicleObs",
    "Visibility",
    "__version__",
    "braking_plan",
    "crossing_obs_from_dicts",
    "crossings_from_dicts",
    "visibility_from_dict",
]
