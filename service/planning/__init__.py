"""The low-level planner: obstacle inflation, FMM distance fields, paths and next actions."""

from service.planning.errors import ERROR_CODES, PlanningError
from service.planning.field import distance_field, sample_field
from service.planning.fmm_planner import (
    Plan,
    descend,
    next_action,
    plan,
    shorten,
)
from service.planning.traversible import inflation_kernel, segment_is_traversible, traversible_mask

__all__ = [
    "ERROR_CODES",
    "Plan",
    "PlanningError",
    "descend",
    "distance_field",
    "inflation_kernel",
    "next_action",
    "plan",
    "sample_field",
    "segment_is_traversible",
    "shorten",
    "traversible_mask",
]
