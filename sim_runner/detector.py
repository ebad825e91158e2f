"""The ground-truth object detector: instances from the simulator's semantic image.

Stands in for the paper's Mask R-CNN. The score grows with the instance's visible fraction of the
image (a sliver at the edge of the view is uncertain, a bed filling a quarter of it is not),
with Gaussian noise; the distance is the median depth inside the mask (seed S1.3), computed by
the same client helper a robot would use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
