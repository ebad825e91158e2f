"""The direction probe: ground-truth direction values and the ranking statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from service.inference.runtimes.build import make_runtime
from service.model import untrained_model
from sim_runner.embedded import EmbeddedEnv, House
from sim_runner.learning.analysis import probe
from sim_runner.learning.analysis.probe import (
    DIRECTIONS,
    direction_ranking,
    direction_values,
    far_points,
)
from sim_runner.nav_env import SimCamera


def room_env() -> EmbeddedEnv:
    house = House.empty_room(10.0, 4.0)
    house.add_object("toilet", (9.0, 1.6, 9.6, 2.4))
    env = EmbeddedEnv(camera=SimCamera(width=32, height=32))
    env.load_house(house, "embedded/custom")
    return env


def test_direction_values_point_at_the_object() -> None:
    env = room_env()
    v = direction_values(env, (3.0, 2.0), ["toilet"])[0]
    assert v.shape == (DIRECTIONS,)
    # Direction 0 looks along +x, straight at the toilet: 1.5 m closer; 6 (along -x) farther.
    assert int(np.argmax(v)) == 0
    assert v[0] == pytest.approx(1.5, abs=0.1)
    assert v[6] == pytest.approx(-1.5, abs=0.1)
    # Directions 3 and 9 hit the side walls within 2 m: closer to the wall, not the toilet.
    assert abs(v[3]) < 0.5 and abs(v[9]) < 0.5


def test_far_points_are_far_from_every_target() -> None:
    env = room_env()
    points = far_points(env, 5, np.random.default_rng(0), far_m=3.0)
    assert len(points) == 5
    for p in points:
        d = env.geodesic_distance(p, "toilet")
        assert 3.0 < d < math.inf


def test_direction_ranking_statistics_are_bounded_and_deterministic() -> None:
    model, meta = untrained_model((32, 32))
    runtime = make_runtime("torch", model, meta, threads=1)
    env = EmbeddedEnv(camera=SimCamera(width=32, height=32))
    a = direction_ranking(env, runtime, "test", houses=1, points_per_house=2, seed=0)
    b = direction_ranking(env, runtime, "test", houses=1, points_per_house=2, seed=0)
    assert a == b
    assert a["points"] == 2
    assert -1.0 <= a["spearman"] <= 1.0 and -1.0 <= a["specific"] <= 1.0
    assert 0.0 <= a["top1_good"] <= 1.0
    assert sum(v["n"] for v in a["by_category"].values()) == 2 * len(
        [c for c, v in a["by_category"].items() if v["n"]]
    )


def oracle_views(sign: float):
    """A stand-in for view_values whose 'model' scores each direction by its ground truth
    (times sign): the statistics are under test here, the model's values are their input
    (the real model runs in the test above)."""

    def views(env: EmbeddedEnv, runtime, points: np.ndarray, directions: int, progress=False):
        out = np.zeros((len(points), directions, len(CATEGORIES)))
        cats = env.house.categories_present()
        for k, p in enumerate(points):
            gt = direction_values(env, tuple(p), cats)
            for ci, c in enumerate(cats):
                out[k, :, CATEGORIES.index(c)] = sign * gt[ci]
        return out

    return views


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_direction_ranking_of_the_ground_truth_is_perfect_and_of_its_opposite_reversed(
    monkeypatch: pytest.MonkeyPatch, sign: float
) -> None:
    monkeypatch.setattr(probe, "view_values", oracle_views(sign))
    env = EmbeddedEnv(camera=SimCamera(width=32, height=32))
    stats = direction_ranking(env, None, "test", houses=1, points_per_house=3, seed=0)
    assert stats["points"] == 3
    assert stats["spearman"] == pytest.approx(sign)
    assert stats["specific"] == pytest.approx(sign)
    # The ground truth's best direction always gets closer; its worst never does.
    assert stats["top1_good"] == (1.0 if sign > 0 else 0.0)
