"""Policy Stop: stop when a confident detection of the target is close enough."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from client.detections import Detection
from client.vocabulary import STOP_SCORE_THRESHOLD

#: d_c per category (metres of median depth in the mask), used until `sim_runner calibrate`
#: tunes them: larger objects are seen from farther while the agent is still within 1 m.
DEFAULT_STOP_DISTANCES_M: dict[str, float] = {
    "bed": 1.5,
    "chair": 1.2,
    "couch": 1.5,
    "dining_table": 1.5,
    "toilet": 1.2,
}


def max_scores(detections: Sequence[Sequence[Detection]], category: str) -> np.ndarray:
    """(len(detections),) max score of the category's detections per image, 0 where none."""
    return np.array(
        [
            max((d.score for d in image if d.category == category), default=0.0)
            for image in detections
        ],
        dtype=np.float64,
    )


def should_stop(
    detections: Sequence[Sequence[Detection]],
    category: str,
    stop_distance_m: float,
    score_threshold: float = STOP_SCORE_THRESHOLD,
) -> tuple[int, Detection] | None:
    """(image index, detection) of the most confident qualifying detection, or None.

    Qualifying: the target category, score > score_threshold, and a known distance_m below
    stop_distance_m.
    """
    best: tuple[int, Detection] | None = None
    for i, image in enumerate(detections):
        for det in image:
            if (
                det.category == category
                and det.score > score_threshold
                and det.distance_m is not None
                and math.isfinite(det.distance_m)
                and det.distance_m < stop_distance_m
                and (best is None or det.score > best[1].score)
            ):
                best = (i, det)
    return best
