"""Where the agent's centre may be: the inflated occupancy grid and straight-segment checks.

Cells are addressed in the grid's continuous (row, col) frame: cell (i, j) spans [i, i+1) x
[j, j+1), so its centre is (i + 0.5, j + 0.5) and row i grows with world y.
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np

from client.grid import OccupancyGrid

# A point closer than this (in cells) to a blocked cell counts as touching it, so float error
# in a grid-line crossing never lets a segment slip through the corner between two cells.
_EPS = 1e-9
_AROUND = np.array([-_EPS, _EPS])
_ENDS = np.array([0.0, 1.0])


def inflation_kernel(radius_cells: float) -> np.ndarray:
    """(2k+1, 2k+1) uint8: offsets of occupied cells whose square comes closer than radius_cells.

    A cell is blocked when the agent's disk, centred on the cell's centre, would overlap an
    occupied cell's square: the distance from the centre to that square is
    hypot(max(|di| - 0.5, 0), max(|dj| - 0.5, 0)) for an offset (di, dj), so a gap of free
    cells passes exactly when it is wider than the agent's diameter.
    """
    k = max(math.ceil(radius_cells + 0.5), 0)
    offsets = np.abs(np.arange(-k, k + 1, dtype=np.float64))
    gap = np.maximum(offsets - 0.5, 0.0)
    clearance = np.hypot(gap[:, None], gap[None, :])
    kernel = clearance < radius_cells - _EPS
    kernel[k, k] = True  # an occupied cell always blocks itself, even for a point agent
    return kernel.astype(np.uint8)


def traversible_mask(
    grid: OccupancyGrid,
    agent_radius_m: float = 0.1,
    unknown: Literal["free", "occupied"] = "free",
) -> np.ndarray:
    """(H, W) bool: cells whose centre the agent's centre may occupy.

    A cell is not traversible when it lies within agent_radius_m (metres) of an occupied cell
    (grid.occupied()); unknown cells (-1 and 20..64) count as free, or as occupied and are then
    inflated too.
    """
    if unknown not in ("free", "occupied"):
        raise ValueError(f"unknown must be 'free' or 'occupied', got {unknown!r}")
    if not (math.isfinite(agent_radius_m) and agent_radius_m >= 0):
        raise ValueError(f"agent_radius_m must be finite and >= 0, got {agent_radius_m}")
    blocked = grid.occupied() if unknown == "free" else ~grid.free()
    if blocked.size == 0:
        return np.zeros(blocked.shape, dtype=bool)
    kernel = inflation_kernel(agent_radius_m / grid.resolution_m)
    inflated = cv2.dilate(
        blocked.view(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0
    )
    return inflated == 0


def segment_is_traversible(
    traversible: np.ndarray, a_rc: tuple[float, float], b_rc: tuple[float, float]
) -> bool:
    """Whether every point of the straight segment a -> b lies in a traversible cell.

    traversible: (H, W) bool; a_rc, b_rc: continuous (row, col). Exact, not sampled: the
    segment is cut where it crosses grid lines, and the cells around each cut point and each
    end are checked; a point outside the grid is not traversible.
    """
    (r0, c0), (r1, c1) = a_rc, b_rc
    h, w = traversible.shape
    if min(r0, r1) < 0 or min(c0, c1) < 0 or max(r0, r1) >= h or max(c0, c1) >= w:
        return False
    # A segment meets each cell it passes through on that cell's boundary, so checking the
    # (up to 4) cells around every grid-line crossing and both ends covers the whole segment.
    dr, dc = r1 - r0, c1 - c0
    cuts = [_ENDS]
    if dr != 0.0:
        cuts.append((np.arange(math.ceil(min(r0, r1)), math.floor(max(r0, r1)) + 1) - r0) / dr)
    if dc != 0.0:
        cuts.append((np.arange(math.ceil(min(c0, c1)), math.floor(max(c0, c1)) + 1) - c0) / dc)
    t = np.concatenate(cuts)[:, None]
    i = np.floor(r0 + t * dr + _AROUND).astype(np.intp)
    j = np.floor(c0 + t * dc + _AROUND).astype(np.intp)
    if min(r0, r1, c0, c1) < _EPS or max(r0, r1) > h - _EPS or max(c0, c1) > w - _EPS:
        # On the grid's outer edge there is no cell beyond to touch (rare: checked only then).
        np.clip(i, 0, h - 1, out=i)
        np.clip(j, 0, w - 1, out=j)
    return bool(traversible[i[:, :, None], j[:, None, :]].all())
