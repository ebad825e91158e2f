"""A detections file checked before anything uses it, and its masks decoded without trusting it.

A detections file comes from the user; every way it can be wrong is a DetectionsError that
names the file and says what is wrong, so ``videos ingest`` skips that video and goes on:

- **The file.** Larger than the size limit (``--max-detections-mb``, default 64 MB: a JSON file
  takes about ten times its size in memory), not UTF-8, not JSON, nested deeper than the
  parser allows, or holding a number too long to be one (more than 4300 digits).
- **The values.** Ids that are not whole numbers (``true`` is not a category id), scores and
  coordinates that are not finite numbers, frame numbers beyond any video (2**31 frames), boxes
  beyond any frame (a coordinate past 10**9 pixels).
- **The masks.** A polygon is a list of at least three (x, y) pairs of finite numbers; it is
  clipped to the frame (Sutherland-Hodgman, exact for the frame's rectangle) before
  pycocotools rasterises it, and refused when its outline would cost pycocotools more than
  MAX_OUTLINE_POINTS points. An RLE mask is decoded here (numpy), not by pycocotools, whose
  decoder writes past its buffer when the counts do not add up to the frame: the counts
  must be non-negative and sum to height x width, and its size must be the frame's.
"""

from __future__ import annotations

import json
import math
import reprlib
from pathlib import Path
from typing import Any

import numpy as np

#: The largest detections file read, in MB, unless the caller says otherwise.
DEFAULT_MAX_FILE_MB = 64.0
#: A frame number or image id at or past this names no frame of any video.
MAX_FRAME = 2**31 - 1
#: A box coordinate or size beyond this (pixels) is outside any frame.
MAX_COORDINATE = 1e9
#: The most points pycocotools may lay along a mask's clipped outline (5 per pixel of edge).
MAX_OUTLINE_POINTS = 8_000_000
#: The longest run of digits read as a frame number in an image's file name.
_MAX_DIGITS = 12
_SHOW = reprlib.Repr()
_SHOW.maxstring, _SHOW.maxother, _SHOW.maxlist, _SHOW.maxdict, _SHOW.maxlevel = 40, 40, 4, 4, 2
_SHOW.maxlong = 40


class DetectionsError(ValueError):
    """Detections that cannot be used; the message names their file (or the detector)."""


def show(value: Any) -> str:
    """A short repr of a value from the file, for messages (long ids and lists elided)."""
    return _SHOW.repr(value)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def read_json(path: Path, max_mb: float = DEFAULT_MAX_FILE_MB) -> Any:
    """The JSON value of a detections (or images, or labels) file; DetectionsError naming it
    when it is too large, unreadable, or not JSON this reader can hold."""
    try:
        size = path.stat().st_size
        if size > max_mb * 1e6:
            raise DetectionsError(
                f"{path}: {size / 1e6:.1f} MB, over the {max_mb:g} MB limit for a detections "
                "file (--max-detections-mb raises it)"
            )
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DetectionsError(f"{path}: cannot be read ({exc})") from exc
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except RecursionError:
        raise DetectionsError(f"{path}: not valid JSON (nested too deeply)") from None
    except ValueError as exc:  # JSONDecodeError, and ints past Python's digit limit
        why = str(exc)
        if "integer string conversion" in why:
            why = "a number of more than 4300 digits"
        raise DetectionsError(f"{path}: not valid JSON ({why})") from None


def whole(value: Any) -> int | None:
    """value as an int when it is a JSON whole number (not a bool, not a float), else None."""
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def number(value: Any) -> float | None:
    """value as a finite float when it is a JSON number (not a bool), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        out = float(value)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def frame_number(file_name: str, first_frame_number: int) -> int | None:
    """The frame index a file name's last run of digits names (ffmpeg's %06d), or None."""
    stem = Path(file_name).stem
    end = len(stem)
    while end and not stem[end - 1].isdigit():
        end -= 1
    start = end
    while start and stem[start - 1].isdigit() and end - start <= _MAX_DIGITS:
        start -= 1
    if start == end or end - start > _MAX_DIGITS or not stem[start:end].isascii():
        return None
    return int(stem[start:end]) - first_frame_number


def check_box(bbox: Any) -> tuple[float, float, float, float] | None:
    """[x, y, width, height] as four floats, or None when it is not a box within any frame."""
    if not isinstance(bbox, (list, tuple)) or len(bbox) != 4:
        return None
    box = [number(v) for v in bbox]
    if any(v is None or abs(v) > MAX_COORDINATE for v in box):
        return None
    x, y, w, h = box  # type: ignore[misc]
    return (x, y, w, h) if w >= 0 and h >= 0 else None  # type: ignore[return-value]


def check_segmentation(seg: Any) -> str | None:
    """Why a COCO segmentation (polygons, or RLE with a size) is malformed; None when it is
    well formed (None, empty, a list of polygons or an RLE dict). Geometry against the
    frame is mask_of's."""
    if seg is None or seg == [] or seg == {}:
        return None
    if isinstance(seg, list):
        for poly in seg:
            if not isinstance(poly, list) or len(poly) < 6 or len(poly) % 2:
                return "a polygon that is not a list of three or more x, y pairs"
            if any(number(v) is None for v in poly):
                return "a polygon coordinate that is not a finite number"
        return None
    if not isinstance(seg, dict):
        return "a segmentation that is neither polygons nor RLE"
    size, counts = seg.get("size"), seg.get("counts")
    if not (isinstance(size, list) and len(size) == 2 and all(whole(v) is not None for v in size)):
        return "an RLE mask whose size is not [height, width]"
    if isinstance(counts, str):
        return None if counts.isascii() else "RLE counts that are not ASCII"
    if isinstance(counts, list) and all(whole(v) is not None and v >= 0 for v in counts):
        return None
    return "RLE counts that are neither a string nor non-negative whole numbers"


def rle_counts(text: str) -> list[int]:
    """The run lengths of COCO's compressed RLE string (pycocotools' rleFrString, checked);
    ValueError when the string is not one."""
    counts: list[int] = []
    p, n = 0, len(text)
    while p < n:
        x, k, more = 0, 0, True
        while more:
            if p >= n or k > 7:
                raise ValueError("RLE counts that end inside a number")
            c = ord(text[p]) - 48
            if not 0 <= c < 64:
                raise ValueError("RLE counts with a character outside COCO's alphabet")
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p, k = p + 1, k + 1
            if not more and c & 0x10:
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        if x < 0:
            raise ValueError("RLE counts with a negative run")
        counts.append(x)
    return counts


def decode_rle(seg: dict[str, Any], height: int, width: int) -> np.ndarray:
    """An RLE segmentation (compressed or not) as an (H, W) bool mask; ValueError when its size
    is not the frame's or its runs do not cover the frame exactly."""
    if [int(v) for v in seg["size"]] != [height, width]:
        raise ValueError(f"a {show(seg['size'])} mask on a {height}x{width} video frame")
    counts = seg["counts"]
    runs = rle_counts(counts) if isinstance(counts, str) else [int(v) for v in counts]
    if sum(runs) != height * width:
        raise ValueError(f"RLE runs covering {sum(runs)} pixels of a {height}x{width} frame")
    values = np.arange(len(runs)) % 2 == 1
    flat = np.repeat(values, np.asarray(runs, np.int64))
    return flat.reshape(width, height).T  # COCO's RLE runs down the columns


def _clip_edge(points: list[tuple[float, float]], axis: int, bound: float, keep_below: bool):
    out: list[tuple[float, float]] = []
    for k, cur in enumerate(points):
        prev = points[k - 1]
        cur_in = cur[axis] <= bound if keep_below else cur[axis] >= bound
        prev_in = prev[axis] <= bound if keep_below else prev[axis] >= bound
        if cur_in != prev_in:  # from the inside end: 1e30-sized outside ends lose nothing
            a, b = (cur, prev) if cur_in else (prev, cur)
            f = (bound - a[axis]) / (b[axis] - a[axis])
            other = a[1 - axis] + f * (b[1 - axis] - a[1 - axis])
            out.append((bound, other) if axis == 0 else (other, bound))
        if cur_in:
            out.append(cur)
    return out


def clip_polygon(flat: list[float], height: int, width: int) -> list[float]:
    """A polygon [x0, y0, x1, y1, ...] clipped to the frame [0, width] x [0, height]; [] when
    nothing of it is inside."""
    points = [(float(flat[i]), float(flat[i + 1])) for i in range(0, len(flat), 2)]
    for axis, bound, below in (
        (0, 0.0, False),
        (0, width, True),
        (1, 0.0, False),
        (1, height, True),
    ):
        if not points:
            break
        points = _clip_edge(points, axis, float(bound), below)
    return [v for p in points for v in p] if len(points) >= 3 else []


def outline_points(flat: list[float]) -> int:
    """The points pycocotools' rleFrPoly lays along a polygon's outline (5 per pixel of edge)."""
    xs = [int(5 * v + 0.5) for v in flat[0::2]]
    ys = [int(5 * v + 0.5) for v in flat[1::2]]
    return sum(max(abs(xs[k] - xs[k - 1]), abs(ys[k] - ys[k - 1])) + 1 for k in range(len(xs)))


def clipped_polygons(seg: list[Any], height: int, width: int) -> list[list[float]]:
    """The segmentation's polygons clipped to the frame (empty ones left out); ValueError when
    together they would cost pycocotools more than MAX_OUTLINE_POINTS outline points."""
    polys = [p for p in (clip_polygon(poly, height, width) for poly in seg) if p]
    if sum(outline_points(p) for p in polys) > MAX_OUTLINE_POINTS:
        raise ValueError("polygons too long to rasterise (over 8 million outline points)")
    return polys
