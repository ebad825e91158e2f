"""Geodesic distance fields by fast marching (scikit-fmm) and their sub-cell sampling.

Points are continuous (row, col) in the grid frame: cell (i, j) spans [i, i+1) x [j, j+1) and
its value is the distance at its centre (i + 0.5, j + 0.5).
"""

from __future__ import annotations

import math

import numpy as np
import skfmm

# Each source starts as a small disk whose signed distance is written exactly; FMM then
# marches out from the disk's rim. skfmm re-derives the rim from phi by linear interpolation
# along the axes, which is off on a tightly curved rim, so a wider disk is more accurate
# (open space, 1 m at 5 cm cells: about 3% error at radius 0.75 cell, about 1% at 2 cells).
# The disk must not reach over an obstacle, so it only grows where the source has room.
_R0_MIN = 0.75  # cells; large enough that the source's own cell centre is inside the disk
_R0_MAX = 2.0  # cells
_WINDOW = 4  # cells around a source in which phi is written and clearance is looked for


def _source_radius(traversible: np.ndarray, sources: np.ndarray) -> float:
    """The disk radius, in cells, shared by all sources: wide unless a source is near a wall."""
    h, w = traversible.shape
    radius = _R0_MAX
    for r, c in sources:
        i0, j0 = max(math.floor(r) - _WINDOW, 0), max(math.floor(c) - _WINDOW, 0)
        i1, j1 = min(math.floor(r) + _WINDOW + 1, h), min(math.floor(c) + _WINDOW + 1, w)
        bi, bj = np.nonzero(~traversible[i0:i1, j0:j1])
        if bi.size:
            # Keep one clear cell beyond the rim, so that the cells skfmm reads the rim from
            # are all traversible and the disk never spans a wall.
            clearance = np.hypot(bi + i0 + 0.5 - r, bj + j0 + 0.5 - c).min()
            radius = min(radius, max(clearance - 1.0, _R0_MIN))
    return radius


def distance_field(
    traversible: np.ndarray,
    sources_rc: np.ndarray,
    resolution_m: float,
    max_distance_m: float | None = None,
) -> np.ndarray:
    """(H, W) float64 geodesic distance in metres from the nearest source over traversible cells.

    traversible: (H, W) bool. sources_rc: (K, 2) continuous (row, col) points; a source off
    the grid or on a non-traversible cell is ignored. Cells that are not traversible,
    unreachable, or farther than max_distance_m (metres) are +inf; with max_distance_m the march
    stops there and only the box within reach is marched, so the cost scales with the band, not
    the grid. One skfmm.distance call.
    """
    traversible = np.asarray(traversible, dtype=bool)
    sources = np.asarray(sources_rc, dtype=np.float64).reshape(-1, 2)
    h, w = traversible.shape
    on_grid = (
        (sources[:, 0] >= 0) & (sources[:, 0] < h) & (sources[:, 1] >= 0) & (sources[:, 1] < w)
    )
    sources = sources[on_grid]
    sources = sources[traversible[sources[:, 0].astype(np.intp), sources[:, 1].astype(np.intp)]]
    if sources.shape[0] == 0:
        return np.full((h, w), np.inf)
    if max_distance_m is None:
        return _march(traversible, sources, resolution_m, None)

    # A geodesic is never shorter than the straight line, so nothing outside this box is
    # within reach: march only the box.
    reach = math.ceil(max_distance_m / resolution_m) + 2
    i0, j0 = np.maximum(np.floor(sources.min(axis=0)).astype(int) - reach, 0)
    i1, j1 = np.minimum(np.floor(sources.max(axis=0)).astype(int) + reach + 1, (h, w))
    if (i1 - i0) * (j1 - j0) == h * w:
        return _march(traversible, sources, resolution_m, max_distance_m)
    field = np.full((h, w), np.inf)
    field[i0:i1, j0:j1] = _march(
        traversible[i0:i1, j0:j1], sources - (i0, j0), resolution_m, max_distance_m
    )
    return field


def _march(
    traversible: np.ndarray, sources: np.ndarray, resolution_m: float, max_distance_m: float | None
) -> np.ndarray:
    """distance_field's work on sources that all lie on traversible cells."""
    h, w = traversible.shape
    r0 = _source_radius(traversible, sources)
    phi = np.ones((h, w))
    inside = 0  # traversible cells inside a source disk, counted once per disk
    for r, c in sources:
        i0, j0 = max(math.floor(r) - _WINDOW, 0), max(math.floor(c) - _WINDOW, 0)
        i1, j1 = min(math.floor(r) + _WINDOW + 1, h), min(math.floor(c) + _WINDOW + 1, w)
        rows = np.arange(i0, i1)[:, None] + 0.5
        cols = np.arange(j0, j1)[None, :] + 0.5
        window = phi[i0:i1, j0:j1]
        np.minimum(window, np.hypot(rows - r, cols - c) - r0, out=window)
        inside += np.count_nonzero((window < 0) & traversible[i0:i1, j0:j1])
    if inside >= np.count_nonzero(traversible) and not (phi[traversible] > 0).any():
        # Every reachable cell lies inside a disk (a tiny map): there is nothing to march, and
        # inside a disk the straight-line distance is the geodesic one.
        field = np.where(traversible, np.maximum(phi + r0, 0.0) * resolution_m, np.inf)
    else:
        narrow = 0.0
        if max_distance_m is not None:
            # The march measures from the rim, r0 cells out; one more cell keeps the band's
            # edge outside the cut so that cells just inside it are exact.
            narrow = max(max_distance_m / resolution_m - r0 + 1.0, 1.0)
        try:
            d = skfmm.distance(np.ma.MaskedArray(phi, mask=~traversible), dx=1.0, narrow=narrow)
        except ValueError as exc:
            if "zero contour" not in str(exc):
                raise
            # No traversible cell inside a disk borders one outside it: every source sits in a
            # pocket its disk covers (a one-cell sliver of free space). Nothing beyond is
            # reachable; inside, the straight line is the geodesic.
            inside_disks = traversible & (phi <= 0)
            field = np.where(inside_disks, np.maximum(phi + r0, 0.0) * resolution_m, np.inf)
            if max_distance_m is not None:
                field[field > max_distance_m] = np.inf
            return field
        # skfmm's result is a fresh array: shift, scale and clip it in place.
        field = np.asarray(d.data if isinstance(d, np.ma.MaskedArray) else d)
        field += r0
        field *= resolution_m
        np.maximum(field, 0.0, out=field)
        if isinstance(d, np.ma.MaskedArray) and d.mask is not np.ma.nomask:
            field[d.mask] = np.inf
        if _clipped(sources, r0, h, w):
            # A disk cut by the grid's edge has a rim on one side only, and skfmm measures
            # the cells inside it from that rim. Inside a disk (clear of walls by
            # _source_radius, and convex where the grid cuts it) the straight line is the
            # geodesic: take it there.
            inside_disks = traversible & (phi < 0)
            field[inside_disks] = (phi[inside_disks] + r0) * resolution_m
    if max_distance_m is not None:
        field[field > max_distance_m] = np.inf
    return field


def _clipped(sources: np.ndarray, r0: float, h: int, w: int) -> bool:
    """Whether any source's disk of radius r0 (cells) reaches past the grid's edge."""
    r, c = sources[:, 0], sources[:, 1]
    return bool(((r - r0 < 0) | (r + r0 > h) | (c - r0 < 0) | (c + r0 > w)).any())


def sample_field(field: np.ndarray, point_rc: tuple[float, float]) -> float:
    """The field at a continuous (row, col) point: bilinear between the 4 nearest cell centres.

    Falls back to the value of the cell holding the point when one of the 4 is inf or off the
    grid (next to an obstacle); +inf for a point off the grid. Same units as the field.
    """
    r, c = point_rc
    h, w = field.shape
    if not (0.0 <= r < h and 0.0 <= c < w):
        return math.inf
    y, x = r - 0.5, c - 0.5
    i, j = math.floor(y), math.floor(x)
    if 0 <= i < h - 1 and 0 <= j < w - 1:
        f00, f01 = field[i, j], field[i, j + 1]
        f10, f11 = field[i + 1, j], field[i + 1, j + 1]
        if math.isfinite(f00 + f01 + f10 + f11):
            fy, fx = y - i, x - j
            top = f00 * (1.0 - fx) + f01 * fx
            bottom = f10 * (1.0 - fx) + f11 * fx
            return float(top * (1.0 - fy) + bottom * fy)
    return float(field[math.floor(r), math.floor(c)])
