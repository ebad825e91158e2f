"""The occupancy grid shared by the robot, the wire and the planner (nav_msgs/OccupancyGrid).

Values 0-100 are occupancy probability in percent, -1 is unknown. Row i, column j covers
x = origin_x + (j + 0.5) * res, y = origin_y + (i + 0.5) * res: row 0 is the lowest y, so the
array is *not* flipped the way map_server's image files are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

UNKNOWN = -1
#: A cell >= 65 is occupied and <= 19 is free (map_server's thresholds); anything else is unknown.
OCCUPIED_THRESHOLD = 65
FREE_THRESHOLD = 19


@dataclass(frozen=True)
class OccupancyGrid:
    """An int8 occupancy grid in the world frame (metres).

    data: (H, W) int8, 0-100 occupancy percent or -1 unknown.
    resolution_m: cell side in metres.
    origin_xy: world (x, y) of the corner of cell (0, 0) with the lowest x and y.
    """

    data: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.data.ndim != 2:
            raise ValueError(f"grid data must be 2-D, got shape {self.data.shape}")
        if self.data.dtype != np.int8:
            raise ValueError(f"grid data must be int8, got {self.data.dtype}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be finite and > 0, got {self.resolution_m}")
        if not all(math.isfinite(v) for v in self.origin_xy):
            raise ValueError(f"origin_xy must be finite, got {self.origin_xy}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape  # type: ignore[return-value]

    @classmethod
    def empty(
        cls,
        shape: tuple[int, int],
        resolution_m: float,
        origin_xy: tuple[float, float] = (0.0, 0.0),
        fill: int = UNKNOWN,
    ) -> OccupancyGrid:
        """A grid of one value everywhere (unknown by default)."""
        return cls(np.full(shape, fill, dtype=np.int8), resolution_m, origin_xy)

    def world_to_cell_float(self, x: float, y: float) -> tuple[float, float]:
        """Continuous (row, col) of a world point; cell (i, j) spans [i, i+1) x [j, j+1)."""
        res = self.resolution_m
        return (y - self.origin_xy[1]) / res, (x - self.origin_xy[0]) / res

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell holding a world point (may lie outside the grid)."""
        r, c = self.world_to_cell_float(x, y)
        return math.floor(r), math.floor(c)

    def cell_to_world(self, row: float, col: float) -> tuple[float, float]:
        """World (x, y) of a cell's centre."""
        return (
            self.origin_xy[0] + (col + 0.5) * self.resolution_m,
            self.origin_xy[1] + (row + 0.5) * self.resolution_m,
        )

    def contains(self, x: float, y: float) -> bool:
        """Whether a world point lies on the grid."""
        r, c = self.world_to_cell(x, y)
        return 0 <= r < self.data.shape[0] and 0 <= c < self.data.shape[1]

    def crop(self, row0: int, row1: int, col0: int, col1: int) -> OccupancyGrid:
        """The sub-grid of rows [row0, row1) and columns [col0, col1) (clipped to the grid)."""
        h, w = self.data.shape
        row0, row1 = max(row0, 0), min(row1, h)
        col0, col1 = max(col0, 0), min(col1, w)
        if row0 >= row1 or col0 >= col1:
            raise ValueError(f"empty crop rows [{row0}, {row1}) cols [{col0}, {col1})")
        origin = (
            self.origin_xy[0] + col0 * self.resolution_m,
            self.origin_xy[1] + row0 * self.resolution_m,
        )
        return OccupancyGrid(self.data[row0:row1, col0:col1].copy(), self.resolution_m, origin)

    def crop_to_known(
        self, margin_m: float = 1.0, include_xy: Sequence[tuple[float, float]] = ()
    ) -> OccupancyGrid:
        """The smallest sub-grid holding every known cell and the points include_xy, plus a
        margin (clipped to the grid).

        What a robot uploads: a 40 m map of which 8 m are explored plans as an 8 m one.
        """
        rows, cols = np.nonzero(self.data != UNKNOWN)
        for x, y in include_xy:
            r, c = self.world_to_cell(x, y)
            rows, cols = np.append(rows, r), np.append(cols, c)
        if rows.size == 0:
            return self
        m = math.ceil(margin_m / self.resolution_m)
        return self.crop(rows.min() - m, rows.max() + m + 1, cols.min() - m, cols.max() + m + 1)

    def occupied(self) -> np.ndarray:
        """(H, W) bool: cells at or above the occupied threshold."""
        return self.data >= OCCUPIED_THRESHOLD

    def free(self) -> np.ndarray:
        """(H, W) bool: cells known free (0..19)."""
        return (self.data >= 0) & (self.data <= FREE_THRESHOLD)

    def unknown(self) -> np.ndarray:
        """(H, W) bool: cells neither free nor occupied (-1 and 20..64)."""
        return ~(self.occupied() | self.free())
