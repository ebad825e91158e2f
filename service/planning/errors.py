"""Why a plan cannot be made: ``PlanningError`` with Nav2's planner error codes, and the messages.

Each builder below makes the error for one failure, with a message that names the world
coordinates involved and the map's extent, and details a robot can act on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from client.errors import CodedError
from client.grid import OccupancyGrid

# Nav2's planner error codes.
ERROR_CODES = (
    "START_OUTSIDE_MAP",
    "GOAL_OUTSIDE_MAP",
    "START_OCCUPIED",
    "GOAL_OCCUPIED",
    "NO_VALID_PATH",
    "INVALID_MAP",
)


class PlanningError(CodedError):
    """A plan that cannot be made; code is one of ERROR_CODES (Nav2's planner error codes)."""

    def __init__(self, code: str, message: str, details: dict | None = None) -> None:
        super().__init__(code, message, details)
        self.args = (f"{code}: {message}",)


def _extent(grid: OccupancyGrid) -> str:
    (h, w), res, (x0, y0) = grid.shape, grid.resolution_m, grid.origin_xy
    return f"x in [{x0:.3f}, {x0 + w * res:.3f}) and y in [{y0:.3f}, {y0 + h * res:.3f}) m"


def empty_map(grid: OccupancyGrid) -> PlanningError:
    h, w = grid.shape
    return PlanningError("INVALID_MAP", f"the map is empty ({h} x {w} cells)", {"shape": [h, w]})


def start_outside(grid: OccupancyGrid, start_xy: tuple[float, float]) -> PlanningError:
    sx, sy = start_xy
    return PlanningError(
        "START_OUTSIDE_MAP",
        f"start ({sx:.3f}, {sy:.3f}) m is outside the map, which spans {_extent(grid)}",
        {
            "start_xy": [sx, sy],
            "shape": list(grid.shape),
            "origin_xy": list(grid.origin_xy),
            "resolution_m": grid.resolution_m,
        },
    )


def goals_outside(grid: OccupancyGrid, goals: np.ndarray) -> PlanningError:
    return PlanningError(
        "GOAL_OUTSIDE_MAP",
        f"no goal lies on the map ({len(goals)} given); the map spans {_extent(grid)}",
        {"goals_xy": goals.tolist(), "shape": list(grid.shape), "origin_xy": list(grid.origin_xy)},
    )


def start_occupied(
    start_xy: tuple[float, float], cell: tuple[int, int], agent_radius_m: float
) -> PlanningError:
    (sx, sy), (si, sj) = start_xy, cell
    return PlanningError(
        "START_OCCUPIED",
        f"start ({sx:.3f}, {sy:.3f}) m is in cell (row {si}, col {sj}), which is occupied "
        f"or within the agent radius {agent_radius_m} m of an obstacle",
        {"start_xy": [sx, sy], "cell": [si, sj], "agent_radius_m": agent_radius_m},
    )


def goals_occupied(
    grid: OccupancyGrid, goals_on_map: np.ndarray, agent_radius_m: float, tolerance_m: float
) -> PlanningError:
    """None of the goals on the map has a traversible cell within the tolerance."""
    gx, gy = goals_on_map[0]
    gi, gj = grid.world_to_cell(gx, gy)
    others = len(goals_on_map) - 1
    return PlanningError(
        "GOAL_OCCUPIED",
        f"goal ({gx:.3f}, {gy:.3f}) m is in cell (row {gi}, col {gj}), which is occupied or "
        f"within the agent radius {agent_radius_m} m of an obstacle, and no traversible cell "
        f"lies within the goal tolerance {tolerance_m} m"
        + (f" (nor for the other {others} goals on the map)" if others else ""),
        {"goals_xy": goals_on_map.tolist(), "cell": [gi, gj], "goal_tolerance_m": tolerance_m},
    )


def unreachable(start_xy: tuple[float, float], goals: np.ndarray, unknown: str) -> PlanningError:
    sx, sy = start_xy
    return PlanningError(
        "NO_VALID_PATH",
        f"no goal can be reached from start ({sx:.3f}, {sy:.3f}) m: obstacles or unknown "
        f"space (counted as {unknown}) cut it off",
        {"start_xy": [sx, sy], "goals_xy": goals.tolist()},
    )


def stalled(start_xy: tuple[float, float], cell: Sequence[int], gap_m: float) -> PlanningError:
    sx, sy = start_xy
    return PlanningError(
        "NO_VALID_PATH",
        f"the path from start ({sx:.3f}, {sy:.3f}) m stalls at cell (row {cell[0]}, "
        f"col {cell[1]}), {gap_m:.3f} m from the goal",
        {"start_xy": [sx, sy], "stall_cell": list(cell)},
    )
