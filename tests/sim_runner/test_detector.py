"""The ground-truth detector: scores grow with the visible fraction; distance is median depth."""

from __future__ import annotations

import numpy as np

from sim_runner.detector import GroundTruthDetector
from sim_runner.nav_env import Observation


def frame(instances: dict[int, tuple[int, slice, slice, float]]) -> Observation:
    """A 100 x 100 frame; instances: id -> (category index, rows, cols, depth)."""
    depth = np.full((100, 100), 5.0, np.float32)
    semantic = np.full((100, 100), -1, np.int16)
    instance = np.full((100, 100), -1, np.int32)
    for iid, (cat, rows, cols, d) in instances.items():
        semantic[rows, cols] = cat
        instance[rows, cols] = iid
        depth[rows, cols] = d
    return Observation(np.zeros((100, 100, 3), np.uint8), depth, semantic, instance)


def test_bigger_instances_score_higher_and_carry_their_depth() -> None:
    obs = frame(
        {
            7: (4, slice(0, 25), slice(0, 40), 1.2),  # a toilet covering 10% of the view
            9: (0, slice(60, 64), slice(60, 65), 3.4),  # a sliver of bed, 0.2%
        }
    )
    dets = GroundTruthDetector(noise=0.0).detect(obs, np.random.default_rng(0))
    assert [d.category for d in dets] == ["toilet"]  # the sliver scores under min_score
    assert dets[0].score > 0.99
    assert abs(dets[0].distance_m - 1.2) < 1e-6
    low = GroundTruthDetector(noise=0.0, min_score=0.0).detect(obs, np.random.default_rng(0))
    assert [d.category for d in low] == ["toilet", "bed"]
    assert 0.05 < low[1].score < 0.2 and abs(low[1].distance_m - 3.4) < 1e-6


def test_noise_is_seeded_and_scores_stay_in_range() -> None:
    obs = frame({1: (1, slice(0, 10), slice(0, 20), 2.0)})  # 2%: about 0.63 before noise
    det = GroundTruthDetector(noise=0.2)
    a = [det.detect(obs, np.random.default_rng(s))[0].score for s in range(20)]
    b = [det.detect(obs, np.random.default_rng(s))[0].score for s in range(20)]
    assert a == b
    assert all(0.0 <= s <= 1.0 for s in a) and np.std(a) > 0.05
    assert abs(np.mean(a) - (1 - np.exp(-1))) < 0.15
