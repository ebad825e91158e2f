"""The Habitat backend: the NavEnv interface over habitat-sim, for users who install it themselves.

habitat-sim is distributed through conda only, so it is imported lazily in ``HabitatEnv``'s
constructor; this module imports (and its frame conversions run) without it.

Frames, headings and goal points: ``sim_runner.habitat_geometry``; the simulator's
configuration (sensors, actions, agent): ``sim_runner.habitat_config``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import ACTIONS, CATEGORIES
from sim_runner import habitat_floors as floors
from sim_runner.habitat_categories import default_category_map, normalise
from sim_runner.habitat_checks import SceneDataError, require_annotations, scene_labels
from sim_runner.habitat_config import (
    checked_depth_range,
    disjoint_splits,
    fit_navmesh,
    import_habitat_sim,
    largest_island,
    observation,
    rotation_coeffs,
    simulator_configuration,
    target_objects,
)
from sim_runner.habitat_geometry import (
    footprint_candidates,
    habitat_to_world,
    heading_to_quaternion,
    nearest_ring,
    quaternion_to_heading,
    topdown_view_to_grid,
    world_to_habitat,
)
from sim_runner.nav_env import (
    AgentState,
    ObjectInstance,
    Observation,
    SimCamera,
    StepResult,
    SuccessCriterion,
)

#: habitat-lab's ObjectNav (objectnav_hm3d.yaml, objectnav_mp3d.yaml): success within 0.1 m
#: of a goal's view point, 500 steps.
OBJECTNAV_SUCCESS = SuccessCriterion(distance_m=0.1, max_steps=500, measured_to="view_points")
#: Starts further than this (m) from the navmesh are refused, as EmbeddedEnv refuses them.
START_SNAP_TOLERANCE_M = 0.1

#: The camera of nav_env.py's defaults (a module-level instance: defaults are evaluated once).
DEFAULT_CAMERA = SimCamera()
#: Cell size (m) of top_down_map (the occupancy map's 5 cm).
TOP_DOWN_RESOLUTION_M = 0.05

# PathFinder.is_navigable's own tests: the snapped point keeps x, z within 1 cm and y within 0.5 m.
_NAVIGABLE_XZ_TOL_M = 0.01
_NAVIGABLE_Y_TOL_M = 0.5
_MAX_SAMPLE_TRIES = 20

# ---- the environment ------------------------------------------------------------------------


class HabitatEnv:
    """NavEnv over habitat_sim.Simulator: RGB-D + semantic cameras, navmesh collisions, geodesics.

    scenes_by_split: split name -> scene ids (a .glb path, or a scene name of
    scene_dataset_config); the splits must be disjoint. camera: all three sensors share it.
    agent_radius_m, agent_height_m: the agent's cylinder, also used to (re)build the navmesh.
    category_map: object label -> one of categories (default: default_category_map; a scene
    dataset's own table: sim_runner.habitat_categories.read_category_table). categories: the
    classes the semantic images and geodesics name, in order (default the five CATEGORIES; an
    ObjectNav dataset's own, as ``tours --classes dataset`` walks them).
    allow_sliding: habitat-sim's wall sliding on blocked moves (habitat-lab's ObjectNav turns it
    off, and so does the default here).
    view_points: (scene id, category) -> (N, 3) Habitat positions the goal distance is measured
    to (an ObjectNav dataset's view points); where given, success is judged as habitat-lab's
    ObjectNav does (``success``), elsewhere to navigable points beside the objects' boxes.
    success: how episodes are judged (default: habitat-lab's ObjectNav, 0.1 m, 500 steps).
    depth_range_m: the depth sensor's (min, max) range (habitat_config.observation), or None.
    ``protocol_measures`` gives habitat-lab's SPL's l (at reset, as DistanceToGoal) and p (3-D).

    Positions are 2-D, so a scene's floor is chosen for an (x, y): the floor a start names
    (``AgentState.floor_height_m``), the agent's own point when it stands there, else the height
    of the point sample_navigable returned there (remembered per scene for this process), else
    the lowest floor navigable at (x, y).
    """

    name = "habitat"

    def __init__(
        self,
        scenes_by_split: dict[str, list[str]],
        scene_dataset_config: str | None = None,
        camera: SimCamera = DEFAULT_CAMERA,
        agent_radius_m: float = 0.18,
        agent_height_m: float = 0.88,
        category_map: dict[str, str] | None = None,
        *,
        allow_sliding: bool = False,
        gpu_device_id: int = 0,
        view_points: Mapping[tuple[str, str], np.ndarray] | None = None,
        success: SuccessCriterion = OBJECTNAV_SUCCESS,
        categories: Sequence[str] = CATEGORIES,
        depth_range_m: tuple[float, float] | None = None,
    ) -> None:
        self._scenes_by_split = disjoint_splits(scenes_by_split)
        self.categories = tuple(categories)
        mapping = default_category_map(self.categories) if category_map is None else category_map
        bad = sorted(set(mapping.values()) - set(self.categories))
        if bad:
            raise ValueError(f"category_map values must be in {self.categories}, got {bad}")
        if not (agent_radius_m > 0 and agent_height_m > 0):
            raise ValueError("agent_radius_m and agent_height_m must be > 0")
        self._hs = import_habitat_sim()
        self.camera = camera
        self.agent_radius_m = float(agent_radius_m)
        self.agent_height_m = float(agent_height_m)
        self._scene_dataset_config = scene_dataset_config
        self._category_map = {normalise(k): v for k, v in mapping.items()}
        self._allow_sliding = bool(allow_sliding)
        self._gpu_device_id = int(gpu_device_id)
        self._view_points = {
            k: np.asarray(v, dtype=np.float32).reshape(-1, 3)
            for k, v in (view_points or {}).items()
        }
        self.success = success
        self.depth_range_m = checked_depth_range(depth_range_m)
        self._reset_point: np.ndarray | None = None  # the agent's point at reset
        self._travelled_3d_m = 0.0  # metres moved since reset, 3-D (habitat-lab's SPL's p)

        self._sim: Any = None
        self._scene_id: str | None = None
        self._placed = False  # whether reset() has put the agent in the current scene
        self._objects: list[ObjectInstance] = []
        self._boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # semantic id -> centre, size
        self._category_of_id = np.full(1, -1, dtype=np.int16)  # semantic id -> category index
        self._instance_of_id = np.full(1, -1, dtype=np.int32)  # semantic id -> itself if target
        self._goal_points: dict[str, np.ndarray] = {}
        self._goal_paths: dict[str, Any] = {}
        self._largest_island: int | None = None
        self._floors: list[float] | None = None  # the scene's floor heights, once asked
        self._heights: dict[str, dict[tuple[float, float], float]] = {}

    # -- NavEnv --------------------------------------------------------------------------------

    def scenes(self, split: str) -> list[str]:
        """Scene ids of a split ([] for a split it was not given)."""
        return list(self._scenes_by_split.get(split, []))

    def load(self, scene_id: str) -> None:
        """Make scene_id current: (re)configure the simulator, fit the navmesh, index objects."""
        if scene_id == self._scene_id and self._sim is not None:
            return
        config = simulator_configuration(
            self._hs,
            scene_id,
            self._scene_dataset_config,
            self.camera,
            (self.agent_radius_m, self.agent_height_m),
            allow_sliding=self._allow_sliding,
            gpu_device_id=self._gpu_device_id,
        )
        if self._sim is None:
            self._sim = self._hs.Simulator(config)
        else:
            self._sim.reconfigure(config)
        try:
            require_annotations(scene_id, self._sim.semantic_scene)
        except SceneDataError:
            self.close()  # no half-loaded scene stays current
            raise
        self._scene_id = scene_id
        self._placed = False
        fit_navmesh(self._hs, self._sim, (self.agent_radius_m, self.agent_height_m), scene_id)
        self._index_objects()
        self._goal_points.clear()
        self._goal_paths.clear()
        self._floors = None
        self._largest_island = largest_island(self._sim.pathfinder)

    def reset(self, start: AgentState) -> Observation:
        """Place the agent at start, on the floor it names, and return its first frame.

        ValueError if no navmesh point lies within START_SNAP_TOLERANCE_M of the start.
        """
        sim = self._require_sim()
        point = self._navmesh_point(start.xy, start.floor_height_m)
        gap = math.inf
        if point is not None:
            px, py = habitat_to_world(point)
            gap = math.hypot(px - start.x, py - start.y)
        if point is None or gap > START_SNAP_TOLERANCE_M:
            raise ValueError(
                f"start ({start.x:.3f}, {start.y:.3f}) is not navigable in {self._scene_id!r} "
                f"(nearest navmesh point {gap:.2f} m away)"
            )
        state = self._hs.AgentState(
            position=point.astype(np.float32), rotation=heading_to_quaternion(start.heading_rad)
        )
        sim.get_agent(0).set_state(state)
        self._placed = True
        self._reset_point = self._agent_position()
        self._travelled_3d_m = 0.0
        return self._observation(sim.get_sensor_observations())

    def step(self, action: str) -> StepResult:
        """Execute one of ACTIONS ("stop" leaves the agent as it is)."""
        if action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")
        sim = self._require_placed()
        before = self._agent_position()
        if action == "stop":
            obs, collided = sim.get_sensor_observations(), False
        else:
            obs = sim.step(action)
            # Simulator.step sets "collided" when the navmesh filter shortened the move.
            collided = bool(obs.get("collided", False))
        after = self._agent_position()
        moved = float(np.hypot(after[0] - before[0], after[2] - before[2]))
        self._travelled_3d_m += float(np.linalg.norm(after - before))
        return StepResult(self._observation(obs), self.state, collided, moved)

    @property
    def state(self) -> AgentState:
        """The agent's world pose (metres, radians) and floor height, read back from habitat-sim.

        Before reset it is where habitat-sim put the agent on load (a random navigable point);
        before load (0, 0, 0): it must not raise, since a Protocol isinstance check reads it.
        """
        if self._sim is None:
            return AgentState(0.0, 0.0, 0.0)
        s = self._sim.get_agent(0).get_state()
        x, y = habitat_to_world(s.position)
        heading = quaternion_to_heading(rotation_coeffs(s.rotation))
        return AgentState(x, y, heading, float(np.asarray(s.position)[1]))

    def labels(self) -> list[str]:
        """The raw labels of the current scene's annotated objects, ours or not."""
        return scene_labels(self._require_sim().semantic_scene)

    def objects(self) -> list[ObjectInstance]:
        """The current scene's objects of our categories (instance_id = semantic id)."""
        self._require_sim()
        return list(self._objects)

    def geodesic_distance(
        self, xy: tuple[float, float], category: str, floor_height_m: float | None = None
    ) -> float:
        """Navmesh path length (m) from xy (on the floor at floor_height_m if given, else the
        class docstring's floor) to the nearest goal point of category; inf if none."""
        if category not in self.categories:
            raise ValueError(f"unknown category {category!r}; expected one of {self.categories}")
        self._require_sim()
        return self._geodesic_from(self._navmesh_point(xy, floor_height_m), category)

    def protocol_measures(self, category: str) -> tuple[float, float]:
        """(l, p) of habitat-lab's SPL for the episode since reset: the geodesic distance (m)
        from the agent's point at reset to the nearest goal point of category (inf if none is
        reachable), and the metres moved, summed over the steps' 3-D lengths."""
        self._require_placed()
        return self._geodesic_from(self._reset_point, category), self._travelled_3d_m

    def _geodesic_from(self, start: np.ndarray | None, category: str) -> float:
        """MultiGoalShortestPath distance from a navmesh point to category's goal points."""
        sim = self._sim
        ends = self._goals(category)
        if ends.shape[0] == 0 or start is None:
            return math.inf
        path = self._goal_paths.get(category)
        if path is None:
            # One object per category: it keeps the projected ends and bounds between queries.
            path = self._hs.MultiGoalShortestPath()
            path.requested_ends = ends
            self._goal_paths[category] = path
        path.requested_start = start.astype(np.float32)
        if not sim.pathfinder.find_path(path):
            return math.inf
        return float(path.geodesic_distance)

    def sample_navigable(self, rng: np.random.Generator) -> tuple[float, float]:
        """A random navigable point (world x, y metres) on the largest navmesh island.

        Deterministic per rng: the pathfinder (which seeds C's rand()) is seeded from it.
        """
        return habitat_to_world(self.sample_point(rng))

    def sample_point(self, rng: np.random.Generator) -> np.ndarray:
        """sample_navigable's point as habitat has it, (x, y_up, z): its height names the floor
        (remembered, so a reset at its (x, y) starts on that floor)."""
        pf = self._require_sim().pathfinder
        for _ in range(_MAX_SAMPLE_TRIES):
            pf.seed(int(rng.integers(0, 2**32 - 1)))
            point = self._random_point(pf)
            if np.all(np.isfinite(point)):
                floors.remember_height(self._heights.setdefault(str(self._scene_id), {}), point)
                return np.asarray(point, dtype=np.float64)
        raise RuntimeError(f"could not sample a navigable point in {self._scene_id!r}")

    def top_down_map(self, resolution_m: float = TOP_DOWN_RESOLUTION_M) -> OccupancyGrid:
        """Occupancy (0 free, 100 obstacle) of the agent's floor (the lowest one before reset).

        The navmesh holds where the agent's centre may be; free space is that grown by the
        agent's radius (a disk around each navigable cell), so walls keep their thickness.
        """
        pf = self._require_sim().pathfinder
        bounds_min = np.asarray(pf.get_bounds()[0], dtype=np.float64)
        height = self._agent_position()[1] if self._placed else float(bounds_min[1])
        navigable = np.asarray(pf.get_topdown_view(resolution_m, height), dtype=bool)
        k = round(self.agent_radius_m / resolution_m)
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
        free = cv2.dilate(navigable.astype(np.uint8), disk).astype(bool)
        return topdown_view_to_grid(free, bounds_min, resolution_m)

    def floor_heights(self) -> list[float]:
        """The current scene's floor heights (m, y_up, ascending), from its navmesh's samples."""
        if self._floors is None:
            self._floors = floors.navmesh_floor_heights(self._require_sim().pathfinder)
        return list(self._floors)

    def goal_points(self, category: str) -> np.ndarray:
        """(N, 3) Habitat points the goal distance of category is measured to."""
        return self._goals(category).copy()

    def start_height(self, start: AgentState) -> float | None:
        """The height (m, y_up) of the navmesh point a reset at start would use, or None."""
        point = self._navmesh_point(start.xy, start.floor_height_m)
        return None if point is None else float(point[1])

    def close(self) -> None:
        """Release the simulator (and its GL context)."""
        if self._sim is not None:
            self._sim.close()
        self._sim = None
        self._scene_id = None
        self._placed = False

    # -- configuration -------------------------------------------------------------------------

    def _index_objects(self) -> None:
        """Target objects of the semantic scene and the id -> category / instance tables."""
        self._objects, self._boxes = target_objects(self._sim.semantic_scene, self._category_map)
        n = max(self._boxes, default=0) + 1
        self._category_of_id = np.full(n, -1, dtype=np.int16)
        self._instance_of_id = np.full(n, -1, dtype=np.int32)
        for o in self._objects:
            self._category_of_id[o.instance_id] = self.categories.index(o.category)
            self._instance_of_id[o.instance_id] = o.instance_id

    # -- queries -------------------------------------------------------------------------------

    def _random_point(self, pf: Any) -> np.ndarray:
        if self._largest_island is not None:
            try:
                # Keeps starts off furniture tops and other small islands no episode can leave.
                point = pf.get_random_navigable_point(island_index=self._largest_island)
                return np.asarray(point, dtype=np.float64)
            except TypeError:  # a release with islands but without island sampling
                self._largest_island = None
        return np.asarray(pf.get_random_navigable_point(), dtype=np.float64)

    def _snap(self, point: np.ndarray) -> np.ndarray | None:
        """The navmesh point nearest point (3,) float64, or None (snap_point gives NaNs)."""
        snapped = np.asarray(
            self._sim.pathfinder.snap_point(point.astype(np.float32)), dtype=np.float64
        )
        return snapped if np.all(np.isfinite(snapped)) else None

    def _on_navmesh_at(
        self, point: np.ndarray, y_tol_m: float | None = _NAVIGABLE_Y_TOL_M
    ) -> np.ndarray | None:
        """The navmesh point directly at point's (x, z) (within y_tol_m of its height), or None."""
        s = self._snap(point)
        if s is None:
            return None
        if np.hypot(s[0] - point[0], s[2] - point[2]) > _NAVIGABLE_XZ_TOL_M:
            return None
        return s if y_tol_m is None or abs(s[1] - point[1]) <= y_tol_m else None

    def _navmesh_point(
        self, xy: tuple[float, float], floor_height_m: float | None = None
    ) -> np.ndarray | None:
        """A Habitat navmesh point (3,) for world xy, on the floor the class docstring chooses."""
        x, y = float(xy[0]), float(xy[1])
        if floor_height_m is not None:
            return self._snap(world_to_habitat(x, y, float(floor_height_m)))
        if self._placed:
            here = self._agent_position()
            if math.hypot(here[0] - x, -here[2] - y) < 1e-6:
                return here
        height = self._heights.get(str(self._scene_id), {}).get(floors.height_key(x, y))
        if height is None:
            height = floors.lowest_floor(self._sim.pathfinder, x, y, self._on_navmesh_at)
        return self._snap(world_to_habitat(x, y, height))

    def _goals(self, category: str) -> np.ndarray:
        """(N, 3) float32 Habitat goal points of all instances of category, cached per scene."""
        cached = self._goal_points.get(category)
        if cached is not None:
            return cached
        given = self._view_points.get((str(self._scene_id), category))
        if given is not None:
            self._goal_points[category] = given
            return given
        points: list[np.ndarray] = []
        for o in self._objects:
            if o.category != category:
                continue
            center, size = self._boxes[o.instance_id]
            floor = center[1] - 0.5 * size[1]  # the box's bottom: the floor it stands on
            xz, dist = footprint_candidates(center[[0, 2]], size[[0, 2]])
            found, found_dist = [], []
            for (px, pz), d in zip(xz, dist):
                s = self._on_navmesh_at(np.array([px, floor, pz]))
                if s is not None:
                    found.append(s)
                    found_dist.append(d)
            if found:
                keep = nearest_ring(np.asarray(found_dist))
                points.extend(p for p, k in zip(found, keep) if k)
            else:
                fallback = self._snap(np.array([center[0], floor, center[2]]))
                if fallback is not None:
                    points.append(fallback)
        ends = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        self._goal_points[category] = ends
        return ends

    # -- probes for the tour walker (sim_runner.learning.tours.worlds) ---------------------------

    def floor_mask(
        self, floor_height_m: float, resolution_m: float = TOP_DOWN_RESOLUTION_M
    ) -> OccupancyGrid:
        """Where the agent's centre may be on the floor at that height: 0 navigable, 100 not."""
        pf = self._require_sim().pathfinder
        bounds_min = np.asarray(pf.get_bounds()[0], dtype=np.float64)
        navigable = np.asarray(pf.get_topdown_view(resolution_m, floor_height_m), dtype=bool)
        return topdown_view_to_grid(navigable, bounds_min, resolution_m)

    def reach(self, xy: tuple[float, float], angle_rad: float, distance_m: float) -> float:
        """Metres the agent can go from xy (on its floor) along angle_rad, up to distance_m:
        habitat's own no-sliding step filter (PathFinder.try_step_no_sliding); 0 off the
        navmesh."""
        sim = self._require_placed()
        start = self._navmesh_point(xy, self._agent_position()[1])
        if start is None:
            return 0.0
        end = start + distance_m * np.array([math.cos(angle_rad), 0.0, -math.sin(angle_rad)])
        got = np.asarray(
            sim.pathfinder.try_step_no_sliding(start.astype(np.float32), end.astype(np.float32)),
            dtype=np.float64,
        )
        return min(float(np.hypot(got[0] - start[0], got[2] - start[2])), distance_m)

    def view(self, xy: tuple[float, float], heading_rad: float) -> Observation:
        """The frame at a pose on the agent's floor, the agent left where it was."""
        sim = self._require_placed()
        agent = sim.get_agent(0)
        saved = agent.get_state()
        point = self._navmesh_point(xy, self._agent_position()[1])
        if point is None:
            raise ValueError(f"({xy[0]:.2f}, {xy[1]:.2f}) is off the navmesh")
        rotation = heading_to_quaternion(heading_rad)
        agent.set_state(self._hs.AgentState(position=point.astype(np.float32), rotation=rotation))
        try:
            return self._observation(sim.get_sensor_observations())
        finally:
            agent.set_state(saved)

    # -- plumbing ------------------------------------------------------------------------------

    def _observation(self, obs: Mapping[str, Any]) -> Observation:
        return observation(obs, self._category_of_id, self._instance_of_id, self.depth_range_m)

    def _agent_position(self) -> np.ndarray:
        return np.asarray(self._sim.get_agent(0).get_state().position, dtype=np.float64)

    def _require_sim(self) -> Any:
        if self._sim is None:
            raise RuntimeError("no scene loaded: call load(scene_id) first")
        return self._sim

    def _require_placed(self) -> Any:
        sim = self._require_sim()
        if not self._placed:
            raise RuntimeError("the agent is not placed: call reset(start) first")
        return sim
