"""The simulators the tour walker can walk in: what it needs of one (:class:`TourWorld`).

The walker (sim_runner.learning.tours.walker) plans on a grid of where the agent's centre may be,
sweeps the agent's body along a direction, and renders side views without moving the agent;
the value maps (sim_runner.learning.analysis.value_map) render views over the same grid.
``EmbeddedEnv`` has all of it. A ``HabitatEnv`` gets it from habitat-sim's pathfinder through
:class:`HabitatTourWorld`: the navmesh's top-down slice, ``try_step_no_sliding`` and the
navmesh geodesics, so synthetic tours can be made from real scans (as the paper did in Gibson).

Tours are planned in 2D, so a Habitat tour stays on one floor: each scene's main floor, the
height most of its largest navmesh island lies at (stairs are not walked).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES
from sim_runner.habitat_geometry import habitat_to_world
from sim_runner.nav_env import AgentState, NavEnv, ObjectInstance, Observation, StepResult

#: Points sampled to find a scene's main floor, and how near (m) a point's height must be.
FLOOR_SAMPLES = 64
FLOOR_BAND_M = 0.5
#: Tries to sample an endpoint on the main floor before giving up on the scene.
MAX_FLOOR_TRIES = 200


class TourWorld(NavEnv, Protocol):
    """A NavEnv the tour walker can plan in (EmbeddedEnv; HabitatTourWorld)."""

    resolution_m: float

    def mask_origin_xy(self) -> tuple[float, float]:
        """World (x, y) metres of the corner of navigable_mask's cell (0, 0)."""
        ...

    def navigable_mask(self) -> np.ndarray:
        """(H, W) bool: cells the agent's centre may occupy; row i's centre is at
        y = mask_origin_xy()[1] + (i + 0.5) resolution_m, column j's likewise in x."""
        ...

    def reach(self, xy: tuple[float, float], angle_rad: float, distance_m: float) -> float:
        """Metres the agent can move from xy along angle_rad (CCW from +x), up to distance_m."""
        ...

    def view(self, xy: tuple[float, float], heading_rad: float) -> Observation:
        """The frame at a pose, the agent left where it was."""
        ...


def world_classes(world: Any) -> tuple[str, ...]:
    """The classes a world's semantic images and geodesics name, in order: a HabitatEnv's own
    ``categories``, else (the embedded houses) the five CATEGORIES."""
    return tuple(getattr(world, "categories", CATEGORIES))


def main_floor_height(heights: np.ndarray, band_m: float = FLOOR_BAND_M) -> float:
    """The height most of the points lie at: the median of the fullest band_m-wide bin."""
    heights = np.asarray(heights, dtype=np.float64)
    bins = np.floor(heights / band_m)
    values, counts = np.unique(bins, return_counts=True)
    fullest = values[int(np.argmax(counts))]
    return float(np.median(heights[bins == fullest]))


def habitat_world(make_env: Any, resolution_m: float = 0.05) -> HabitatTourWorld:
    """A HabitatTourWorld over make_env() (a HabitatEnv factory; picklable with it)."""
    return HabitatTourWorld(make_env(), resolution_m)


class HabitatTourWorld:
    """A HabitatEnv as the tour walker sees it: one floor per scene (see the module)."""

    name = "habitat"

    def __init__(self, env: Any, resolution_m: float = 0.05) -> None:
        self.env = env
        self.resolution_m = float(resolution_m)
        self.success = env.success
        self.agent_radius_m = env.agent_radius_m
        self._floor: float | None = None
        self._grid: OccupancyGrid | None = None

    @property
    def camera(self) -> Any:
        return self.env.camera

    @property
    def categories(self) -> tuple[str, ...]:
        return world_classes(self.env)

    # -- scenes and the floor --------------------------------------------------------------------

    def scenes(self, split: str) -> list[str]:
        return self.env.scenes(split)

    def load(self, scene_id: str) -> None:
        self.env.load(scene_id)
        # The same floor for any run: found with a generator of its own, not the walker's.
        rng = np.random.default_rng(0)
        heights = [self.env.sample_point(rng)[1] for _ in range(FLOOR_SAMPLES)]
        self._floor = main_floor_height(np.array(heights))
        self._grid = self.env.floor_mask(self._floor, self.resolution_m)
        # Placed on that floor, so that views and sweeps work before the first reset.
        self.reset(AgentState(*self.sample_navigable(rng), 0.0))

    @property
    def floor_height_m(self) -> float:
        if self._floor is None:
            raise RuntimeError("no scene loaded: call load(scene_id) first")
        return self._floor

    def mask_origin_xy(self) -> tuple[float, float]:
        return self._require_grid().origin_xy

    def navigable_mask(self) -> np.ndarray:
        return self._require_grid().data == 0

    def sample_navigable(self, rng: np.random.Generator) -> tuple[float, float]:
        """A random navigable point of the main floor."""
        floor = self.floor_height_m
        for _ in range(MAX_FLOOR_TRIES):
            point = self.env.sample_point(rng)
            if abs(point[1] - floor) <= FLOOR_BAND_M:
                return habitat_to_world(point)
        raise RuntimeError(f"no navigable point on the main floor (at {floor:.2f} m) was found")

    # -- the agent ---------------------------------------------------------------------------------

    def reset(self, start: AgentState) -> Observation:
        return self.env.reset(AgentState(start.x, start.y, start.heading_rad, self.floor_height_m))

    def step(self, action: str) -> StepResult:
        return self.env.step(action)

    @property
    def state(self) -> AgentState:
        return self.env.state

    def reach(self, xy: tuple[float, float], angle_rad: float, distance_m: float) -> float:
        return self.env.reach(xy, angle_rad, distance_m)

    def view(self, xy: tuple[float, float], heading_rad: float) -> Observation:
        return self.env.view(xy, heading_rad)

    # -- ground truth ------------------------------------------------------------------------------

    def objects(self) -> list[ObjectInstance]:
        return self.env.objects()

    def geodesic_distance(self, xy: tuple[float, float], category: str) -> float:
        """Navmesh metres from xy on the main floor to category (inf if none is reachable)."""
        return self.env.geodesic_distance(xy, category, floor_height_m=self.floor_height_m)

    def top_down_map(self) -> OccupancyGrid:
        return self.env.top_down_map()

    def close(self) -> None:
        self.env.close()

    def _require_grid(self) -> OccupancyGrid:
        if self._grid is None:
            raise RuntimeError("no scene loaded: call load(scene_id) first")
        return self._grid
