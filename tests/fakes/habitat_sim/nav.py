"""habitat_sim.nav of the test double: NavMeshSettings, the shortest-path records, PathFinder.

PathFinder follows habitat-sim 0.3.3's (esp/nav/PathFinder.cpp) on a grid navmesh:

- ``snap_point(point, island_index=-1)``: the nearest navmesh point inside Detour's search box,
  +-2 m in x and z and +-4 m in y around the point (``projectToPoly``'s ``polyPickExt``), else
  NaNs; ``is_navigable(pt, max_y_delta=0.5)``: the snapped point within 1 cm in (x, z) and
  max_y_delta in y.
- ``try_step`` / ``try_step_no_sliding(start, end)``: start when either end does not snap or
  they are on different islands; else the move along the navmesh, stopped at its edge (to
  2.5 mm), or with sliding, continued along the edge it hit (the grid's edges are
  axis-aligned: the rest of the move's component along that edge).
- ``get_topdown_view(meters_per_pixel, height, eps=0.5)``: is_navigable at
  (min_x + c * mpp, height, min_z + r * mpp) for int(span / mpp) rows and columns.
- ``find_path``: the geodesic of habitat_sim._geodesic (its accuracy is documented there),
  ends on other islands ignored. Unlike the real one, ``points`` holds only the start and the
  end it sees in a straight line, and ``closest_end_point_index`` is -1 when the shortest path
  bends (the field does not say which end it reaches).
- islands: the 8-connected navmesh components of each floor, numbered floor by floor; no
  stairs, so floors never connect. ``get_bounds()``: the navmesh's extent.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Any

import numpy as np

from habitat_sim import _geodesic
from habitat_sim._floors import Floor
from habitat_sim._records import Record, _defaults

_SEARCH_XZ_M, _SEARCH_Y_M = 2.0, 4.0  # Detour's findNearestPoly half extents in habitat-sim
_FIELDS: OrderedDict[tuple, np.ndarray] = OrderedDict()  # distance fields, across simulators
_MAX_FIELDS = 64
_NAVMESH_DEFAULTS = {
    "cell_size": 0.05, "cell_height": 0.2, "agent_height": 1.5, "agent_radius": 0.1,
    "agent_max_climb": 0.2, "agent_max_slope": 45.0, "region_min_size": 20.0,
    "region_merge_size": 20.0, "edge_max_len": 12.0, "edge_max_error": 1.3,
    "verts_per_poly": 6.0, "detail_sample_dist": 6.0, "detail_sample_max_error": 1.0,
    "filter_low_hanging_obstacles": True, "filter_ledge_spans": True,
    "filter_walkable_low_height_spans": True, "include_static_objects": False,
}  # fmt: skip


class NavMeshSettings(Record):
    """Recast's settings (the double builds its grid navmesh from agent_radius only)."""

    __slots__ = tuple(_NAVMESH_DEFAULTS)

    def __init__(self) -> None:
        self.set_defaults()

    def set_defaults(self) -> None:
        _defaults(self, _NAVMESH_DEFAULTS)

    def __eq__(self, other: object) -> bool:
        """Equal when every parameter is within 1e-5 (as the real operator==)."""
        if not isinstance(other, NavMeshSettings):
            return NotImplemented
        return all(abs(getattr(self, k) - getattr(other, k)) < 1e-5 for k in _NAVMESH_DEFAULTS)

    __hash__ = None  # type: ignore[assignment]

    def _copy(self) -> NavMeshSettings:
        out = NavMeshSettings()
        _defaults(out, {k: getattr(self, k) for k in _NAVMESH_DEFAULTS})
        return out


class ShortestPath(Record):
    __slots__ = ("geodesic_distance", "points", "requested_end", "requested_start")

    def __init__(self) -> None:
        _defaults(self, {"requested_start": None, "requested_end": None, "points": list})
        self.geodesic_distance = math.inf


class MultiGoalShortestPath(Record):
    __slots__ = (
        "closest_end_point_index", "geodesic_distance", "points", "requested_ends",
        "requested_start",
    )  # fmt: skip

    def __init__(self) -> None:
        _defaults(self, {"requested_start": None, "requested_ends": list, "points": list})
        self.geodesic_distance, self.closest_end_point_index = math.inf, -1


class _Snap:
    """A snapped point: its floor index, island (global index), (x, z) and height."""

    def __init__(self, floor: int, island: int, xz: np.ndarray, y: float) -> None:
        self.floor, self.island, self.xz, self.y = floor, island, xz, y

    def point(self) -> np.ndarray:
        return np.array([self.xz[0], self.y, self.xz[1]], dtype=np.float32)


class PathFinder(Record):
    __slots__ = ("_floors", "_rng", "_settings")

    def __init__(self) -> None:
        self._floors: list[Floor] = []
        self._settings: NavMeshSettings | None = None
        self._rng = np.random.default_rng(0)

    def _load(self, floors: list[Floor], settings: NavMeshSettings) -> None:
        for f in floors:
            f.fit(settings.agent_radius)
        self._floors, self._settings = floors, settings._copy()

    # -- islands -------------------------------------------------------------------------------

    def _island_base(self, floor: int) -> int:
        return sum(f.num_islands for f in self._floors[:floor])

    def _island_of(self, island_index: int) -> tuple[int, int]:
        """(floor index, label) of a global island index."""
        base = 0
        for i, f in enumerate(self._floors):
            if island_index < base + f.num_islands:
                return i, island_index - base + 1
            base += f.num_islands
        raise ValueError(f"{island_index} not a valid index for this island system.")

    @property
    def is_loaded(self) -> bool:
        return self._settings is not None

    @property
    def nav_mesh_settings(self) -> NavMeshSettings | None:
        return None if self._settings is None else self._settings._copy()

    @property
    def num_islands(self) -> int:
        return self._island_base(len(self._floors))

    def island_area(self, island_index: int = -1) -> float:
        if island_index == -1:
            return sum(float(f.navigable.sum()) * f.res**2 for f in self._floors)
        fi, label = self._island_of(island_index)
        f = self._floors[fi]
        return float((f.labels == label).sum()) * f.res**2

    @property
    def navigable_area(self) -> float:
        return self.island_area(-1)

    def get_island(self, point: Any) -> int:
        s = self._snap(point)
        return -1 if s is None else s.island

    # -- points --------------------------------------------------------------------------------

    def _snap(self, point: Any, island_index: int = -1) -> _Snap | None:
        x, y, z = (float(v) for v in np.asarray(point, dtype=np.float64).reshape(3))
        want = self._island_of(island_index) if island_index != -1 else None
        best: tuple[float, _Snap] | None = None
        for i, f in enumerate(self._floors):
            dy = f.height - y
            if abs(dy) > _SEARCH_Y_M or (want is not None and want[0] != i):
                continue
            hit = f.nearest_on(x, z, _SEARCH_XZ_M, want[1] if want else None)
            if hit is None:
                continue
            d2 = hit[0] + dy * dy
            if best is None or d2 < best[0]:
                island = self._island_base(i) + hit[2] - 1
                best = (d2, _Snap(i, island, hit[1], f.height))
        return None if best is None else best[1]

    def snap_point(self, point: Any, island_index: int = -1) -> np.ndarray:
        s = self._snap(point, island_index)
        return np.full(3, np.nan, np.float32) if s is None else s.point()

    def is_navigable(self, pt: Any, max_y_delta: float = 0.5) -> bool:
        s = self._snap(pt)
        if s is None:
            return False
        p = np.asarray(pt, dtype=np.float64).reshape(3)
        return abs(s.y - p[1]) <= max_y_delta and math.hypot(*(s.xz - p[[0, 2]])) <= 1e-2

    def get_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for f in self._floors:
            rows, cols = np.nonzero(f.navigable)
            if rows.size == 0:
                continue
            (x0, z1), (x1, z0) = (
                f.xz(np.array([rows.min(), cols.min()])),
                f.xz(np.array([rows.max() + 1, cols.max() + 1])),
            )
            lo = np.minimum(lo, [x0, f.height, z0])
            hi = np.maximum(hi, [x1, f.height, z1])
        return lo.astype(np.float32), hi.astype(np.float32)

    def get_topdown_view(
        self, meters_per_pixel: float, height: float, eps: float = 0.5
    ) -> np.ndarray:
        lo, hi = (b.astype(np.float64) for b in self.get_bounds())
        cols = int((hi[0] - lo[0]) / meters_per_pixel)
        rows = int((hi[2] - lo[2]) / meters_per_pixel)
        out = np.zeros((rows, cols), bool)
        near = [f for f in self._floors if abs(f.height - height) <= _SEARCH_Y_M]
        if not near:
            return out
        # Floors lie more than 2 * eps apart, so the one nearest in height decides each sample.
        f = min(near, key=lambda f: abs(f.height - height))
        if abs(f.height - height) > eps:
            return out
        xs = lo[0] + meters_per_pixel * np.arange(cols)
        zs = lo[2] + meters_per_pixel * np.arange(rows)
        r = np.floor((-zs - f.origin[1]) / f.res).astype(int)
        c = np.floor((xs - f.origin[0]) / f.res).astype(int)
        h, w = f.navigable.shape
        rv, cv = (r >= 0) & (r < h), (c >= 0) & (c < w)
        sub = f.navigable[np.clip(r, 0, h - 1)[:, None], np.clip(c, 0, w - 1)[None, :]]
        return sub & rv[:, None] & cv[None, :]

    def seed(self, new_seed: int) -> None:
        self._rng = np.random.default_rng(new_seed)

    def get_random_navigable_point(self, max_tries: int = 10, island_index: int = -1) -> np.ndarray:
        """A navigable cell's centre, uniform over the island's (or the navmesh's) area."""
        masks = [f.navigable for f in self._floors]
        if island_index != -1:
            fi, label = self._island_of(island_index)
            masks = [
                f.labels == label if i == fi else np.zeros_like(f.navigable)
                for i, f in enumerate(self._floors)
            ]
        counts = np.array([int(m.sum()) for m in masks])
        if counts.sum() == 0:
            return np.full(3, np.nan, np.float32)
        k = int(self._rng.integers(int(counts.sum())))
        i = int(np.searchsorted(np.cumsum(counts), k, side="right"))
        rows, cols = np.nonzero(masks[i])
        j = k - int(counts[:i].sum())
        f = self._floors[i]
        x, z = f.xz(np.array([rows[j] + 0.5, cols[j] + 0.5]))
        return np.array([x, f.height, z], np.float32)

    # -- moving --------------------------------------------------------------------------------

    def _walk(self, s: _Snap, b: np.ndarray) -> tuple[np.ndarray, tuple[bool, bool]]:
        """The farthest point towards b (x, z) from s along the straight line on s's island, and
        which grid lines the first blocked sample crossed: (a row change, a column change)."""
        f = self._floors[s.floor]
        label = s.island - self._island_base(s.floor) + 1
        a = s.xz
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / (f.res / 20)))
        last = a
        for k in range(1, n + 1):
            p = a + (b - a) * (k / n)
            if f.label_at(p[0], p[1]) != label:
                ra, rb = (np.floor(f.rc(q[0], q[1])) for q in (last, p))
                return last, (bool(ra[0] != rb[0]), bool(ra[1] != rb[1]))
            last = p
        return b, (False, False)

    def _step(self, start: Any, end: Any, sliding: bool) -> np.ndarray:
        s, e = self._snap(start), self._snap(end)
        if s is None or e is None or s.island != e.island:
            return np.asarray(start, dtype=np.float32).reshape(3).copy()
        target = np.asarray(end, dtype=np.float64).reshape(3)[[0, 2]]
        p, (row_crossed, col_crossed) = self._walk(s, target)
        if sliding and (row_crossed or col_crossed):
            rest = target - p
            # A row change is a wall across z: slide along x; a column change, along z.
            slides = [np.array([rest[0], 0.0])] if row_crossed else []
            slides += [np.array([0.0, rest[1]])] if col_crossed else []
            here = _Snap(s.floor, s.island, p, s.y)
            ends = [self._walk(here, p + d)[0] for d in slides]
            p = max(ends, key=lambda q: float(np.hypot(*(q - s.xz))))
        return np.array([p[0], s.y, p[1]], dtype=np.float32)

    def try_step(self, start: Any, end: Any) -> np.ndarray:
        return self._step(start, end, sliding=True)

    def try_step_no_sliding(self, start: Any, end: Any) -> np.ndarray:
        return self._step(start, end, sliding=False)

    # -- geodesics -----------------------------------------------------------------------------

    def _field(self, fi: int, label: int, goals: list[np.ndarray]) -> np.ndarray:
        f = self._floors[fi]
        mask = f.labels == label
        key = (mask.shape, hash(mask.tobytes()), tuple(tuple(np.round(g, 6)) for g in goals))
        field = _FIELDS.get(key)
        if field is None:
            field = _geodesic.distance_field(mask, goals)
            _FIELDS[key] = field
            while len(_FIELDS) > _MAX_FIELDS:
                _FIELDS.popitem(last=False)
        return field

    def find_path(self, path: MultiGoalShortestPath | ShortestPath) -> bool:
        multi = isinstance(path, MultiGoalShortestPath)
        ends = path.requested_ends if multi else [path.requested_end]
        path.geodesic_distance, path.points = math.inf, []
        s = None if path.requested_start is None else self._snap(path.requested_start)
        if s is None:
            return False
        snapped = [self._snap(e) for e in np.asarray(ends, dtype=np.float64).reshape(-1, 3)]
        on = [(i, e) for i, e in enumerate(snapped) if e is not None and e.island == s.island]
        if not on:
            return False
        f = self._floors[s.floor]
        label = s.island - self._island_base(s.floor) + 1
        mask = f.labels == label
        ps, goals = f.rc(*s.xz), [f.rc(*e.xz) for _, e in on]
        # In cells: the straight line to each end the start sees; the field's paths to any end.
        direct = [
            float(np.hypot(*(g - ps))) if _geodesic.segment_clear(mask, ps, g) else math.inf
            for g in goals
        ]
        k = int(np.argmin(direct))
        around = _geodesic.distance_from(mask, self._field(s.floor, label, goals), ps)
        best = min(direct[k], around)
        if not math.isfinite(best):
            return False
        path.geodesic_distance = best * f.res
        path.points = [s.point(), on[k][1].point()] if direct[k] <= around else [s.point()]
        if multi:
            path.closest_end_point_index = on[k][0] if direct[k] <= around else -1
        return True
