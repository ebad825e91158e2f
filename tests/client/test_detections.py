"""detection_from_mask: the median depth inside an instance mask (seed S1.3)."""

from __future__ import annotations

import numpy as np
import pytest

from client import Detection, detection_from_mask


def test_median_depth_inside_the_mask_ignores_holes_and_background() -> None:
    depth = np.full((40, 50), 4.0, np.float32)
    mask = np.zeros((40, 50), bool)
    mask[5:15, 5:25] = True
    depth[5:15, 5:15] = 1.0
    depth[5:15, 15:25] = 1.5  # the mask's median sits between the two halves
    for half in (6, 16):  # the same number of invalid pixels in each half
        depth[6, half] = np.nan
        depth[7, half] = 0.0  # no return
        depth[8, half] = np.inf
    det = detection_from_mask("chair", 0.8, mask, depth)
    assert det == Detection("chair", 0.8, pytest.approx(1.25))
    assert det.to_dict() == {"category": "chair", "score": 0.8, "distance_m": pytest.approx(1.25)}


def test_no_valid_depth_gives_no_distance() -> None:
    depth = np.zeros((10, 10, 1), np.float32)  # Habitat's (H, W, 1) layout
    mask = np.ones((10, 10), bool)
    det = detection_from_mask("bed", 0.9, mask, depth)
    assert det.distance_m is None and "distance_m" not in det.to_dict()


def test_shape_and_score_are_checked() -> None:
    with pytest.raises(ValueError, match="same shape"):
        detection_from_mask("bed", 0.9, np.ones((4, 4), bool), np.ones((5, 4)))
    with pytest.raises(ValueError, match="score"):
        detection_from_mask("bed", 1.5, np.ones((4, 4), bool), np.ones((4, 4)))
