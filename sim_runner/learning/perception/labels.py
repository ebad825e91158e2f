"""Labels of a rendered frame from the simulator: which furniture kind each pixel shows, and
per cell of the trunk's output grid the share of each kind and the depth.

The renderer's semantic image names only the target categories. Every piece of furniture has a
kind (sim_runner.embedded.looks.KINDS), so the frame is rendered from a copy of the house whose
semantic grid holds the kind of every object's cells: the same rays, the same colours and
depths, and a semantic image of kinds (kind_house). Nothing here reads room types.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sim_runner.embedded.house import House
from sim_runner.embedded.looks import KINDS

#: Halvings of the ResNet-18 trunk (conv1, maxpool, layer2, layer3, layer4), each rounding up.
_TRUNK_HALVINGS = 5


def trunk_grid(input_size: int) -> tuple[int, int]:
    """(h, w) cells of the trunk's output for a square input of input_size pixels (3 at 96)."""
    side = int(input_size)
    for _ in range(_TRUNK_HALVINGS):
        side = math.ceil(side / 2)
    return (side, side)


def kind_house(house: House, kinds: tuple[str, ...] = KINDS) -> House:
    """A copy of house whose semantic grid holds each object's kind (its index in kinds) on
    its cells, -1 elsewhere; rendering it gives the house's own RGB and depth."""
    lookup = np.array([kinds.index(o.kind) for o in house.objects] + [-1], np.int16)
    ids = np.asarray(house.instance)
    if len(house.objects) and ids.max() >= len(house.objects):
        raise ValueError("the house's instance grid names an object it does not hold")
    grid = np.where(ids >= 0, lookup[ids], -1).astype(np.int16)
    # render_cache=None: the copy builds its own tables (those hold the semantic grid).
    return dataclasses.replace(house, semantic=grid, render_cache=None)


def _edges(size: int, cells: int) -> np.ndarray:
    return np.round(np.linspace(0, size, cells + 1)).astype(int)


def kind_shares(kind_image: np.ndarray, grid: tuple[int, int], n_kinds: int) -> np.ndarray:
    """(n_kinds, gh, gw) float32: the share of each grid cell's pixels that each kind covers.

    kind_image: (H, W) kind indices, -1 for no furniture. The image is cut into gh x gw cells
    at rounded, even spacing (the trunk's output cells over the resized input).
    """
    h, w = kind_image.shape
    gh, gw = grid
    rows, cols = _edges(h, gh), _edges(w, gw)
    out = np.zeros((n_kinds, gh, gw), np.float32)
    for i in range(gh):
        for j in range(gw):
            cell = kind_image[rows[i] : rows[i + 1], cols[j] : cols[j + 1]]
            counts = np.bincount(cell.ravel().astype(np.int64) + 1, minlength=n_kinds + 1)
            out[:, i, j] = counts[1 : n_kinds + 1] / max(cell.size, 1)
    return out


def cell_depth(depth: np.ndarray, grid: tuple[int, int], max_range_m: float) -> np.ndarray:
    """(gh, gw) float32 mean z-depth (m) of each cell; pixels with no return count as
    max_range_m."""
    h, w = depth.shape
    gh, gw = grid
    rows, cols = _edges(h, gh), _edges(w, gw)
    d = np.where(depth > 0, depth, max_range_m).astype(np.float32)
    out = np.zeros((gh, gw), np.float32)
    for i in range(gh):
        for j in range(gw):
            out[i, j] = d[rows[i] : rows[i + 1], cols[j] : cols[j + 1]].mean()
    return out
