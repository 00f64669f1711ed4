"""How exact the planner takes observations to be: the margins its beliefs keep against
rounding and time-stamp jitter, one set for the lane's tracker (`planner.tracker`, whose module
doc says where each applies) and the crossings' (`planner.crossing`)."""

from __future__ import annotations

POSITION_SLACK = 1e-3  # [m] positions and the view's end are exact to this
TIME_SLACK = 1e-3  # [s] a time stamp may be off by this much
SPEED_SLACK = 1e-6  # [m/s] rounding allowed in consistency checks of observed speeds
