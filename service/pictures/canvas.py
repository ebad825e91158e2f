"""Drawing on a map picture: the world-to-pixel view, the map greys and grid, text and scale bar.

The pieces every picture of a map needs, whatever is drawn on it: ``PictureView`` maps world
metres to pixels (world +y points up), ``map_gray`` paints an occupancy grid in greys with a faint
metric grid, and the text helpers draw ASCII Hershey text (a middle dot becomes a small disc).
Pure numpy + cv2; colours are BGR.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from client.grid import FREE_THRESHOLD, OCCUPIED_THRESHOLD, OccupancyGrid

# Map greys (one channel, so the map is built grey and widened to BGR in one cheap step).
FREE_GRAY = 250
OCCUPIED_GRAY = 40
UNKNOWN_GRAY = 180
CANVAS_GRAY = 255  # no map yet
GRID_LINE_FACTOR = 0.9  # the 1 m grid darkens whatever is under it, so it shows on any cell


TEXT_BGR = (30, 30, 30)

SHIFT = 4  # cv2 fixed-point bits: sub-pixel positions keep anti-aliased lines exact
ONE = 1 << SHIFT
FONT = cv2.FONT_HERSHEY_SIMPLEX
TITLE_SCALE = 0.5
LEGEND_SCALE = 0.4
LABEL_SCALE = 0.38
PAD = 6


@dataclass(frozen=True)
class PictureView:
    """How world metres map onto the picture.

    The map area spans world x in [x_min_m, x_min_m + width_px / pixels_per_m) and y downwards
    from y_max_m; it sits below header_px rows of title and legend.
    """

    x_min_m: float
    y_max_m: float
    pixels_per_m: float
    width_px: int
    map_height_px: int
    header_px: int

    @property
    def height_px(self) -> int:
        return self.header_px + self.map_height_px

    @property
    def y_min_m(self) -> float:
        return self.y_max_m - self.map_height_px / self.pixels_per_m

    @property
    def x_max_m(self) -> float:
        return self.x_min_m + self.width_px / self.pixels_per_m


def world_to_px(view: PictureView, xy: np.ndarray | Sequence[float]) -> np.ndarray:
    """Pixel (u = column, v = row) of world points, as floats in cv2's convention.

    xy: (..., 2) metres. Returns (..., 2); integer values are pixel centres, so
    image[round(v), round(u)] is the pixel holding the point.
    """
    p = np.asarray(xy, dtype=np.float64)
    u = (p[..., 0] - view.x_min_m) * view.pixels_per_m - 0.5
    v = (view.y_max_m - p[..., 1]) * view.pixels_per_m - 0.5 + view.header_px
    return np.stack([u, v], axis=-1)


# --- text -------------------------------------------------------------------------------------

_DOT = "\u00b7"
_ASCII = {"\u2013": "-", "\u2014": "-", "\u2026": "...", "\u00d7": "x", "\u00b0": " deg"}


def _segments(text: str) -> list[str]:
    """Text split at middle dots (drawn as discs: Hershey fonts have no such glyph)."""
    clean = "".join(ch if ord(ch) < 128 or ch == _DOT else _ASCII.get(ch, "?") for ch in text)
    return clean.split(_DOT)


def text_width(text: str, scale: float) -> int:
    segs = _segments(text)
    dot_w = round(12 * scale / 0.5)
    return sum(cv2.getTextSize(s, FONT, scale, 1)[0][0] for s in segs) + dot_w * (len(segs) - 1)


def put_text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, color) -> int:
    """Draw text with its baseline at org; returns the x just past it."""
    x, y = org
    dot_w = round(12 * scale / 0.5)
    segs = _segments(text)
    for k, seg in enumerate(segs):
        if seg:
            cv2.putText(img, seg, (x, y), FONT, scale, color, 1, cv2.LINE_AA)
            x += cv2.getTextSize(seg, FONT, scale, 1)[0][0]
        if k < len(segs) - 1:
            soft_dot(img, x + dot_w / 2, y - 5 * scale / 0.5, 1.8 * scale / 0.5, color)
            x += dot_w
    return x


def soft_dot(img: np.ndarray, cx: float, cy: float, r: float, color) -> None:
    """A small round dot: cv2's anti-aliased circles of 1-2 px radius come out star-shaped."""
    x0, y0 = max(math.floor(cx - r - 1), 0), max(math.floor(cy - r - 1), 0)
    x1, y1 = min(math.ceil(cx + r + 2), img.shape[1]), min(math.ceil(cy + r + 2), img.shape[0])
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    cover = np.clip(r + 0.5 - np.hypot(xx - cx, yy - cy), 0.0, 1.0)[..., None]
    patch = img[y0:y1, x0:x1].astype(np.float32)
    img[y0:y1, x0:x1] = (patch * (1 - cover) + np.float32(color) * cover).astype(np.uint8)


def fit_text(text: str, scale: float, width: int) -> str:
    """Text cut with '...' so it fits in width pixels."""
    if text_width(text, scale) <= width:
        return text
    while text and text_width(text + "...", scale) > width:
        text = text[:-1]
    return text + "..."


def fixed_point(uv: np.ndarray) -> tuple[int, int]:
    """A pixel position in cv2's fixed point."""
    return (round(float(uv[0]) * ONE), round(float(uv[1]) * ONE))


def cell_grays(cells: np.ndarray) -> np.ndarray:
    """int8 occupancy cells -> uint8 greys: free light, occupied dark, unknown (and the values
    in between) mid-grey."""
    lut = np.full(256, UNKNOWN_GRAY, np.uint8)  # -1 reads as 255 through the uint8 view
    lut[: FREE_THRESHOLD + 1] = FREE_GRAY
    lut[OCCUPIED_THRESHOLD:101] = OCCUPIED_GRAY
    return lut[cells.view(np.uint8)]


def map_gray(grid: OccupancyGrid | None, view: PictureView) -> np.ndarray:
    """(map_height_px, width_px) uint8 map area: greys for free / occupied / unknown."""
    out = np.full(
        (view.map_height_px, view.width_px),
        CANVAS_GRAY if grid is None else UNKNOWN_GRAY,
        np.uint8,
    )
    if grid is not None:
        cells = cell_grays(grid.data)
        h, w = grid.shape
        res, (ox, oy) = grid.resolution_m, grid.origin_xy
        ppm = view.pixels_per_m
        # Nearest neighbour: each pixel takes the cell under its centre.
        xs = view.x_min_m + (np.arange(view.width_px) + 0.5) / ppm
        ys = view.y_max_m - (np.arange(view.map_height_px) + 0.5) / ppm
        cols = np.floor((xs - ox) / res).astype(np.int64)
        rows = np.floor((ys - oy) / res).astype(np.int64)
        cu = np.nonzero((cols >= 0) & (cols < w))[0]
        rv = np.nonzero((rows >= 0) & (rows < h))[0]
        if cu.size and rv.size:
            # Both index runs are contiguous, so the map lands in one rectangle.
            block = cells.take(rows[rv], axis=0).take(cols[cu], axis=1)
            out[rv[0] : rv[-1] + 1, cu[0] : cu[-1] + 1] = block
    darken_grid_lines(out, view)
    return out


def grid_step_m(ppm: float) -> float:
    """Spacing of the faint grid: 1 m unless that would crowd the picture, then the smallest
    of 2, 5, 10, 20, 50, 100 ... m at least 14 pixels apart (so at most width / 14 lines)."""
    if ppm * 1.0 >= 14:
        return 1.0
    exponent = math.floor(math.log10(14.0 / ppm))
    for mantissa in (1.0, 2.0, 5.0, 10.0):
        step = mantissa * 10.0**exponent
        if step * ppm >= 14 and step >= 1.0:
            return step
    return 10.0 ** (exponent + 1)


def darken_grid_lines(gray: np.ndarray, view: PictureView) -> None:
    """Darken the metric grid's lines; the work is bounded by the picture's pixels."""
    step = grid_step_m(view.pixels_per_m)
    ppm = view.pixels_per_m
    k = np.arange(math.ceil(view.x_min_m / step), math.floor(view.x_max_m / step) + 1)
    cols = np.floor((k * step - view.x_min_m) * ppm).astype(np.int64)
    k = np.arange(math.ceil(view.y_min_m / step), math.floor(view.y_max_m / step) + 1)
    rows = np.floor((view.y_max_m - k * step) * ppm).astype(np.int64)
    cols = np.unique(cols[(cols >= 0) & (cols < gray.shape[1])])
    rows = np.unique(rows[(rows >= 0) & (rows < gray.shape[0])])
    if cols.size:
        gray[:, cols] = (gray[:, cols] * GRID_LINE_FACTOR).astype(np.uint8)
    if rows.size:
        gray[rows, :] = (gray[rows, :] * GRID_LINE_FACTOR).astype(np.uint8)


def draw_map_border(img: np.ndarray, grid: OccupancyGrid, view: PictureView) -> None:
    """Outline the map's extent when the picture reaches beyond it."""
    h, w = grid.shape
    ox, oy = grid.origin_xy
    x1, y1 = ox + w * grid.resolution_m, oy + h * grid.resolution_m
    if (ox, oy, x1, y1) == (view.x_min_m, view.y_min_m, view.x_max_m, view.y_max_m):
        return
    a = world_to_px(view, (ox, y1)) + 0.5
    b = world_to_px(view, (x1, oy)) - 0.5
    cv2.rectangle(img, fixed_point(a), fixed_point(b), (120, 120, 120), 1, cv2.LINE_AA, SHIFT)


def draw_scale_bar(img: np.ndarray, view: PictureView) -> None:
    step = grid_step_m(view.pixels_per_m)
    length = step * view.pixels_per_m
    label = f"{step:g} m"
    tw, th = cv2.getTextSize(label, FONT, LEGEND_SCALE, 1)[0]
    x0 = PAD + 4
    y0 = view.height_px - PAD - 4
    box_w = max(round(length), tw) + 8
    if box_w + x0 > view.width_px or th + 14 > view.map_height_px:
        return
    cv2.rectangle(img, (x0 - 4, y0 - th - 14), (x0 + box_w - 4, y0 + 5), (255, 255, 255), -1)
    x1 = x0 + round(length)
    cv2.line(img, (x0, y0), (x1, y0), TEXT_BGR, 2)
    cv2.line(img, (x0, y0 - 4), (x0, y0 + 2), TEXT_BGR, 1)
    cv2.line(img, (x1, y0 - 4), (x1, y0 + 2), TEXT_BGR, 1)
    cv2.putText(img, label, (x0, y0 - 7), FONT, LEGEND_SCALE, TEXT_BGR, 1, cv2.LINE_AA)
