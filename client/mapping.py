"""Depth-to-occupancy mapping: the Elfes-style grid a robot builds and uploads.

Conventions
-----------
World frame (ROS REP 103; docs/sensor-contract.md): metres, x and y on the floor plane, z up; a
pose is ``(x, y, heading)`` with heading in radians counter-clockwise from +x. The camera sits
at the pose's (x, y), ``camera_height_m`` above the floor, and looks along the heading.

Camera frame: x right, y down, z forward (OpenCV). Depth is the *z-depth* along the optical axis
(what Habitat's depth sensor and most RGB-D cameras return), not the length of the ray. Pixel
(v, u) = (row, column) has its centre at image coordinates (u + 0.5, v + 0.5); the principal
point is the image centre (W/2, H/2) and pixels are square with f = (W/2) / tan(HFOV/2). So a
pixel of depth z back-projects to

    x_cam = (u + 0.5 - W/2) * z / f     (right)
    y_cam = (v + 0.5 - H/2) * z / f     (down)
    z_cam = z                           (forward)

``camera_pitch_rad`` is the elevation of the optical axis above the horizontal: positive tilts
the camera up, negative looks down (Habitat's sensor rotation about its x axis). With pitch p,
relative to the camera centre a point lies ``z_cam cos p + y_cam sin p`` ahead (on the floor
plane), ``-x_cam`` to the left, and ``z_cam sin p - y_cam cos p`` above. With pitch 0 this is the
familiar height = camera_height - y_cam. A point on the right of the image therefore lands to the
*right* of the agent, which in the CCW world frame is a negative lateral offset (y < agent y when
heading is 0).

Grid: ``size_m`` square, ``resolution_m`` cells, centred on ``center_xy``; row 0 is the lowest y
(``client.grid.OccupancyGrid``). Values: 100 obstacle, 0 free, -1 unknown. Obstacles are *not*
inflated here: the planner inflates by the agent radius it is given.

Cell states, strongest first (a static world is assumed):

1. visited: the agent's footprint was there (``mark_visited``): free, whatever depth said;
2. obstacle: >= ``obstacle_points`` depth points between ``min_height_m`` and
   ``camera_height_m + max_height_margin_m``, accumulated over frames, or a collision
   (``mark_collision``);
3. free: seen free (free-space carving in ``integrate``);
4. unknown: anything else.

``mark_visited`` and ``mark_collision`` override each other where they overlap: the later call
wins. A collision never marks the agent's own footprint, so the visit that follows every action
keeps the marks a blocked move made.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

try:
    import cv2
except ImportError:  # the client's OpenCV is an extra; this module cannot do without it
    raise ImportError(
        "client.mapping (the depth-to-occupancy mapper) needs OpenCV, which is not installed: "
        "pip install 'vlv-client[opencv]' (or opencv-python-headless)"
    ) from None

from client.grid import OccupancyGrid

OCCUPIED = 100
FREE = 0
UNKNOWN = -1

#: A forward move (0.25 m) that advanced less than this is a collision.
COLLISION_MIN_ADVANCE_M = 0.24
# How deep the band a collision marks is, beyond the agent's radius, metres.
_COLLISION_DEPTH_M = 0.10

# cv2.fillPoly's fixed-point shift: vertices carry 1/16 cell of sub-cell precision.
_POLY_SHIFT = 4
_FAR_CELLS = 1.0e6


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole depth camera: image size in pixels, horizontal field of view in radians.

    Square pixels, principal point at the image centre.
    """

    width: int
    height: int
    hfov_rad: float = math.radians(90)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not (0.0 < self.hfov_rad < math.pi):
            raise ValueError(f"hfov_rad must be in (0, pi), got {self.hfov_rad}")

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: (W/2) / tan(HFOV/2)."""
        return (self.width / 2.0) / math.tan(self.hfov_rad / 2.0)


@dataclass(frozen=True)
class MapperConfig:
    """Map geometry and the depth filter; lengths in metres."""

    resolution_m: float = 0.05
    size_m: float = 40.0
    camera_height_m: float = 0.88
    min_height_m: float = 0.2
    max_height_margin_m: float = 0.1
    min_depth_m: float = 0.1
    max_depth_m: float = 5.0
    obstacle_points: int = 2
    agent_radius_m: float = 0.1

    def __post_init__(self) -> None:
        if not (self.resolution_m > 0 and self.size_m >= self.resolution_m):
            raise ValueError("need resolution_m > 0 and size_m >= resolution_m")
        if not (0 <= self.min_depth_m < self.max_depth_m):
            raise ValueError("need 0 <= min_depth_m < max_depth_m")
        if self.obstacle_points < 1:
            raise ValueError("obstacle_points must be >= 1")
        if self.agent_radius_m < 0:
            raise ValueError("agent_radius_m must be >= 0")


class OccupancyMapper:
    """Accumulates depth frames at known poses into an occupancy grid (pure numpy + cv2)."""

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        config: MapperConfig | None = None,
        center_xy: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.intrinsics = intrinsics
        self.config = config if config is not None else MapperConfig()
        cfg = self.config
        n = round(cfg.size_m / cfg.resolution_m)
        self._shape = (n, n)
        half = n * cfg.resolution_m / 2.0
        self.origin_xy = (float(center_xy[0]) - half, float(center_xy[1]) - half)

        # Per-pixel ray slopes (x_cam / z, y_cam / z), fixed for the camera: (H, W) each.
        f = intrinsics.focal_px
        u = (np.arange(intrinsics.width) + 0.5 - intrinsics.width / 2.0) / f
        v = (np.arange(intrinsics.height) + 0.5 - intrinsics.height / 2.0) / f
        self._slope_x, self._slope_y = np.meshgrid(u, v)

        # Carving bins by ground bearing. 1.5 / f is wider than the bearing step between
        # neighbouring image columns anywhere in the image, so a fully valid frame leaves no empty
        # bin (which would notch the visibility polygon back to the camera).
        self._bin_rad = 1.5 / f
        self._n_bins = math.ceil(2.0 * math.pi / self._bin_rad)

        self._counts = np.zeros(self._shape, dtype=np.int32)
        self._seen = np.zeros(self._shape, dtype=np.uint8)  # uint8: cv2.fillPoly draws into it
        self._visited = np.zeros(self._shape, dtype=bool)
        self._collision = np.zeros(self._shape, dtype=bool)
        # Bounding box [row0, row1) x [col0, col1) of the known cells, grown as cells become
        # known (a known cell never becomes unknown again); None while nothing is known.
        self._known: tuple[int, int, int, int] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return self._shape

    def reset(self) -> None:
        """Forget everything: all cells unknown again."""
        self._counts.fill(0)
        self._seen.fill(0)
        self._visited.fill(False)
        self._collision.fill(False)
        self._known = None

    def integrate(
        self,
        depth_m: np.ndarray,
        pose_xy_heading: tuple[float, float, float],
        camera_pitch_rad: float = 0.0,
    ) -> None:
        """Add one depth frame taken at a pose.

        depth_m: (H, W) or (H, W, 1) z-depth in metres; 0, NaN, inf and values outside
        [min_depth_m, max_depth_m] are ignored. pose_xy_heading: world (x, y) in metres and
        heading in radians CCW from +x. camera_pitch_rad: optical axis above horizontal, radians.
        """
        cfg = self.config
        depth = np.asarray(depth_m)
        if depth.ndim == 3 and depth.shape[2] == 1:
            depth = depth[:, :, 0]
        expected = (self.intrinsics.height, self.intrinsics.width)
        if depth.shape != expected:
            raise ValueError(f"depth must have shape {expected}, got {depth.shape}")
        if len(pose_xy_heading) != 3:
            raise ValueError(f"pose must be (x, y, heading), got {pose_xy_heading!r}")
        px, py, heading, pitch = _finite_pose(*pose_xy_heading, camera_pitch_rad)

        with np.errstate(invalid="ignore"):  # NaN compares False, which is what we want
            valid = (depth >= cfg.min_depth_m) & (depth <= cfg.max_depth_m)
        z = depth[valid].astype(np.float64)  # (N,)
        if z.size == 0:
            return
        sx = self._slope_x[valid]
        sy = self._slope_y[valid]

        cp, sp = math.cos(pitch), math.sin(pitch)
        ahead = z * (cp + sy * sp)
        left = -z * sx
        height = cfg.camera_height_m + z * (sp - sy * cp)

        ch, sh = math.cos(heading), math.sin(heading)
        wx = px + ahead * ch - left * sh
        wy = py + ahead * sh + left * ch

        top = cfg.camera_height_m + cfg.max_height_margin_m
        is_obstacle = (height >= cfg.min_height_m) & (height <= top)
        self._count_points(wx[is_obstacle], wy[is_obstacle])

        # Points above the obstacle band (ceiling) say nothing about the floor under their rays.
        below_top = height <= top
        self._carve(ahead[below_top], left[below_top], is_obstacle[below_top], px, py, heading)

    def mark_visited(self, x: float, y: float) -> None:
        """Mark the agent's footprint, a disk of agent_radius_m around world (x, y), as free.

        Overrides obstacles (depth points and collisions) there, now and later.
        """
        x, y = _finite_pose(x, y)
        rows, cols = self._disk_cells(x, y, self.config.agent_radius_m)
        self._visited[rows, cols] = True
        self._collision[rows, cols] = False
        self._grow_known(rows, cols)

    def mark_collision(
        self,
        x: float,
        y: float,
        heading_rad: float,
        ahead_m: tuple[float, float] | None = None,
        width_m: float = 0.2,
    ) -> None:
        """Mark as obstacle a band ahead of an agent blocked at (x, y), facing heading_rad.

        (x, y): where the blocked move left it, world metres; heading_rad: CCW from +x. The
        band runs ahead_m[0]..ahead_m[1] metres ahead (default: from agent_radius_m, where the
        disk touched what blocked it, 10 cm deeper), width_m wide across the heading. The
        agent's own footprint (the disk mark_visited frees) is never marked: marks there would
        be cleared by the next visit and would put the start of every plan on an obstacle.
        Call it when a forward move advanced less than COLLISION_MIN_ADVANCE_M. Clears any
        visited mark in the band's cells.
        """
        x, y, heading_rad = _finite_pose(x, y, heading_rad)
        res, radius = self.config.resolution_m, self.config.agent_radius_m
        near, far = ahead_m if ahead_m is not None else (radius, radius + _COLLISION_DEPTH_M)
        # Sample the rectangle at half a cell so that every cell it overlaps gets a sample,
        # whatever the heading.
        a = np.linspace(near, far, max(2, math.ceil((far - near) / (res / 2)) + 1))
        w = np.linspace(-width_m / 2, width_m / 2, max(2, math.ceil(width_m / (res / 2)) + 1))
        aa, ww = np.meshgrid(a, w)
        ch, sh = math.cos(heading_rad), math.sin(heading_rad)
        wx = x + aa.ravel() * ch - ww.ravel() * sh
        wy = y + aa.ravel() * sh + ww.ravel() * ch
        rows, cols = self._cells_on_map(wx, wy)
        # Not the footprint (cells whose centres are within the radius: _disk_cells), nor a
        # cell whose square comes within the radius of the centre of the agent's own cell, so
        # that a planner inflating by up to agent_radius_m starts on a free cell.
        fr, fc = (y - self.origin_xy[1]) / res, (x - self.origin_xy[0]) / res
        gap_r = np.maximum(np.abs(rows - math.floor(fr)) - 0.5, 0.0)
        gap_c = np.maximum(np.abs(cols - math.floor(fc)) - 0.5, 0.0)
        in_disk = self._centres_within(rows, cols, x, y, radius)
        outside = ~in_disk & (np.hypot(gap_r, gap_c) * res >= radius)
        rows, cols = rows[outside], cols[outside]
        self._collision[rows, cols] = True
        self._visited[rows, cols] = False
        self._grow_known(rows, cols)

    def grid(self) -> OccupancyGrid:
        """The map as an int8 OccupancyGrid: 100 obstacle, 0 free, -1 unknown; row 0 = lowest y."""
        return self.window(0, self._shape[0], 0, self._shape[1])

    def window(self, row0: int, row1: int, col0: int, col1: int) -> OccupancyGrid:
        """grid().crop(row0, row1, col0, col1), computing only those cells.

        Rows [row0, row1) and columns [col0, col1), clipped to the map; raises ValueError when
        nothing is left.
        """
        h, w = self._shape
        row0, row1 = max(row0, 0), min(row1, h)
        col0, col1 = max(col0, 0), min(col1, w)
        if row0 >= row1 or col0 >= col1:
            raise ValueError(f"empty crop rows [{row0}, {row1}) cols [{col0}, {col1})")
        box = np.s_[row0:row1, col0:col1]
        visited = self._visited[box]
        obstacle = (self._counts[box] >= self.config.obstacle_points) & ~visited
        obstacle |= self._collision[box]
        free = self._seen[box].astype(bool)
        free |= visited
        data = np.full(free.shape, UNKNOWN, dtype=np.int8)
        data[free] = FREE
        data[obstacle] = OCCUPIED
        res = self.config.resolution_m
        origin = (self.origin_xy[0] + col0 * res, self.origin_xy[1] + row0 * res)
        return OccupancyGrid(data, res, origin)

    def crop_to_known(
        self, margin_m: float = 1.0, include_xy: Sequence[tuple[float, float]] = ()
    ) -> OccupancyGrid:
        """grid().crop_to_known(margin_m, include_xy), without building the whole grid.

        The smallest sub-grid holding every known cell and the world points include_xy
        (metres), plus margin_m (clipped to the map); the whole grid when there is neither.
        """
        res = self.config.resolution_m
        box = list(self._known) if self._known is not None else None
        for x, y in include_xy:
            r = math.floor((y - self.origin_xy[1]) / res)
            c = math.floor((x - self.origin_xy[0]) / res)
            if box is None:
                box = [r, r + 1, c, c + 1]
            else:
                box = [min(box[0], r), max(box[1], r + 1), min(box[2], c), max(box[3], c + 1)]
        if box is None:
            return self.grid()
        m = math.ceil(margin_m / res)
        return self.window(box[0] - m, box[1] + m, box[2] - m, box[3] + m)

    # -- internals -------------------------------------------------------------------------

    def _cells_on_map(self, wx: np.ndarray, wy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int arrays of the cells holding world points, off-map points dropped."""
        res = self.config.resolution_m
        cols = np.floor((wx - self.origin_xy[0]) / res).astype(np.int64)
        rows = np.floor((wy - self.origin_xy[1]) / res).astype(np.int64)
        on = (rows >= 0) & (rows < self._shape[0]) & (cols >= 0) & (cols < self._shape[1])
        return rows[on], cols[on]

    def _count_points(self, wx: np.ndarray, wy: np.ndarray) -> None:
        rows, cols = self._cells_on_map(wx, wy)
        flat = rows * self._shape[1] + cols
        counts = self._counts.reshape(-1)
        np.add.at(counts, flat, 1)
        # Only the cells that got points can have become obstacles (known).
        obstacle = counts[flat] >= self.config.obstacle_points
        self._grow_known(rows[obstacle], cols[obstacle])

    def _grow_known(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Grow the known box to hold cells (rows, cols) (int arrays, on the map)."""
        if rows.size == 0:
            return
        r0, r1 = int(rows.min()), int(rows.max()) + 1
        c0, c1 = int(cols.min()), int(cols.max()) + 1
        if self._known is not None:
            k = self._known
            r0, r1, c0, c1 = min(r0, k[0]), max(r1, k[1]), min(c0, k[2]), max(c1, k[3])
        self._known = (r0, r1, c0, c1)

    def _centres_within(
        self, rows: np.ndarray, cols: np.ndarray, x: float, y: float, radius: float
    ) -> np.ndarray:
        """Whether each cell (rows, cols) has its centre within radius of world (x, y)."""
        res = self.config.resolution_m
        fr = (y - self.origin_xy[1]) / res
        fc = (x - self.origin_xy[0]) / res
        return ((rows + 0.5 - fr) ** 2 + (cols + 0.5 - fc) ** 2) * res**2 <= radius**2

    def _disk_cells(self, x: float, y: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Cells whose centres lie within radius of (x, y), plus the cell holding (x, y)."""
        res = self.config.resolution_m
        fr = (y - self.origin_xy[1]) / res
        fc = (x - self.origin_xy[0]) / res
        k = math.ceil(radius / res) + 1
        r0, c0 = math.floor(fr), math.floor(fc)
        rr, cc = np.mgrid[r0 - k : r0 + k + 1, c0 - k : c0 + k + 1]
        inside = self._centres_within(rr, cc, x, y, radius)
        inside |= (rr == r0) & (cc == c0)
        rr, cc = rr[inside], cc[inside]
        on = (rr >= 0) & (rr < self._shape[0]) & (cc >= 0) & (cc < self._shape[1])
        return rr[on], cc[on]

    def _carve(
        self,
        ahead: np.ndarray,
        left: np.ndarray,
        is_obstacle: np.ndarray,
        px: float,
        py: float,
        heading: float,
    ) -> None:
        """Mark seen-free the floor between the camera and what each ray hit.

        Rays are binned by ground bearing (one bin is about one image column); in each bin the
        free range reaches the farthest floor point, or only the nearest obstacle point if there
        is one (the floor behind an obstacle is hidden). The ranges, half a cell short so that
        no cell behind a hit is carved, form a visibility polygon around the camera that cv2 fills:
        a vectorised, gap-free version of sampling along every ray.
        """
        if ahead.size == 0:
            return
        res = self.config.resolution_m
        rng = np.hypot(ahead, left)
        bearing = np.arctan2(left, ahead)  # relative to the heading, CCW, in [-pi, pi]
        bins = np.minimum(((bearing + math.pi) / self._bin_rad).astype(np.int64), self._n_bins - 1)

        far = np.full(self._n_bins, -1.0)
        np.maximum.at(far, bins, rng)
        near_obstacle = np.full(self._n_bins, np.inf)
        np.minimum.at(near_obstacle, bins[is_obstacle], rng[is_obstacle])

        populated = np.flatnonzero(far >= 0)
        reach = np.maximum(np.minimum(far[populated], near_obstacle[populated]) - res / 2, 0.0)
        angle = heading - math.pi + (populated + 0.5) * self._bin_rad
        vx = px + reach * np.cos(angle)
        vy = py + reach * np.sin(angle)

        # Between populated bins that are not neighbours nothing was seen: go back to the camera.
        gaps = np.flatnonzero(np.diff(populated) > 1) + 1
        vx = np.insert(vx, gaps, px)
        vy = np.insert(vy, gaps, py)
        vx = np.concatenate(([px], vx))
        vy = np.concatenate(([py], vy))

        # cv2 puts pixel (col, row)'s centre at integer coordinates; cell centres are at +0.5.
        col = (vx - self.origin_xy[0]) / res - 0.5
        row = (vy - self.origin_xy[1]) / res - 0.5
        # Clipping keeps the fixed-point vertices inside int32 for a camera far off the map; the
        # polygon is then only a few metres across and misses the map either way.
        scale = 1 << _POLY_SHIFT
        cr = np.clip(np.stack([col, row], axis=1), -_FAR_CELLS, _FAR_CELLS)
        pts = np.round(cr * scale).astype(np.int32)
        cv2.fillPoly(self._seen, [pts], 1, lineType=cv2.LINE_8, shift=_POLY_SHIFT)
        # The filled cells lie within the vertices' box (one cell of slack for the rounding);
        # the seen cells there, old or new, are all known.
        h, w = self._shape
        lo = np.floor(pts.min(axis=0) / scale).astype(np.int64) - 1
        hi = np.ceil(pts.max(axis=0) / scale).astype(np.int64) + 2
        c0, r0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        c1, r1 = min(int(hi[0]), w), min(int(hi[1]), h)
        if r0 < r1 and c0 < c1:
            seen = self._seen[r0:r1, c0:c1]
            rows = np.flatnonzero(seen.any(axis=1))
            if rows.size:
                cols = np.flatnonzero(seen.any(axis=0))
                self._grow_known(rows[[0, -1]] + r0, cols[[0, -1]] + c0)


def _finite_pose(*values: float) -> tuple[float, ...]:
    """The values as floats; a NaN or infinite pose would silently corrupt the map."""
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"pose values must be finite, got {out}")
    return out
