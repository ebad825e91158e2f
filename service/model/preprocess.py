"""Images -> the network's input batch: centre crop to the input's shape, resize, scale to
[0, 1], normalise, CHW.

The network was trained on square images of a camera that is not distorted (the embedded
simulator's 128 x 128 frames, and walkthrough videos' centre squares): an image of another
aspect ratio (a 640 x 480 camera) is cropped to its centre part of the input's aspect ratio
before it is resized, so that objects keep their shape. What is cropped away is the image's
sides (or top and bottom); the crop's horizontal field of view is narrower than the camera's
(79 degrees across 640 x 480 gives 63.4 degrees across its 480 x 480 centre).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from service.model.qnetwork import IMAGENET_MEAN, IMAGENET_STD


def preprocess(
    images: Sequence[np.ndarray],
    input_size: tuple[int, int],
    mean: Sequence[float] = IMAGENET_MEAN,
    std: Sequence[float] = IMAGENET_STD,
) -> np.ndarray:
    """RGB uint8 images (H, W, 3), any sizes -> float32 (B, 3, h, w) normalised by mean/std.

    input_size is (h, w) in pixels; mean/std are per RGB channel on the [0, 1] scale. Each image
    is cropped to its centre part of aspect ratio w / h (centre_crop), then resized with
    INTER_AREA when shrinking (it averages, so no aliasing) and INTER_LINEAR when
    enlarging in either dimension; an image already at (h, w) is not resampled.
    """
    h, w = (int(v) for v in input_size)
    if len(images) == 0:
        return np.empty((0, 3, h, w), np.float32)
    resized = [_resize(centre_crop(_check(i, image), h, w), h, w) for i, image in enumerate(images)]
    batch = np.stack(resized)  # (B, h, w, 3) uint8

    mean_ = np.asarray(mean, np.float64).reshape(1, 3, 1, 1)
    std_ = np.asarray(std, np.float64).reshape(1, 3, 1, 1)
    # (x / 255 - mean) / std == x * scale - shift: one multiply and one subtract over the batch,
    # writing straight into the CHW output (the transpose is a free view of the uint8 batch).
    scale = (1.0 / (255.0 * std_)).astype(np.float32)
    shift = (mean_ / std_).astype(np.float32)
    out = np.empty((len(resized), 3, h, w), np.float32)
    np.multiply(batch.transpose(0, 3, 1, 2), scale, out=out)
    out -= shift
    return out


def _check(index: int, image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        dtype = getattr(image, "dtype", type(image).__name__)
        raise ValueError(f"image {index}: expected a uint8 numpy array, got {dtype}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"image {index}: expected shape (H, W, 3) RGB, got {image.shape}")
    return image


def centre_crop(image: np.ndarray, h: int, w: int) -> np.ndarray:
    """The image's centre part of aspect ratio w / h (a view, not a copy): the widest one that
    fits, the image itself when it already has that ratio (to the nearest pixel)."""
    ih, iw = image.shape[:2]
    if iw * h > ih * w:  # wider than the input: crop the sides
        keep = max(1, round(ih * w / h))
        left = (iw - keep) // 2
        return image[:, left : left + keep] if keep < iw else image
    keep = max(1, round(iw * h / w))
    top = (ih - keep) // 2
    return image[top : top + keep] if keep < ih else image


def _resize(image: np.ndarray, h: int, w: int) -> np.ndarray:
    ih, iw = image.shape[:2]
    if (ih, iw) == (h, w):
        return image
    shrinking = h <= ih and w <= iw
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    # cv2 wants (width, height) and a contiguous buffer (views from slicing may not be).
    return cv2.resize(np.ascontiguousarray(image), (w, h), interpolation=interpolation)
