"""Wire codecs: images and occupancy grids as the HTTP contract carries them (docs/http-api.md).

Images are base64 PNG or JPEG strings (a ``data:image/...;base64,`` prefix is accepted).
Grids are ``{"encoding": "png" | "npy", "data": b64, "resolution_m": r, "origin_xy": [x0, y0]}``:
a PNG is 8-bit grey with 255 for unknown, an .npy is int8 with -1 for unknown. PNG row i is grid
row i (no vertical flip).

Decoders raise :class:`WireError` with an API error code; the server turns it into a 422.

OpenCV is optional here (``pip install 'vlv-client[opencv]'``). Without it, PNG images and grids
are encoded by a small pure encoder (zlib, no filters), which is what a robot needs to call the
server; JPEG encoding and all decoding (the server's side) need OpenCV and say so.
"""

from __future__ import annotations

import base64
import binascii
import functools
import importlib
import io
import math
import struct
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from client.errors import CodedError
from client.grid import OccupancyGrid

_PNG_UNKNOWN = 255
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_OPENCV_HINT = "pip install 'vlv-client[opencv]' (or opencv-python-headless)"


@functools.cache
def _opencv() -> Any:
    """OpenCV's module, or None when it is not installed: looked up once, not at every image
    (a missing module would be searched for along sys.path each time)."""
    try:
        return importlib.import_module("cv2")
    except ImportError:
        return None


def _cv2(purpose: str | None = None) -> Any:
    """OpenCV's module, or None when it is not installed and no purpose is given.

    With a purpose, a missing OpenCV raises ImportError saying what needs it and how to get it.
    """
    cv2 = _opencv()
    if cv2 is None and purpose is not None:
        raise ImportError(f"{purpose} needs OpenCV, which is not installed: {_OPENCV_HINT}")
    return cv2


def png_bytes(pixels: np.ndarray, compression: int = 1) -> bytes:
    """(H, W) grey or (H, W, 3) RGB uint8 -> a PNG file, in pure Python (zlib).

    Every row has filter type 0 (none), so the file is larger than OpenCV's for photographs
    but decodes to exactly the same pixels in any PNG reader.
    """
    if pixels.dtype != np.uint8 or pixels.ndim not in (2, 3):
        raise ValueError(f"expected (H, W) or (H, W, 3) uint8, got {pixels.shape} {pixels.dtype}")
    if pixels.ndim == 3 and pixels.shape[2] != 3:
        raise ValueError(f"expected 3 channels (RGB), got {pixels.shape[2]}")
    height, width = pixels.shape[:2]
    colour_type = 0 if pixels.ndim == 2 else 2
    rows = np.ascontiguousarray(pixels).reshape(height, -1)
    raw = np.hstack([np.zeros((height, 1), np.uint8), rows]).tobytes()  # filter byte 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return (
        _PNG_SIGNATURE
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw, compression))
        + chunk(b"IEND", b"")
    )


class WireError(CodedError, ValueError):
    """A payload that does not decode; ``code`` is the API error code."""


def b64decode(text: str, *, what: str = "data") -> bytes:
    """Strict base64 (a data-URL prefix is accepted) -> bytes; raises WireError INVALID_BASE64."""
    if text.startswith("data:"):
        _, sep, text = text.partition(",")
        if not sep:
            raise WireError("INVALID_BASE64", f"{what}: data URL without a comma")
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise WireError("INVALID_BASE64", f"{what}: not valid base64 ({exc})") from None


def b64encode(data: bytes) -> str:
    """Bytes -> base64 ASCII text."""
    return base64.b64encode(data).decode("ascii")


# --- images -------------------------------------------------------------------------------------


def encode_image(rgb: np.ndarray, fmt: str = "png", jpeg_quality: int = 95) -> str:
    """(H, W, 3) uint8 RGB -> base64 PNG or JPEG."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    if fmt not in ("png", "jpg", "jpeg"):
        raise ValueError(f"unknown image format {fmt!r}; use 'png' or 'jpeg'")
    cv2 = _cv2(None if fmt == "png" else "JPEG encoding")
    if cv2 is None:
        return b64encode(png_bytes(rgb))
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    if fmt == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        raise ValueError("image encoding failed")
    return b64encode(buf.tobytes())


def decode_image(text: str, *, max_side: int = 4096, index: int | None = None) -> np.ndarray:
    """Base64 PNG/JPEG -> (H, W, 3) uint8 RGB; grey and alpha images are converted.

    The size is read from the header before decoding, so a huge image is refused without being
    allocated; an image whose header cannot be read is refused too. Raises WireError
    INVALID_BASE64, INVALID_IMAGE or IMAGE_TOO_LARGE.
    """
    return decode_images([text], max_side=max_side, first_index=index)[0]


def decode_images(
    texts: Sequence[str],
    *,
    max_side: int = 4096,
    max_pixels: int | None = None,
    first_index: int | None = 0,
) -> list[np.ndarray]:
    """decode_image for each text; first every header is read and checked, then all decode.

    max_pixels: the most pixels all the images may have together (IMAGES_TOO_LARGE above it),
    checked before any is decoded.
    """
    raws, sides = [], []
    for k, text in enumerate(texts):
        index = None if first_index is None else first_index + k
        what = "image" if index is None else f"images[{index}]"
        raw = b64decode(text, what=what)
        if not (raw.startswith(_PNG_SIGNATURE) or raw.startswith(b"\xff\xd8")):
            raise WireError("INVALID_IMAGE", f"{what}: not a PNG or JPEG file", {"index": index})
        side = image_side(raw)
        if side is None:
            raise WireError(
                "INVALID_IMAGE",
                f"{what}: no image header (PNG IHDR, JPEG SOF) found",
                {"index": index},
            )
        if max(side) > max_side:
            raise WireError(
                "IMAGE_TOO_LARGE",
                f"{what}: {side[1]}x{side[0]} exceeds the {max_side}-pixel side limit",
                {"index": index, "height": side[0], "width": side[1], "max_side": max_side},
            )
        raws.append((raw, what, index))
        sides.append(side)
    pixels = sum(h * w for h, w in sides)
    if max_pixels is not None and pixels > max_pixels:
        raise WireError(
            "IMAGES_TOO_LARGE",
            f"the images hold {pixels} pixels together, more than the {max_pixels} a request may",
            {"pixels": pixels, "max_pixels": max_pixels},
        )
    cv2 = _cv2("Decoding images")
    out = []
    for (raw, what, index), side in zip(raws, sides):
        img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
        if img is None or img.size == 0 or img.shape[:2] != side:
            raise WireError(
                "INVALID_IMAGE", f"{what}: the image data does not decode", {"index": index}
            )
        out.append(img[:, :, ::-1])
    return out


def image_side(raw: bytes) -> tuple[int, int] | None:
    """(height, width) from a PNG IHDR or a JPEG frame header, None when not found.

    JPEG follows the marker grammar: any number of 0xFF fill bytes before a marker, standalone
    markers (TEM, RST0-7, SOI) without a length, segments skipped by their length, and the
    frame header (SOF0-15 but DHT, JPG, DAC) before the first scan; anything else is None.
    """
    if raw.startswith(b"\x89PNG"):
        if len(raw) < 24 or raw[12:16] != b"IHDR":
            return None
        return int.from_bytes(raw[20:24], "big"), int.from_bytes(raw[16:20], "big")
    i, n = 2, len(raw)
    while i < n:
        if raw[i] != 0xFF:
            return None
        while i < n and raw[i] == 0xFF:
            i += 1
        if i >= n:
            return None
        marker = raw[i]
        i += 1
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:
            continue
        if marker in (0xD9, 0xDA) or i + 2 > n:
            return None  # the image ended, or a scan began, before any frame header
        seg_len = int.from_bytes(raw[i : i + 2], "big")
        if seg_len < 2:
            return None
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 7 > n:
                return None
            return int.from_bytes(raw[i + 3 : i + 5], "big"), int.from_bytes(
                raw[i + 5 : i + 7], "big"
            )
        i += seg_len
    return None


# --- grids --------------------------------------------------------------------------------------


def encode_grid(grid: OccupancyGrid, encoding: str = "png") -> dict[str, Any]:
    """OccupancyGrid -> the JSON Grid object of the HTTP contract."""
    if encoding == "png":
        img = grid.data.astype(np.int16)
        img = np.where(img < 0, _PNG_UNKNOWN, img).astype(np.uint8)
        cv2 = _cv2()
        if cv2 is None:
            data = png_bytes(img)
        else:
            ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            if not ok:
                raise ValueError("grid PNG encoding failed")
            data = buf.tobytes()
    elif encoding == "npy":
        out = io.BytesIO()
        np.save(out, np.ascontiguousarray(grid.data), allow_pickle=False)
        data = out.getvalue()
    else:
        raise ValueError(f"unknown grid encoding {encoding!r}; use 'png' or 'npy'")
    return {
        "encoding": encoding,
        "data": b64encode(data),
        "resolution_m": float(grid.resolution_m),
        "origin_xy": [float(grid.origin_xy[0]), float(grid.origin_xy[1])],
    }


def decode_grid(
    encoding: str,
    data: str,
    resolution_m: float,
    origin_xy: tuple[float, float],
    *,
    max_cells: int = 4096 * 4096,
) -> OccupancyGrid:
    """The JSON Grid's fields -> OccupancyGrid.

    Raises WireError INVALID_BASE64, INVALID_MAP or GRID_TOO_LARGE.
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise WireError(
            "INVALID_MAP", f"map.resolution_m must be finite and > 0, got {resolution_m}"
        )
    if len(origin_xy) != 2 or not all(math.isfinite(v) for v in origin_xy):
        raise WireError("INVALID_MAP", f"map.origin_xy must be two finite numbers, got {origin_xy}")
    raw = b64decode(data, what="map.data")
    if encoding == "png":
        cells = _decode_png_grid(raw, max_cells)
    elif encoding == "npy":
        cells = _decode_npy_grid(raw, max_cells)
    else:
        raise WireError("INVALID_MAP", f"map.encoding must be 'png' or 'npy', got {encoding!r}")
    if cells.shape[0] == 0 or cells.shape[1] == 0:
        raise WireError("INVALID_MAP", f"map is empty (shape {cells.shape})")
    return OccupancyGrid(cells, float(resolution_m), (float(origin_xy[0]), float(origin_xy[1])))


def _check_cells(shape: tuple[int, ...], max_cells: int) -> None:
    if len(shape) != 2:
        raise WireError("INVALID_MAP", f"map must be a 2-D grid, got shape {list(shape)}")
    if shape[0] * shape[1] > max_cells:
        raise WireError(
            "GRID_TOO_LARGE",
            f"map has {shape[0]}x{shape[1]} cells, more than the limit of {max_cells}",
            {"shape": list(shape), "max_cells": max_cells},
        )


def _decode_png_grid(raw: bytes, max_cells: int) -> np.ndarray:
    if not raw.startswith(_PNG_SIGNATURE):
        raise WireError("INVALID_MAP", "map.data is not a PNG file")
    side = image_side(raw)
    if side is None:
        raise WireError("INVALID_MAP", "map PNG has no IHDR header")
    _check_cells(side, max_cells)
    cv2 = _cv2("Decoding a PNG map")
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.shape[:2] != side:
        raise WireError("INVALID_MAP", "map PNG does not decode")
    if img.dtype != np.uint8 or img.ndim != 2:
        raise WireError(
            "INVALID_MAP",
            f"map PNG must be 8-bit greyscale, got {img.dtype} with shape {list(img.shape)}",
        )
    bad = (img > 100) & (img != _PNG_UNKNOWN)
    if bad.any():
        raise WireError(
            "INVALID_MAP",
            f"map PNG values must be 0-100 or 255 (unknown); found {int(img[bad][0])}",
        )
    # 255 wraps to -1 in int8, which is exactly UNKNOWN.
    return img.astype(np.int8)


def _decode_npy_grid(raw: bytes, max_cells: int) -> np.ndarray:
    try:
        arr = np.load(io.BytesIO(raw), allow_pickle=False)
    except Exception as exc:  # np.load raises many types on garbage input
        raise WireError("INVALID_MAP", f"map.data is not a .npy array ({exc})") from None
    if not isinstance(arr, np.ndarray):
        raise WireError("INVALID_MAP", "map.data is not a single .npy array")
    _check_cells(arr.shape, max_cells)
    if not np.issubdtype(arr.dtype, np.integer):
        raise WireError("INVALID_MAP", f"map .npy must hold integers (int8), got {arr.dtype}")
    if arr.size and (arr.min() < -1 or arr.max() > 100):
        raise WireError(
            "INVALID_MAP",
            f"map values must be -1 (unknown) or 0-100, found range [{arr.min()}, {arr.max()}]",
        )
    return arr.astype(np.int8)
