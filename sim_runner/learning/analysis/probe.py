"""Does a value model point the right way? Direction ranking against the ground truth.

At random navigable points of a split's houses where every present target is farther than
``far_m`` (so the answer is not in view), each of the 12 directions i (30 degrees apart) has a
ground-truth value per category, v_c(i) = d_c(p) - d_c(q_i): how much closer (geodesic) the
point q_i 1.5 m along i (or the last navigable point before an obstacle) is to the nearest
instance of c. The model's f(I_i, c) for the 12 rendered views is compared with it:

- ``spearman``: Spearman across the 12 directions of f(., c) against v_c, averaged over points
  and categories (1: the model orders the directions as the map does);
- ``specific``: the same after removing each side's mean over categories at every direction,
  i.e. does the model prefer *this* category's way rather than the way to everything (the
  open hallway). A category-blind model scores 0 here whatever its ``spearman``;
- ``top1_good``: the share of (point, category) where the model's best direction gets the
  category closer (v_c > 0).

This costs a few hundred renders and forward passes, against hours of episodes, which is why
training reports it and benchmarks compare models with it; SPL in episodes stays the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES, DIRECTIONS
from service.inference.runtimes.base import ModelRuntime
from sim_runner.embedded import EmbeddedEnv
from sim_runner.learning.analysis.value_map import spearman, view_values

FAR_M = 3.0
PROBE_M = 1.5


def probe_point(
    nav: np.ndarray, env: EmbeddedEnv, p: tuple[float, float], angle: float
) -> tuple[float, float]:
    """The point PROBE_M from p along angle, or the last navigable point before that."""
    house = env.house
    step = 0.5 * house.resolution_m
    last = p
    for k in range(1, int(PROBE_M / step) + 1):
        q = (p[0] + k * step * math.cos(angle), p[1] + k * step * math.sin(angle))
        i, j = house.world_to_cell(*q)
        if not (0 <= i < nav.shape[0] and 0 <= j < nav.shape[1] and nav[i, j]):
            break
        last = q
    return last


def direction_values(
    env: EmbeddedEnv, p: tuple[float, float], categories: Sequence[str]
) -> np.ndarray:
    """(len(categories), DIRECTIONS) ground-truth v_c(i) = d_c(p) - d_c(q_i), metres."""
    nav = env.navigable_mask()
    probes = [probe_point(nav, env, p, 2 * math.pi * i / DIRECTIONS) for i in range(DIRECTIONS)]
    out = np.empty((len(categories), DIRECTIONS))
    for ci, c in enumerate(categories):
        here = env.geodesic_distance(p, c)
        out[ci] = [here - env.geodesic_distance(q, c) for q in probes]
    return out


def far_points(
    env: EmbeddedEnv, count: int, rng: np.random.Generator, far_m: float = FAR_M
) -> list[tuple[float, float]]:
    """Up to count random navigable points of the current house with every present target
    category farther than far_m and reachable (bounded tries)."""
    cats = env.house.categories_present()
    points: list[tuple[float, float]] = []
    for _ in range(200 * count):
        if len(points) == count:
            break
        p = env.sample_navigable(rng)
        if all(far_m < env.geodesic_distance(p, c) < math.inf for c in cats):
            points.append(p)
    return points


def direction_ranking(
    env: EmbeddedEnv,
    runtime: ModelRuntime,
    split: str = "val",
    houses: int = 10,
    points_per_house: int = 6,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """The probe's statistics over the first `houses` houses of split (see the module doc)."""
    rng = np.random.default_rng(seed)
    index = {c: i for i, c in enumerate(CATEGORIES)}
    rho: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    specific: dict[str, list[float]] = {c: [] for c in CATEGORIES}
    good: dict[str, list[bool]] = {c: [] for c in CATEGORIES}
    n_points = 0
    for scene in env.scenes(split)[:houses]:
        env.load(scene)
        cats = env.house.categories_present()
        points = far_points(env, points_per_house, rng)
        if not points:
            continue
        pred = view_values(env, runtime, np.array(points), DIRECTIONS, progress=progress)
        for k, p in enumerate(points):
            gt = direction_values(env, p, cats)  # (len(cats), D)
            f = pred[k][:, [index[c] for c in cats]].T  # (len(cats), D)
            gt_c = gt - gt.mean(axis=0, keepdims=True)
            f_c = f - f.mean(axis=0, keepdims=True)
            for ci, c in enumerate(cats):
                r = spearman(f[ci], gt[ci])
                if not math.isnan(r):
                    rho[c].append(r)
                if len(cats) > 1:
                    s = spearman(f_c[ci], gt_c[ci])
                    if not math.isnan(s):
                        specific[c].append(s)
                good[c].append(bool(gt[ci, int(np.argmax(f[ci]))] > 0))
            n_points += 1

    def mean(d: dict[str, list]) -> float:
        flat = [x for v in d.values() for x in v]
        return float(np.mean(flat)) if flat else math.nan

    return {
        "split": split,
        "houses": houses,
        "points": n_points,
        "spearman": mean(rho),
        "specific": mean(specific),
        "top1_good": mean(good),
        "by_category": {
            c: {
                "spearman": float(np.mean(rho[c])) if rho[c] else None,
                "specific": float(np.mean(specific[c])) if specific[c] else None,
                "top1_good": float(np.mean(good[c])) if good[c] else None,
                "n": len(good[c]),
            }
            for c in CATEGORIES
        },
    }
