"""habitat-sim's frames and goal geometry, as pure numpy (no habitat_sim import).

Frames. Habitat is y-up and right-handed: x right, y up, -z forward (the agent and its cameras
look along their local -z). Our world frame (nav_env.py, REP 103) is x, y on the floor, z up,
heading CCW from +x. The map is

    x_world = x_h,    y_world = -z_h,    z_world (up) = y_h,

a proper rotation (determinant +1), so a rotation by +theta about Habitat's +y (up) is a CCW
rotation by +theta seen from above in our frame; habitat-sim's ``turn_left`` is exactly that
(``rotate_y_local`` by +amount), so "left" means CCW in both frames.

Heading. Rotating the local forward f = (0, 0, -1) by theta about +y_h gives
(-sin theta, 0, -cos theta), which is world (x, y) = (-sin theta, cos theta), i.e. the heading
atan2(cos theta, -sin theta) = theta + pi/2. So heading = theta + pi/2 and theta = heading - pi/2:
heading 0 (facing +x_world = +x_h) is a rotation of -90 degrees about +y_h, and heading pi/2
(facing +y_world = -z_h) is the identity. The quaternion is
q = (x, y, z, w) = (0, sin(theta/2), 0, cos(theta/2)), in the [x, y, z, w] coefficient order of
``habitat_sim.utils.common.quat_from_coeffs``, which ``Agent.set_state`` applies to arrays.

Goals. habitat-lab's ObjectNav measures distance to goal as the MultiGoalShortestPath distance
to the goals' view points (navigable points near each object). Here, as nav_env.py defines it, the
goal points of an instance are the navigable points nearest its footprint: navigable points on a
grid within GOAL_SEARCH_RADIUS_M of its axis-aligned box, keeping those within GOAL_RING_M of
the nearest one; the snapped box centre is the fallback when none is navigable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import FORWARD_STEP_M

#: Goal points are searched this far (m) from an object's footprint (habitat's view points: 1 m).
GOAL_SEARCH_RADIUS_M = 1.0
#: Spacing (m) of the candidate goal points around a footprint.
GOAL_GRID_STEP_M = 0.1
#: Candidates up to this much (m, one forward step) beyond the nearest navigable one are goals,
#: so that each accessible side of an object has goal points, not only the closest side.
GOAL_RING_M = FORWARD_STEP_M


def habitat_to_world(position: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """World (x, y) metres of a Habitat point (x_h, y_up, z_h): (x_h, -z_h)."""
    p = np.asarray(position, dtype=np.float64).reshape(3)
    return float(p[0]), float(-p[2])


def world_to_habitat(x: float, y: float, floor_height: float) -> np.ndarray:
    """Habitat point (3,) float64 of world (x, y) on the floor at height floor_height (m, y_up)."""
    return np.array([x, floor_height, -y], dtype=np.float64)


def heading_to_quaternion(heading: float) -> np.ndarray:
    """Habitat agent rotation for a world heading (rad, CCW from +x): (4,) [x, y, z, w].

    A rotation by heading - pi/2 about Habitat's +y (see the module docstring).
    """
    half = 0.5 * (heading - 0.5 * math.pi)
    return np.array([0.0, math.sin(half), 0.0, math.cos(half)], dtype=np.float64)


def rotate_by_quaternion(
    q: Sequence[float] | np.ndarray, v: Sequence[float] | np.ndarray
) -> np.ndarray:
    """v (3,) rotated by the unit quaternion q = [x, y, z, w]: (3,) float64."""
    q = np.asarray(q, dtype=np.float64).reshape(4)
    v = np.asarray(v, dtype=np.float64).reshape(3)
    u, w = q[:3], q[3]
    # q v q* for a unit q, expanded: v + 2w (u x v) + 2 u x (u x v).
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def quaternion_to_heading(q: Sequence[float] | np.ndarray) -> float:
    """World heading (rad in (-pi, pi]) an agent rotation q = [x, y, z, w] faces.

    Taken from the rotated forward vector rather than the angle formula, so any tilt or the sign
    of q (q and -q are one rotation) does not matter.
    """
    f = rotate_by_quaternion(q, (0.0, 0.0, -1.0))
    return math.atan2(-f[2], f[0])


def topdown_view_to_grid(
    navigable: np.ndarray, bounds_min: Sequence[float], resolution_m: float
) -> OccupancyGrid:
    """OccupancyGrid (0 navigable, 100 not) of PathFinder.get_topdown_view's output.

    navigable: (rows, cols) bool, row r / column c sampled at Habitat
    (x, z) = (min_x + c * res, min_z + r * res) (PathFinder::getTopDownView), so row 0 is the
    lowest z_h = the highest y_world. bounds_min: PathFinder.get_bounds()[0], (x, y, z) metres.
    Rows are flipped to our convention (row 0 = lowest y_world) and the origin is put half a
    cell before the samples so that each sample is its cell's centre.
    """
    nav = np.asarray(navigable, dtype=bool)
    rows = nav.shape[0]
    min_x, min_z = float(bounds_min[0]), float(bounds_min[2])
    data = np.where(nav[::-1], 0, 100).astype(np.int8)
    # Habitat row r -> our row rows-1-r, whose centre y = origin_y + (rows-1-r+0.5) res must be
    # -(min_z + r res) for every r: origin_y = -min_z - (rows - 0.5) res.
    origin = (min_x - 0.5 * resolution_m, -min_z - (rows - 0.5) * resolution_m)
    return OccupancyGrid(data, float(resolution_m), origin)


def footprint_candidates(
    center_xz: Sequence[float],
    size_xz: Sequence[float],
    radius_m: float = GOAL_SEARCH_RADIUS_M,
    step_m: float = GOAL_GRID_STEP_M,
) -> tuple[np.ndarray, np.ndarray]:
    """Grid points around an axis-aligned footprint and their distances to it (Habitat x, z).

    Returns (points (N, 2) float64 Habitat (x, z) metres, dist (N,) metres to the footprint
    rectangle, 0 inside), all points with dist <= radius_m.
    """
    cx, cz = float(center_xz[0]), float(center_xz[1])
    hx, hz = 0.5 * abs(float(size_xz[0])), 0.5 * abs(float(size_xz[1]))
    # Centred on the footprint so that it and its ring are sampled symmetrically.
    nx = math.ceil((hx + radius_m) / step_m)
    nz = math.ceil((hz + radius_m) / step_m)
    gx, gz = np.meshgrid(cx + step_m * np.arange(-nx, nx + 1), cz + step_m * np.arange(-nz, nz + 1))
    dx = np.maximum(np.abs(gx - cx) - hx, 0.0)
    dz = np.maximum(np.abs(gz - cz) - hz, 0.0)
    dist = np.hypot(dx, dz)
    keep = dist <= radius_m + 1e-9
    return np.stack([gx[keep], gz[keep]], axis=1), dist[keep]


def nearest_ring(dist: np.ndarray, ring_m: float = GOAL_RING_M) -> np.ndarray:
    """(N,) bool: the entries of dist (m) within ring_m of its minimum (all False if empty)."""
    dist = np.asarray(dist, dtype=np.float64)
    if dist.size == 0:
        return np.zeros(0, dtype=bool)
    return dist <= dist.min() + ring_m + 1e-9


def lookup_ids(table: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """table[ids] elementwise, -1 where an id is negative or past the table; ids' shape."""
    ids = np.asarray(ids).astype(np.int64, copy=False)
    valid = (ids >= 0) & (ids < table.shape[0])
    out = np.full(ids.shape, -1, dtype=table.dtype)
    out[valid] = table[ids[valid]]
    return out
