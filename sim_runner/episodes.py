"""ObjectGoal episodes: a scene, a start, a target category present there, its difficulty.

Generated per split from the environment itself (geodesic distances from the simulator), with
the class proportions of the paper's test set, and saved as gzipped JSON so a run can be
repeated exactly.
"""

from __future__ import annotations

import gzip
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.vocabulary import CATEGORIES
from sim_runner.metrics import difficulty
from sim_runner.nav_env import AgentState, NavEnv

#: The paper's test set (S2.2): 1075 episodes.
TEST_SET_COUNTS: dict[str, int] = {
    "bed": 200,
    "chair": 250,
    "couch": 200,
    "dining_table": 125,
    "toilet": 300,
}
MIN_DISTANCE_M = 1.0  # closer starts are already successes
MAX_DISTANCE_M = 15.0  # the paper's hard episodes end at 15 m
FORMAT = "vlv-episodes/1"


@dataclass(frozen=True)
class Episode:
    """One search: start pose, target category, shortest geodesic distance to it (metres).

    shortest_m is the distance to the goal itself (the navigable surround of the nearest
    instance; in habitat-lab datasets, its view points), which the difficulty bins use; the
    simulator's success criterion turns it into SPL's l (``SuccessCriterion.shortest_path_m``).
    start_floor_height_m: the height of the start's floor in the simulator's own frame (Habitat's
    y), for scenes of several storeys; None where a scene has one floor.
    """

    episode_id: str
    scene_id: str
    category: str
    start: tuple[float, float, float]
    shortest_m: float
    difficulty: str
    start_floor_height_m: float | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Episode:
        return cls(**{**d, "start": tuple(d["start"])})


def class_quota(count: int, proportions: dict[str, int] = TEST_SET_COUNTS) -> dict[str, int]:
    """Episodes per category for ``count`` in all, in the given proportions (largest remainder)."""
    total = sum(proportions.values())
    exact = {c: count * n / total for c, n in proportions.items()}
    quota = {c: math.floor(v) for c, v in exact.items()}
    by_remainder = sorted(exact, key=lambda c: (quota[c] - exact[c], CATEGORIES.index(c)))
    for c in by_remainder[: count - sum(quota.values())]:
        quota[c] += 1
    return quota


def generate_episodes(
    env: NavEnv,
    split: str,
    count: int,
    seed: int = 0,
    *,
    proportions: dict[str, int] = TEST_SET_COUNTS,
    max_tries_per_episode: int = 200,
    progress: bool = True,
) -> list[Episode]:
    """``count`` episodes over the split's scenes, classes as ``proportions``, deterministic.

    Scenes are visited round-robin; for each episode a category still under quota and present in
    the scene is drawn, then random navigable starts until one lies 1-15 m (geodesic) from the
    nearest instance. Raises RuntimeError when the split cannot supply a category.
    """
    rng = np.random.default_rng(seed)
    scenes = env.scenes(split)
    if not scenes:
        raise RuntimeError(f"split {split!r} has no scenes")
    remaining = class_quota(count, proportions)
    episodes: list[Episode] = []
    misses = 0
    bar = tqdm(total=count, desc=f"episodes {split}", disable=not progress)
    k = 0
    while sum(remaining.values()) > 0:
        scene = scenes[k % len(scenes)]
        k += 1
        env.load(scene)
        present = sorted({o.category for o in env.objects()} & set(remaining))
        wanted = [c for c in present if remaining[c] > 0]
        if not wanted:
            misses += 1
            if misses > 4 * len(scenes):
                raise RuntimeError(f"split {split!r} has no scene with {sorted(remaining)}")
            continue
        category = wanted[int(rng.integers(len(wanted)))]
        for _ in range(max_tries_per_episode):
            x, y = env.sample_navigable(rng)
            d = env.geodesic_distance((x, y), category)
            if MIN_DISTANCE_M < d <= MAX_DISTANCE_M:
                heading = float(rng.uniform(-math.pi, math.pi))
                episodes.append(
                    Episode(
                        episode_id=f"{split}-{len(episodes):05d}",
                        scene_id=scene,
                        category=category,
                        start=(float(x), float(y), heading),
                        shortest_m=float(d),
                        difficulty=difficulty(d),
                    )
                )
                remaining[category] -= 1
                misses = 0
                bar.update(1)
                break
    bar.close()
    return episodes


def save_episodes(path: Path, episodes: Sequence[Episode], meta: dict[str, Any]) -> Path:
    """Write episodes as gzipped JSON with the metadata that made them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"format": FORMAT, "meta": meta, "episodes": [asdict(e) for e in episodes]}
    with gzip.open(path, "wt", encoding="utf-8") as f:
        json.dump(body, f)
    return path


def load_episodes(path: Path) -> tuple[list[Episode], dict[str, Any]]:
    """Read an episode file written by save_episodes: (episodes, meta)."""
    with gzip.open(path, "rt", encoding="utf-8") as f:
        body = json.load(f)
    if body.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file")
    return [Episode.from_dict(e) for e in body["episodes"]], body["meta"]


def start_state(episode: Episode) -> AgentState:
    x, y, h = episode.start
    return AgentState(x, y, h, episode.start_floor_height_m)
