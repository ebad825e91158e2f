"""The reward rules: when a frame rewards a class, in a rendered tour and in a video.

A rendered tour's frame rewards class c when the embedded detector's score for c is above the
class's threshold (:data:`DEFAULT_THRESHOLDS`, or the pseudo-labels' own). A video's frame
rewards class c when the class's detections scoring at least ``min_score[c]`` together cover
more than ``min_area[c]`` of the robot's view (more than that fraction of the centre square the
model sees), counting masks where given, else boxes (:class:`RewardRule`). The defaults are a
confident detection (0.5) that covers what the rendered tours' thresholds stand for: the
embedded detector scores 1 - exp(-f / 0.02) for a fraction f of the view, so the score
thresholds 0.90-0.97 (set where a reward means "within about 1 m") are the areas
-0.02 ln(1 - t): 4.6% (toilet) to 7.0% (couch). An ideal detector (the ground-truth masks, as
``videos export`` writes) therefore rewards exactly the frames the tours' noise-free rewards do.

Both the pseudo-labels (sim_runner.learning.labels.pseudo_labels) and the video ingest
(sim_runner.learning.videos) read the rules from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES

# Thresholds on the detector's score, 1 - exp(-f / 0.02) + N(0, 0.05) for an instance covering
# a fraction f of the image: t stands for f ~ -0.02 ln(1 - t), so 0.90 ~ 4.6%, 0.92 ~ 5.1%,
# 0.95 ~ 6.0%, 0.97 ~ 7.0%. The reward should mean "a robot standing here is within ~1 m of
# one" (the success criterion). Measured on 4000 random poses in 8 E_train houses (96 px, HFOV
# 90, camera 0.88 m, 4 views): an object within 1 m covers a median 12-26% of its best view
# (10th percentile 5-16%), so anything above ~7% is "close"; but the score saturates near 1
# beyond ~8%, so what separates close from far is a threshold just below saturation. These are
# the F1-best thresholds of that sample (max over views, geodesic < 1 m), rounded: F1 0.80 bed,
# 0.85 chair, 0.62 couch, 0.78 table, 0.89 toilet. Large objects (bed, couch) fill 6% of the
# view from 2-3 m away, hence their higher thresholds; couches stay the least precise.
DEFAULT_THRESHOLDS: dict[str, float] = {
    "bed": 0.95,
    "chair": 0.92,
    "couch": 0.97,
    "dining_table": 0.92,
    "toilet": 0.90,
}
#: The threshold of a class the five have none for (a dataset's own, HM3D's plant or
#: tv_monitor): the five's median, about 5% of the view; ``fit_reward_thresholds`` fits its own.
OTHER_THRESHOLD = 0.92
#: The embedded detector's scale: its score is 1 - exp(-visible fraction / scale).
DETECTOR_SCALE = 0.02
DEFAULT_MIN_SCORE = 0.5
#: The area each default threshold stands for, -DETECTOR_SCALE ln(1 - t).
DEFAULT_MIN_AREA: dict[str, float] = {
    c: -DETECTOR_SCALE * math.log(1.0 - t) for c, t in DEFAULT_THRESHOLDS.items()
}


def class_threshold(name: str) -> float:
    """A class's default score threshold: its DEFAULT_THRESHOLDS entry, else OTHER_THRESHOLD."""
    return DEFAULT_THRESHOLDS.get(name, OTHER_THRESHOLD)


def class_thresholds(classes: Sequence[str]) -> dict[str, float]:
    """The default thresholds of classes (the five's: DEFAULT_THRESHOLDS)."""
    return {c: class_threshold(c) for c in classes}


@dataclass(frozen=True)
class RewardRule:
    """Per class: the least score a detection needs, and the least fraction of the view the
    class's confident detections must cover together, for the frame to reward the class."""

    min_score: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(CATEGORIES, DEFAULT_MIN_SCORE)
    )
    min_area: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_MIN_AREA))

    def __post_init__(self) -> None:
        for name, values in (("min_score", self.min_score), ("min_area", self.min_area)):
            if set(values) != set(CATEGORIES):
                raise ValueError(f"{name} must name exactly {list(CATEGORIES)}, got {values}")
            bad = {c: v for c, v in values.items() if not 0.0 <= float(v) <= 1.0}
            if bad:
                raise ValueError(f"{name} must lie in [0, 1], got {bad}")

    def to_dict(self) -> dict[str, Any]:
        return {"min_score": dict(self.min_score), "min_area": dict(self.min_area)}


def area_rewards(det_area: np.ndarray, min_area: Mapping[str, float]) -> np.ndarray:
    """A video's rewards (..., 5) float32 in {0, 1}: det_area above the class's min_area."""
    need = np.array([float(min_area[c]) for c in CATEGORIES])
    return (np.asarray(det_area, np.float64) > need).astype(np.float32)
