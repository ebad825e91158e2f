"""The ground-truth object detector: instances from the simulator's semantic image.

Stands in for the paper's Mask R-CNN. The score grows with the instance's visible fraction of
the image (a sliver at the edge of the view is uncertain, a bed filling a quarter of it is not),
with Gaussian noise; the distance is the median depth inside the mask (seed S1.3), computed by
the same client helper a robot would use. A detector that is not ground truth,
``module:function`` (``eval --detector``), is :class:`ModuleDetector`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from client.detections import Detection, detection_from_mask
from client.vocabulary import CATEGORIES
from sim_runner.nav_env import Observation


@dataclass(frozen=True)
class GroundTruthDetector:
    """score = 1 - exp(-visible_fraction / scale) + N(0, noise), clipped to [0, 1].

    With scale 0.02 an instance covering 2% of the image scores about 0.63 and 5% about 0.92;
    detections below min_score are dropped, as a detector's output threshold would. classes:
    what the semantic image's values index (the world's; the embedded houses' five).
    """

    scale: float = 0.02
    noise: float = 0.05
    min_score: float = 0.2
    min_pixels: int = 4
    classes: tuple[str, ...] = CATEGORIES

    def detect(self, obs: Observation, rng: np.random.Generator) -> list[Detection]:
        """Detections of the target categories in one frame, most confident first."""
        ids, counts = np.unique(obs.instance[obs.instance >= 0], return_counts=True)
        out = []
        for instance_id, n in zip(ids.tolist(), counts.tolist()):
            if n < self.min_pixels:
                continue
            mask = obs.instance == instance_id
            category = self.classes[int(obs.semantic[mask][0])]
            fraction = n / obs.instance.size
            score = 1.0 - math.exp(-fraction / self.scale) + rng.normal(0.0, self.noise)
            score = float(min(max(score, 0.0), 1.0))
            if score >= self.min_score:
                out.append(detection_from_mask(category, score, mask, obs.depth))
        return sorted(out, key=lambda d: -d.score)


#: Loaded detector functions by their module:function (each worker process loads its own).
_LOADED: dict[str, Callable[[list[np.ndarray]], list[list[dict[str, Any]]]]] = {}


@dataclass(frozen=True)
class ModuleDetector:
    """A detector that is not ground truth: ``module:function``, as ``videos ingest
    --detector`` takes it (sim_runner.learning.videos.detections.load_detector), run on each
    RGB frame. Its detections are mapped to the target classes by class_map (COCO's names
    by default); each one's distance is the median depth inside its mask, or inside its box
    where it gives no mask (masks as COCO segmentations need pycocotools). The function is
    loaded on first use in each process, so the detector pickles as its name.
    """

    spec: str
    class_map: tuple[tuple[str, str], ...] | None = None

    def load(self) -> Callable[[list[np.ndarray]], list[list[dict[str, Any]]]]:
        """The function, imported once per process (DetectionsError if it cannot be)."""
        from sim_runner.learning.videos.detections import load_detector

        if self.spec not in _LOADED:
            _LOADED[self.spec] = load_detector(self.spec)
        return _LOADED[self.spec]

    def detect(self, obs: Observation, rng: np.random.Generator) -> list[Detection]:
        """Detections of the target categories in one frame, most confident first (rng is
        unused: the detector's own output is what it is)."""
        from sim_runner.learning.videos.detections import _mask_of, from_detector

        frame = obs.rgb
        height, width = frame.shape[:2]
        results = self.load()([frame])
        class_map = dict(self.class_map) if self.class_map is not None else None
        found = from_detector(results, [0], self.spec, class_map=class_map).get(0, [])
        out = []
        for det in found:
            mask = _mask_of(det, height, width)
            if mask is None:
                mask = _box_mask(det.bbox, height, width)
            out.append(detection_from_mask(det.category, det.score, mask, obs.depth))
        return sorted(out, key=lambda d: -d.score)


def _box_mask(bbox: tuple[float, float, float, float], height: int, width: int) -> np.ndarray:
    """(H, W) bool: the pixels whose centres lie inside the box [x, y, w, h]."""
    x, y, w, h = bbox
    cols = np.arange(width) + 0.5
    rows = np.arange(height) + 0.5
    inside_c = (cols >= x) & (cols <= x + w)
    inside_r = (rows >= y) & (rows <= y + h)
    return inside_r[:, None] & inside_c[None, :]


def detector_label(detector: object | None) -> dict[str, Any]:
    """What a run's configuration records of its detector: the kind, its name, and whether it
    is privileged (ground truth read from the simulator's semantic image)."""
    if isinstance(detector, ModuleDetector):
        return {"kind": "module", "name": detector.spec, "privileged": False}
    if detector is None:
        return {"kind": "none", "name": None, "privileged": False}
    return {"kind": "ground_truth", "name": type(detector).__name__, "privileged": True}
