"""The per-frame measures read_video decides with: brightness, blur, and the cut histogram
(sim_runner.learning.videos.read's docstring says how each is used)."""

from __future__ import annotations

import cv2
import numpy as np

_HIST_BINS = (12, 4, 4)
_BLUR_TAPS = 9


def brightness(rgb: np.ndarray) -> float:
    """Mean luma of an (H, W, 3) uint8 RGB frame, in [0, 1]."""
    return float(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).mean() / 255.0)


def blur_score(rgb: np.ndarray) -> float:
    """No-reference blur (Crete et al. 2007) of an RGB frame: 0 sharp, 1 blurred; 0 when flat.

    Per axis, how much of the frame's neighbour-to-neighbour variation survives a further
    9-tap box blur: a sharp frame loses most of it, an already blurred one little. The larger
    of the two axes' values; an axis with (almost) no variation at all counts as sharp.
    """
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    kernel = np.full(_BLUR_TAPS, 1.0 / _BLUR_TAPS, np.float32)
    worst = 0.0
    for axis, k in ((0, kernel.reshape(-1, 1)), (1, kernel.reshape(1, -1))):
        smooth = cv2.filter2D(grey, -1, k, borderType=cv2.BORDER_REFLECT)
        d_frame = np.abs(np.diff(grey, axis=axis))
        d_smooth = np.abs(np.diff(smooth, axis=axis))
        total = float(d_frame.sum())
        if total < 1e-3 * grey.size:
            continue
        kept = float(np.maximum(d_frame - d_smooth, 0.0).sum())
        worst = max(worst, (total - kept) / total)
    return worst


def cut_histogram(rgb: np.ndarray) -> np.ndarray:
    """The normalised HSV histogram (12 x 4 x 4 bins) the cut test compares, float32."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hist = cv2.calcHist([hsv], [0, 1, 2], None, list(_HIST_BINS), [0, 180, 0, 256, 0, 256])
    hist = hist.ravel()
    return (hist / max(float(hist.sum()), 1.0)).astype(np.float32)


def cut_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Bhattacharyya distance of two cut histograms: 0 same colours, 1 disjoint."""
    return float(cv2.compareHist(a, b, cv2.HISTCMP_BHATTACHARYYA))
