"""Detections as the sessions take them: category, score and the distance to the instance."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One instance seen in one panorama image; distance_m is None when depth gave nothing."""

    category: str
    score: float
    distance_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"category": self.category, "score": float(self.score)}
        if self.distance_m is not None:
            out["distance_m"] = float(self.distance_m)
        return out


def detection_from_mask(
    category: str,
    score: float,
    mask: np.ndarray,
    depth_m: np.ndarray,
    *,
    min_depth_m: float = 0.05,
    max_depth_m: float = 20.0,
) -> Detection:
    """A detection whose distance is the median depth inside its instance mask (seed S1.3).

    mask: (H, W) bool instance mask; depth_m: (H, W) or (H, W, 1) depth in metres, aligned
    with the mask. Depth outside [min_depth_m, max_depth_m] or not finite (holes, sky) is
    ignored; with no valid depth in the mask, distance_m is None.
    """
    depth = np.asarray(depth_m, np.float32)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    mask = np.asarray(mask, bool)
    if mask.shape != depth.shape:
        raise ValueError(f"mask {mask.shape} and depth {depth.shape} must have the same shape")
    if not 0.0 <= score <= 1.0:
        raise ValueError(f"score must be in [0, 1], got {score}")
    inside = depth[mask]
    valid = inside[np.isfinite(inside) & (inside >= min_depth_m) & (inside <= max_depth_m)]
    distance = float(np.median(valid)) if valid.size else None
    return Detection(category, float(score), distance)
