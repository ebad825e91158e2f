"""Plan on an occupancy grid: one fast-marching field from the goals, a path, the next action.

This is the low-level policy of map-plan-baseline: inflate obstacles by the agent's radius,
march a geodesic distance field out from the goals, descend it from the start, and choose the
next discrete action by simulating short action sequences against the field.

Inside, points are continuous (row, col) in the grid frame (cell (i, j) spans [i, i+1) x
[j, j+1), row grows with world y); the public API speaks world metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from client.grid import FREE_THRESHOLD, OCCUPIED_THRESHOLD, OccupancyGrid
from client.vocabulary import FORWARD_STEP_M, TURN_RAD
from service.planning import errors
from service.planning.field import distance_field, sample_field
from service.planning.traversible import segment_is_traversible, traversible_mask


@dataclass(frozen=True)
class Plan:
    """A plan from a start to the nearest of some goals.

    distance_m: geodesic start -> nearest goal, metres.
    path_xy: (N, 2) world waypoints in metres; first = start, last within tolerance of the goal.
    next_action: one of client.vocabulary.ACTIONS; None when no heading was given and the goal
        is not reached.
    goal_index: index of the nearest goal in the goals given.
    reached: the start is already within the goal tolerance of that goal.
    """

    distance_m: float
    path_xy: np.ndarray
    next_action: str | None
    goal_index: int
    reached: bool


def next_action(
    field: np.ndarray,
    traversible: np.ndarray,
    start_rc: tuple[float, float],
    heading_rad: float,
    step_cells: float,
    turn_rad: float = TURN_RAD,
    *,
    max_turns: int = 6,
    stop_distance_m: float | None = None,
    toward_rc: tuple[float, float] | None = None,
) -> str:
    """The first action of the best short action sequence against a distance field.

    field: (H, W) distance to the goal (any unit, e.g. metres from distance_field);
    traversible: (H, W) bool; start_rc: continuous (row, col); heading_rad: radians CCW from +x
    (world), which is CCW from +col in the grid since rows grow with y; step_cells: length of
    move_forward in cells. Tries [F], [L, F], [R, F], [L, L, F], ... up to max_turns turns: a
    sequence is valid when its forward segment stays on traversible cells and scores the field
    at its end point; the lowest score wins, ties to the shorter sequence. "stop" when the
    field at the start is within stop_distance_m. When no valid sequence gets closer (against
    a wall), turns toward toward_rc (default: the start cell's lowest neighbour).
    """
    here = sample_field(field, start_rc)
    if stop_distance_m is not None and here <= stop_distance_m:
        return "stop"

    best_score, best_action = here, None
    for turns in range(max_turns + 1):
        for sign, action in ((1, "turn_left"), (-1, "turn_right")):
            if turns == 0 and sign < 0:
                continue  # [F] is tried once
            heading = heading_rad + sign * turns * turn_rad
            end = (
                start_rc[0] + step_cells * math.sin(heading),
                start_rc[1] + step_cells * math.cos(heading),
            )
            score = sample_field(field, end)
            # Strictly lower only, so ties go to the shorter sequence tried first.
            if score < best_score and segment_is_traversible(traversible, start_rc, end):
                best_score, best_action = score, "move_forward" if turns == 0 else action
    if best_action is not None:
        return best_action

    if toward_rc is None:
        toward_rc = _lowest_neighbour(field, start_rc)
    angle = math.atan2(toward_rc[0] - start_rc[0], toward_rc[1] - start_rc[1]) - heading_rad
    angle = math.atan2(math.sin(angle), math.cos(angle))  # wrap to (-pi, pi]
    return "turn_left" if angle > 0 else "turn_right"


def _lowest_neighbour(field: np.ndarray, point_rc: tuple[float, float]) -> tuple[float, float]:
    """Centre of the lowest of the 8 neighbours of the cell holding a point (or that cell)."""
    h, w = field.shape
    r, c = math.floor(point_rc[0]), math.floor(point_rc[1])
    best, best_rc = field[r, c], (r, c)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            i, j = r + dr, c + dc
            if 0 <= i < h and 0 <= j < w and field[i, j] < best:
                best, best_rc = field[i, j], (i, j)
    return best_rc[0] + 0.5, best_rc[1] + 0.5


def descend(field: np.ndarray, start_cell: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells from start_cell down the field to a cell with no lower neighbour.

    field: (H, W) with inf on blocked cells. Steps to the 8-neighbour of steepest descent: the
    largest drop per unit length, so a diagonal's drop counts / sqrt(2); taking the plain lowest
    neighbour would favour the longer diagonal steps and drift up to 45 degrees off the
    gradient (even into another goal's basin). A diagonal step only when both cells beside it
    are finite, so the path never cuts an obstacle's corner. At most H * W steps (a strictly
    decreasing walk cannot repeat a cell; the bound guards against NaN).
    """
    h, w = field.shape
    inf = math.inf
    diagonal = 1.0 / math.sqrt(2.0)
    # Reading through a memoryview yields Python floats, about twice as fast as numpy scalars;
    # this loop runs once per path cell.
    f = memoryview(np.ascontiguousarray(field, dtype=np.float64))
    r, c = start_cell
    cells = [(r, c)]
    for _ in range(h * w):
        here = f[r, c]
        up = f[r - 1, c] if r > 0 else inf
        down = f[r + 1, c] if r < h - 1 else inf
        left = f[r, c - 1] if c > 0 else inf
        right = f[r, c + 1] if c < w - 1 else inf
        best, step = 0.0, None  # the largest drop per unit length so far, and where to
        if here - up > best:
            best, step = here - up, (r - 1, c)
        if here - down > best:
            best, step = here - down, (r + 1, c)
        if here - left > best:
            best, step = here - left, (r, c - 1)
        if here - right > best:
            best, step = here - right, (r, c + 1)
        # A finite orthogonal neighbour is on the grid, so the diagonal between two is too.
        if up < inf and left < inf and (here - f[r - 1, c - 1]) * diagonal > best:
            best, step = (here - f[r - 1, c - 1]) * diagonal, (r - 1, c - 1)
        if up < inf and right < inf and (here - f[r - 1, c + 1]) * diagonal > best:
            best, step = (here - f[r - 1, c + 1]) * diagonal, (r - 1, c + 1)
        if down < inf and left < inf and (here - f[r + 1, c - 1]) * diagonal > best:
            best, step = (here - f[r + 1, c - 1]) * diagonal, (r + 1, c - 1)
        if down < inf and right < inf and (here - f[r + 1, c + 1]) * diagonal > best:
            best, step = (here - f[r + 1, c + 1]) * diagonal, (r + 1, c + 1)
        if step is None:
            break
        r, c = step
        cells.append(step)
    return cells


def shorten(
    points: list[tuple[float, float]], traversible: np.ndarray
) -> list[tuple[float, float]]:
    """A polyline with the same ends whose segments all stay on traversible cells.

    points: continuous (row, col), each segment already traversible. From each kept point,
    jump to the farthest later point in straight view (growing the jump by doubling, then
    bisecting), so the cost is a few segment checks per corner of the result, not one per
    input point. Greedy, so not always the shortest such polyline (within ~2% in practice).
    """
    kept = [points[0]]
    i, n = 0, len(points)
    jump = 2  # first try as far as the last jump went: along a corridor jumps are alike
    while i < n - 1:
        # points[seen] is in view from points[i]; points[probe] is to be tried, or out of view.
        seen, probe = i + 1, min(i + jump, n - 1)
        while probe > seen and segment_is_traversible(traversible, points[i], points[probe]):
            seen, probe = probe, min(i + 2 * (probe - i), n - 1)
        while probe - seen > 1:
            mid = (seen + probe) // 2
            if segment_is_traversible(traversible, points[i], points[mid]):
                seen = mid
            else:
                probe = mid
        kept.append(points[seen])
        jump, i = max(seen - i, 2), seen
    return kept


def plan(
    grid: OccupancyGrid,
    start_xy: tuple[float, float],
    goals_xy: np.ndarray | Sequence[tuple[float, float]],
    *,
    heading_rad: float | None = None,
    agent_radius_m: float = 0.1,
    goal_tolerance_m: float = 0.25,
    unknown: Literal["free", "occupied"] = "free",
    step_m: float = FORWARD_STEP_M,
    turn_rad: float = TURN_RAD,
) -> Plan:
    """Plan from start_xy to the nearest of goals_xy over the traversible cells of a grid.

    start_xy: world (x, y) metres; goals_xy: (K, 2) world metres; heading_rad: radians CCW from
    +x, needed for next_action. A goal on a blocked cell is replaced by the nearest traversible
    cell centre within goal_tolerance_m (Nav2 NavFn's tolerance); the distance and path then
    lead there. Goals off the grid or blocked beyond the tolerance are dropped. Raises
    PlanningError (INVALID_MAP, START_OUTSIDE_MAP, GOAL_OUTSIDE_MAP, START_OCCUPIED,
    GOAL_OCCUPIED, NO_VALID_PATH).
    """
    _check_options(goal_tolerance_m, step_m, turn_rad, heading_rad)
    frame = _Frame.of(grid)
    sxy = (float(start_xy[0]), float(start_xy[1]))
    start = frame.to_rc(*sxy)
    if not frame.on_grid(*start):
        raise errors.start_outside(grid, sxy)
    goals = np.asarray(goals_xy, dtype=np.float64).reshape(-1, 2)
    inside = [k for k, (gx, gy) in enumerate(goals) if frame.on_grid(*frame.to_rc(gx, gy))]
    if not inside:
        raise errors.goals_outside(grid, goals)

    si, sj = math.floor(start[0]), math.floor(start[1])
    if _blocked_cell(int(grid.data[si, sj]), unknown):  # before paying for the inflation
        raise errors.start_occupied(sxy, (si, sj), agent_radius_m)
    traversible = traversible_mask(grid, agent_radius_m, unknown)
    if not traversible[si, sj]:
        raise errors.start_occupied(sxy, (si, sj), agent_radius_m)
    # Each kept goal gets a source point: the goal itself, or the nearest traversible cell
    # centre within the tolerance when the goal's own cell is blocked.
    tol_cells = goal_tolerance_m / frame.res
    kept, sources = [], []
    for k in inside:
        source = _reachable_point(traversible, frame.to_rc(*goals[k]), tol_cells)
        if source is not None:
            kept.append(k)
            sources.append(source)
    if not kept:
        raise errors.goals_occupied(grid, goals[inside], agent_radius_m, goal_tolerance_m)

    field = _goal_field(traversible, sources, frame.res, start, step_m)
    distance = sample_field(field, start)
    if not math.isfinite(field[si, sj]):
        raise errors.unreachable(sxy, goals[kept], unknown)
    nearest, path, distance = _route(field, traversible, start, sources, distance, frame.res)
    goal_rc = frame.to_rc(*goals[kept[nearest]])
    if math.dist(path[-1], goal_rc) > tol_cells + 1e-9:
        bottom = (math.floor(path[-1][0]), math.floor(path[-1][1]))
        raise errors.stalled(sxy, bottom, math.dist(path[-1], goal_rc) * frame.res)

    # A substitute source lies short of its goal: count that gap against the tolerance.
    reached = distance + math.dist(sources[nearest], goal_rc) * frame.res <= goal_tolerance_m
    action = None
    if reached:
        action = "stop"
    elif heading_rad is not None:
        toward = path[1] if len(path) > 1 else None
        step_cells = step_m / frame.res
        action = next_action(
            field, traversible, start, heading_rad, step_cells, turn_rad, toward_rc=toward
        )
    return Plan(
        distance_m=float(distance),
        path_xy=frame.to_xy(path),
        next_action=action,
        goal_index=kept[nearest],
        reached=bool(reached),
    )


#: The first march toward the goals stops this far out: FIRST_BAND[0] x the straight line
#: from the start to the nearest goal, plus FIRST_BAND[1] metres (None: march the whole grid).
FIRST_BAND: tuple[float, float] | None = (1.5, 1.0)


def _goal_field(
    traversible: np.ndarray,
    sources: list[tuple[float, float]],
    res: float,
    start: tuple[float, float],
    step_m: float,
) -> np.ndarray:
    """The distance field to the goals, marched only as far as this plan reads it.

    A plan reads the field at cells no farther from the goals than the start plus one forward
    step and two cells: the descent goes downhill, the start's sample and the action search's
    end points lie within a step, and each reads its 8 neighbours. Within a band the field
    is the full grid's (the march stops there, it computes the same cells in the same order),
    so a band that holds all of that gives the same plan as the whole grid for less. The first
    march uses FIRST_BAND; where the start lies beyond it (a long way round), or nothing is
    reachable inside it, the whole grid is marched as before.
    """
    src = np.asarray(sources)
    if FIRST_BAND is not None:
        straight = min(math.dist(start, s) for s in sources) * res
        band = FIRST_BAND[0] * straight + FIRST_BAND[1]
        field = distance_field(traversible, src, res, max_distance_m=band)
        here = field[math.floor(start[0]), math.floor(start[1])]
        if here + step_m + 3.0 * res <= band:  # False for inf: not reached inside the band
            return field
    return distance_field(traversible, src, res)


def _blocked_cell(value: int, unknown: str) -> bool:
    """Whether a cell of this value blocks the agent before any inflation."""
    return value >= OCCUPIED_THRESHOLD or (
        unknown == "occupied" and not 0 <= value <= FREE_THRESHOLD
    )


def _check_options(
    goal_tolerance_m: float, step_m: float, turn_rad: float, heading_rad: float | None
) -> None:
    """Bad options are the caller's bug (the HTTP layer validates them), not a planning outcome."""
    for name, value in (("goal_tolerance_m", goal_tolerance_m), ("step_m", step_m)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
    if not math.isfinite(turn_rad) or (heading_rad is not None and not math.isfinite(heading_rad)):
        raise ValueError(f"turn_rad and heading_rad must be finite, got {turn_rad}, {heading_rad}")


@dataclass(frozen=True)
class _Frame:
    """A grid's geometry: world (x, y) metres <-> continuous (row, col)."""

    h: int
    w: int
    res: float
    x0: float
    y0: float

    @classmethod
    def of(cls, grid: OccupancyGrid) -> _Frame:
        h, w = grid.shape
        if h == 0 or w == 0:
            raise errors.empty_map(grid)
        return cls(h, w, grid.resolution_m, *grid.origin_xy)

    def to_rc(self, x: float, y: float) -> tuple[float, float]:
        return (y - self.y0) / self.res, (x - self.x0) / self.res

    def to_xy(self, points: list[tuple[float, float]]) -> np.ndarray:
        rc = np.asarray(points, dtype=np.float64)
        return np.column_stack([self.x0 + rc[:, 1] * self.res, self.y0 + rc[:, 0] * self.res])

    def on_grid(self, r: float, c: float) -> bool:
        # NaN fails every comparison, so a non-finite point is simply off the grid.
        return 0.0 <= r < self.h and 0.0 <= c < self.w


def _descend_to_goal(
    field: np.ndarray,
    traversible: np.ndarray,
    start: tuple[float, float],
    sources: list[tuple[float, float]],
) -> tuple[int, list[tuple[float, float]], tuple[int, int]]:
    """Down the field to the bottom of the nearest goal's basin, then onto its source point.

    Returns the index of that source, the path's points from the start, and the bottom cell.
    """
    cells = descend(field, (math.floor(start[0]), math.floor(start[1])))
    end = (cells[-1][0] + 0.5, cells[-1][1] + 0.5)
    nearest = int(np.argmin([math.dist(end, s) for s in sources]))
    points = [start] + [(i + 0.5, j + 0.5) for i, j in cells]
    if sources[nearest] != end and segment_is_traversible(traversible, end, sources[nearest]):
        points.append(sources[nearest])
    return nearest, points, cells[-1]


def _route(
    field: np.ndarray,
    traversible: np.ndarray,
    start: tuple[float, float],
    sources: list[tuple[float, float]],
    distance_m: float,
    res: float,
) -> tuple[int, list[tuple[float, float]], float]:
    """The nearest source's index, the path to it and its length in metres.

    distance_m: the field read at the start. A source in plain sight no farther than that gets
    the straight line and its exact length (the field, read at a cell centre, can only
    approximate it); else the path descends the field and is shortened, and distance_m is its
    length.
    """
    direct = _direct_source(traversible, start, sources, distance_m / res)
    if direct is not None:
        return direct, [start, sources[direct]], math.dist(start, sources[direct]) * res
    nearest, points, _ = _descend_to_goal(field, traversible, start, sources)
    return nearest, shorten(points, traversible), distance_m


def _direct_source(
    traversible: np.ndarray,
    start: tuple[float, float],
    sources: list[tuple[float, float]],
    field_cells: float,
) -> int | None:
    """The nearest source whose straight segment from the start is traversible, if it is no
    farther than field_cells (the field read at the start, in cells); else None.

    No path is shorter than the straight line, so such a source is the nearest goal and the
    segment its path. Without this, a start near one goal but far from its own cell's centre
    (coarse cells) reads that goal's distance at the centre and may descend to another goal.
    """
    gaps = [math.dist(start, s) for s in sources]
    for k in sorted(range(len(sources)), key=gaps.__getitem__):
        if gaps[k] > field_cells + 1e-9:
            return None
        if segment_is_traversible(traversible, start, sources[k]):
            return k
    return None


def _reachable_point(
    traversible: np.ndarray, point_rc: tuple[float, float], radius_cells: float
) -> tuple[float, float] | None:
    """The point itself when its cell is traversible, else the nearest traversible cell centre
    within radius_cells (continuous (row, col)); None if there is none."""
    r, c = math.floor(point_rc[0]), math.floor(point_rc[1])
    if traversible[r, c]:
        return float(point_rc[0]), float(point_rc[1])
    h, w = traversible.shape
    k = math.ceil(radius_cells) + 1
    i0, i1 = max(r - k, 0), min(r + k + 1, h)
    j0, j1 = max(c - k, 0), min(c + k + 1, w)
    ii, jj = np.nonzero(traversible[i0:i1, j0:j1])
    if ii.size == 0:
        return None
    rows, cols = ii + i0 + 0.5, jj + j0 + 0.5
    gaps = np.hypot(rows - point_rc[0], cols - point_rc[1])
    best = int(np.argmin(gaps))
    if gaps[best] > radius_cells + 1e-9:
        return None
    return float(rows[best]), float(cols[best])
