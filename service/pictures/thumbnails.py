"""Small JPEG thumbnails of a panorama's images: what the live view shows of what the robot saw.

A session keeps the thumbnails of its latest panorama only (the 12 images of its newest node),
so what they add to a stored session is bounded whatever the number of nodes: about 12 x 1.5 KB
at the default 64-pixel side. Pure numpy + cv2.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

#: A thumbnail's longer side, pixels, and its JPEG quality.
THUMBNAIL_SIDE_PX = 64
THUMBNAIL_QUALITY = 75


def thumbnail_jpeg(
    rgb: np.ndarray, side_px: int = THUMBNAIL_SIDE_PX, quality: int = THUMBNAIL_QUALITY
) -> bytes:
    """(H, W, 3) uint8 RGB -> a JPEG whose longer side is at most side_px (never enlarged)."""
    h, w = rgb.shape[:2]
    scale = min(1.0, side_px / max(h, w))
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA) if scale < 1.0 else rgb
    bgr = np.ascontiguousarray(small[:, :, ::-1])
    ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("thumbnail encoding failed")
    return jpeg.tobytes()


def panorama_thumbnails(
    images: Sequence[np.ndarray], side_px: int = THUMBNAIL_SIDE_PX
) -> list[bytes]:
    """One JPEG thumbnail per image, in the panorama's order (direction 0 first)."""
    return [thumbnail_jpeg(image, side_px) for image in images]
