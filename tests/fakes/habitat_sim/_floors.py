"""The storeys of a test double scene: their grids, navmesh (agent centres) and islands.

A floor's free space comes from the embedded simulator's house grid (which also renders it);
its navmesh is the free cells whose centre lies at least the agent's radius plus one cell from
every occupied cell centre (an exact Euclidean distance transform, no project planner code):
along the grid's axes every point of a navigable cell keeps the radius from every occupied
cell, as recast keeps the agent's centre a radius from walls. Its islands are the navmesh's
8-connected components. Floor coordinates: Habitat (x, z) <-> continuous grid
(row, col) with row = (-z - origin_y) / res, col = (x - origin_x) / res.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from sim_runner.embedded.house import SURFACE_WALL, WALL_HEIGHT_M, House


class Floor:
    """One storey: its house grid, the navmesh (agent centres), islands and semantic ids."""

    def __init__(self, spec: dict[str, Any], res: float) -> None:
        self.height = float(spec["height"])
        (x0, x1), (y0, y1) = spec["x"], spec["y"]
        shape = (round((y1 - y0) / res), round((x1 - x0) / res))
        house = House.blank(shape, res, (x0, y0))
        house.room[:] = 0
        edge = np.ones(shape, bool)
        edge[2:-2, 2:-2] = False  # the outer wall, two cells thick
        for wx0, wy0, wx1, wy1 in spec.get("walls", []):
            r0, c0 = house.world_to_cell(wx0, wy0)
            r1, c1 = house.world_to_cell(wx1, wy1)
            edge[min(r0, r1) : max(r0, r1) + 1, min(c0, c1) : max(c0, c1) + 1] = True
        house.height[edge], house.surface[edge], house.room[edge] = WALL_HEIGHT_M, SURFACE_WALL, -1
        self.semantic_of: dict[int, int] = {}
        for obj in spec.get("objects", []):
            # Rendered as a target box (the raycaster gives instance ids of targets only).
            made = house.add_object("bed", tuple(obj["box"]), float(obj["height"]), "bed")
            self.semantic_of[made.id] = int(obj["semantic_id"])
        self.house = house
        self.occupancy = house.occupancy_grid()
        self.res = float(res)
        self.origin = (float(x0), float(y0))
        self.navigable = np.zeros(shape, bool)
        self.labels = np.zeros(shape, np.int32)  # island label + 1, 0 off the navmesh
        self.num_islands = 0

    def fit(self, radius: float) -> None:
        """The navmesh for an agent of this radius (m)."""
        free = (~self.occupancy.occupied()).astype(np.uint8)
        dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        self.navigable = dist * self.res >= radius + self.res
        n, labels = cv2.connectedComponents(self.navigable.astype(np.uint8), connectivity=8)
        self.labels, self.num_islands = labels.astype(np.int32), int(n) - 1

    # -- coordinates ---------------------------------------------------------------------------

    def rc(self, x: float, z: float) -> np.ndarray:
        """Continuous (row, col) of Habitat (x, z)."""
        return np.array([(-z - self.origin[1]) / self.res, (x - self.origin[0]) / self.res])

    def xz(self, rc: np.ndarray) -> tuple[float, float]:
        """Habitat (x, z) of a continuous (row, col)."""
        return self.origin[0] + rc[1] * self.res, -(self.origin[1] + rc[0] * self.res)

    def label_at(self, x: float, z: float) -> int:
        """The island label + 1 of the cell holding (x, z); 0 off the navmesh or the grid."""
        r, c = (math.floor(v) for v in self.rc(x, z))
        h, w = self.navigable.shape
        return int(self.labels[r, c]) if 0 <= r < h and 0 <= c < w else 0

    def nearest_on(
        self, x: float, z: float, half_extent_m: float, label: int | None = None
    ) -> tuple[float, np.ndarray, int] | None:
        """(squared horizontal distance, (x, z), island label + 1) of the navmesh point nearest
        (x, z) among the cells (of that island label, if given) within +-half_extent_m in x and
        z; None if none.

        A point inside a navigable cell is its own nearest point; else it is the nearest point
        of the nearest cell's square, moved 0.1 mm inside it (habitat-sim nudges points on a
        polygon's edge the same way)."""
        p = self.rc(x, z)
        k = math.ceil(half_extent_m / self.res) + 1
        r0, c0 = (math.floor(v) for v in p)
        h, w = self.navigable.shape
        if (
            0 <= r0 < h
            and 0 <= c0 < w
            and self.labels[r0, c0]
            and label in (None, self.labels[r0, c0])
        ):
            return 0.0, np.array([x, z], dtype=np.float64), int(self.labels[r0, c0])
        rs, cs = (
            slice(max(r0 - k, 0), min(r0 + k + 1, h)),
            slice(max(c0 - k, 0), min(c0 + k + 1, w)),
        )
        cells = self.labels[rs, cs] == label if label is not None else self.navigable[rs, cs]
        rows, cols = np.nonzero(cells)
        if rows.size == 0:
            return None
        rows, cols = rows + rs.start, cols + cs.start
        eps = 1e-4 / self.res
        near = np.stack(
            [np.clip(p[0], rows + eps, rows + 1 - eps), np.clip(p[1], cols + eps, cols + 1 - eps)],
            axis=1,
        )
        d = np.abs(near - p) * self.res
        ok = (d[:, 0] <= half_extent_m) & (d[:, 1] <= half_extent_m)
        if not ok.any():
            return None
        d2 = np.where(ok, (d**2).sum(axis=1), np.inf)
        i = int(np.argmin(d2))
        return float(d2[i]), np.array(self.xz(near[i])), int(self.labels[rows[i], cols[i]])
