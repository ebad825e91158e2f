"""The test double's own geodesic distances: shortest paths on a floor's navigable cells.

Independent of the project's planner (service.planning): nothing of it is imported here, so
the adapter's geodesic checks compare two separate computations.

Method: multi-source Bellman-Ford relaxation over the navigable cells, each cell linked to the
cells at the 32 offsets (dr, dc) with max(|dr|, |dc|) <= 3 and gcd(|dr|, |dc|) = 1, at the exact
length res * hypot(dr, dc); a move is allowed only when every cell its straight segment
(centre to centre) crosses is navigable (checked at 1/32-cell steps). A query point s and a
goal point e are joined to the navigable cell centres within two cells that they see in a
straight line (same check).

Accuracy: every distance is the length of a path that lies in the navigable cells, so it is
never shorter than the true shortest path there. In open space a straight line at any angle
is followed by two neighbouring lattice directions at most 18.4 degrees apart, so a distance is
at most 1 / cos(9.2 degrees) - 1 = 1.3 % longer than the straight line; corners add up to about
half a cell each. The PathFinder returns the straight-line distance instead whenever s sees e.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

REACH = 3  # the offsets' max(|dr|, |dc|)
_SAMPLES_PER_CELL = 32
_WINDOW = 2  # cells around a query or goal point joined to it


def directions(reach: int = REACH) -> list[tuple[int, int]]:
    """The (dr, dc) moves: coprime offsets with max(|dr|, |dc|) <= reach."""
    return [
        (dr, dc)
        for dr in range(-reach, reach + 1)
        for dc in range(-reach, reach + 1)
        if (dr, dc) != (0, 0) and math.gcd(abs(dr), abs(dc)) == 1
    ]


def swept(dr: int, dc: int) -> set[tuple[int, int]]:
    """Cell offsets the segment from cell (0, 0)'s centre to cell (dr, dc)'s centre crosses.

    Sampled at t = (k + 0.5) / N: never at an exact cell corner, so a diagonal segment through a
    corner shared by two navigable cells passes."""
    n = _SAMPLES_PER_CELL * max(abs(dr), abs(dc), 1)
    t = (np.arange(n) + 0.5) / n
    rows = np.floor(0.5 + t * dr).astype(int)
    cols = np.floor(0.5 + t * dc).astype(int)
    return {(0, 0), (dr, dc), *zip(rows.tolist(), cols.tolist(), strict=True)}


def shift(a: np.ndarray, dr: int, dc: int, fill: object) -> np.ndarray:
    """b with b[r, c] = a[r - dr, c - dc] (fill where that is outside a)."""
    h, w = a.shape
    b = np.full_like(a, fill)
    b[max(dr, 0) : h + min(dr, 0), max(dc, 0) : w + min(dc, 0)] = a[
        max(-dr, 0) : h + min(-dr, 0), max(-dc, 0) : w + min(-dc, 0)
    ]
    return b


def _moves(navigable: np.ndarray) -> list[tuple[int, int, float, np.ndarray]]:
    """(dr, dc, length in cells, allowed[r, c]: the move from (r, c) stays navigable)."""
    out = []
    for dr, dc in directions():
        allowed = navigable.copy()
        for orow, ocol in swept(dr, dc):
            allowed &= shift(navigable, -orow, -ocol, False)
        out.append((dr, dc, math.hypot(dr, dc), allowed))
    return out


def segment_clear(navigable: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the segment a -> b (continuous (row, col), cell (i, j) spans [i, i+1) x [j, j+1))
    stays in navigable cells, checked at 1/32-cell steps."""
    n = max(2, math.ceil(float(np.max(np.abs(b - a))) * _SAMPLES_PER_CELL) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    cells = np.floor(a + t * (b - a)).astype(int)
    h, w = navigable.shape
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
    return bool(inside.all() and navigable[cells[:, 0], cells[:, 1]].all())


def joined_cells(navigable: np.ndarray, p: np.ndarray) -> list[tuple[int, int, float]]:
    """(row, col, distance in cells) of the navigable cell centres within _WINDOW cells of the
    continuous point p that p sees in a straight line."""
    r0, c0 = (math.floor(float(v)) for v in p)
    h, w = navigable.shape
    out = []
    for r in range(max(r0 - _WINDOW, 0), min(r0 + _WINDOW + 1, h)):
        for c in range(max(c0 - _WINDOW, 0), min(c0 + _WINDOW + 1, w)):
            centre = np.array([r + 0.5, c + 0.5])
            if navigable[r, c] and segment_clear(navigable, p, centre):
                out.append((r, c, float(np.hypot(*(centre - p)))))
    return out


def distance_field(navigable: np.ndarray, goals: Iterable[np.ndarray]) -> np.ndarray:
    """(H, W) float64: path length in cells from each cell centre to the nearest goal point
    (continuous (row, col)); inf where none is reachable."""
    dist = np.full(navigable.shape, np.inf)
    for g in goals:
        for r, c, d in joined_cells(navigable, np.asarray(g, dtype=np.float64)):
            dist[r, c] = min(dist[r, c], d)
    moves = _moves(navigable)
    for _ in range(navigable.size):
        changed = False
        for dr, dc, length, allowed in moves:
            cand = shift(np.where(allowed, dist, np.inf), dr, dc, np.inf) + length
            better = cand < dist - 1e-9
            if better.any():
                dist[better] = cand[better]
                changed = True
        if not changed:
            break
    return dist


def distance_from(navigable: np.ndarray, field: np.ndarray, p: np.ndarray) -> float:
    """Path length in cells from the continuous point p to the field's goals (inf if none)."""
    joined = joined_cells(navigable, np.asarray(p, dtype=np.float64))
    return min((field[r, c] + d for r, c, d in joined), default=math.inf)
