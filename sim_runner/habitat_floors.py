"""A Habitat scene's floors: their heights from the navmesh, and the episodes whose goals lie on
another floor than their start.

Floor heights come from habitat-sim's pathfinder alone: ``get_random_navigable_point`` samples
the navmesh uniformly by area (Detour's findRandomPoint weighs polygons by area), so a storey
is a dense band of sampled heights, and stairs or ramps between storeys are sparse. The bands
are found densest first (``cluster_heights``); a band's height is its samples' median.

The agent maps and plans one floor at a time (sim_runner.floor_maps): a goal on another floor
than the episode's start is unreachable by design, and a Habitat run's coverage line counts
such episodes (``other_floor_episodes``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from sim_runner.episodes import start_state
from sim_runner.habitat_geometry import habitat_to_world, world_to_habitat

#: Navmesh samples drawn to find a scene's floors, and the seed they are drawn with.
FLOOR_SAMPLES = 600
FLOOR_SEED = 0
#: Samples within this height (m) of a band's centre belong to its floor (uneven floors, steps).
FLOOR_BAND_M = 0.5
#: A band holding less than this share of the samples is stairs or a ledge, not a floor.
MIN_FLOOR_SHARE = 0.03
_BIN_M = 0.1
# PathFinder's nearest-polygon search spans +-4 m vertically; floors are probed every metre.
_FLOOR_PROBE_STEP_M = 1.0
_MAX_REMEMBERED_HEIGHTS = 200_000  # per scene: floor heights of points sample_navigable returned


def height_key(x: float, y: float) -> tuple[float, float]:
    """The key a world (x, y) is remembered by (0.1 mm)."""
    return (round(x, 4), round(y, 4))


def remember_height(heights: dict[tuple[float, float], float], point: np.ndarray) -> None:
    """Remember a sampled Habitat point's height under its world (x, y) (a bounded table)."""
    if len(heights) >= _MAX_REMEMBERED_HEIGHTS:
        heights.clear()
    heights[height_key(*habitat_to_world(point))] = float(point[1])


def lowest_floor(
    pathfinder: Any, x: float, y: float, on_navmesh_at: Callable[..., np.ndarray | None]
) -> float:
    """Height (m, y_up) of the lowest navmesh floor at world (x, y), else the navmesh's base;
    on_navmesh_at(point, y_tol_m=None): the navmesh point at point's (x, z), or None."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in pathfinder.get_bounds())
    for h in np.arange(lo[1], hi[1] + _FLOOR_PROBE_STEP_M, _FLOOR_PROBE_STEP_M):
        # Probes lie up to a metre off a floor, so only the (x, z) match is asked for.
        s = on_navmesh_at(world_to_habitat(x, y, float(h)), y_tol_m=None)
        if s is not None:
            return float(s[1])
    return float(lo[1])


def cluster_heights(
    ys: Sequence[float] | np.ndarray,
    band_m: float = FLOOR_BAND_M,
    min_share: float = MIN_FLOOR_SHARE,
) -> list[float]:
    """Floor heights (m, ascending) of sampled navmesh heights: repeatedly the densest 10 cm
    bin's band (+-band_m), its median kept as a floor while it holds at least min_share of the
    samples, its samples removed. [] for no finite sample."""
    left = np.asarray(ys, dtype=np.float64).ravel()
    left = left[np.isfinite(left)]
    need = max(1, int(np.ceil(min_share * left.size)))
    floors: list[float] = []
    while left.size >= need:
        bins = np.floor(left / _BIN_M)
        values, counts = np.unique(bins, return_counts=True)
        centre = (values[int(np.argmax(counts))] + 0.5) * _BIN_M
        band = np.abs(left - centre) <= band_m
        if int(band.sum()) < need:
            break
        floors.append(float(np.median(left[band])))
        left = left[~band]
    return sorted(floors)


def navmesh_floor_heights(
    pathfinder: Any, samples: int = FLOOR_SAMPLES, seed: int = FLOOR_SEED
) -> list[float]:
    """The floor heights (m, y_up, ascending) of a habitat-sim PathFinder's navmesh, from
    ``samples`` random navigable points (the pathfinder seeded with seed); the navmesh's
    lowest height (get_bounds) when no sample is navigable."""
    pathfinder.seed(int(seed))
    ys = [float(np.asarray(pathfinder.get_random_navigable_point())[1]) for _ in range(samples)]
    floors = cluster_heights(ys)
    if floors:
        return floors
    return [float(np.asarray(pathfinder.get_bounds()[0])[1])]


def floor_index(heights: Sequence[float], height_m: float | None) -> int:
    """The index of the floor nearest height_m (0 for None or no floors)."""
    if height_m is None or not heights:
        return 0
    return int(np.argmin([abs(h - float(height_m)) for h in heights]))


def other_floor_episodes(env: Any, episodes: Iterable[Any]) -> list[dict[str, Any]]:
    """The episodes whose goal points all lie on another floor than their start, each
    {"episode_id", "category", "start_floor_m", "goal_floors_m"}; env: a HabitatEnv
    (``floor_heights``, ``goal_points``, ``start_height``). An episode with no goal point is
    not listed (its goal is unreachable whatever the floor)."""
    out: list[dict[str, Any]] = []
    for e in sorted(episodes, key=lambda e: e.scene_id):
        env.load(e.scene_id)
        heights = env.floor_heights()
        goals = np.asarray(env.goal_points(e.category)).reshape(-1, 3)
        if goals.shape[0] == 0:
            continue
        start = floor_index(heights, env.start_height(start_state(e)))
        floors = sorted({floor_index(heights, float(g[1])) for g in goals})
        if start not in floors:
            out.append(
                {
                    "episode_id": e.episode_id,
                    "category": e.category,
                    "start_floor_m": round(heights[start], 3),
                    "goal_floors_m": [round(heights[i], 3) for i in floors],
                }
            )
    return out
