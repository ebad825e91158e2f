"""A TEST DOUBLE of habitat_sim: habitat-sim ships through conda only and cannot be installed here.

It implements the part of habitat-sim 0.3.x's Python API that ``sim_runner.habitat_env`` uses,
with habitat's conventions: y up, agents look along their local -z, rotations as [x, y, z, w]
coefficients, a navmesh holding the agent centres (free space eroded by the agent's radius),
``snap_point`` giving NaNs off the navmesh, ``PathFinder.get_topdown_view`` rows along +z, and
``"collided"`` in ``Simulator.step``'s observations when the navmesh filter shortened a move
(no wall sliding). What it is not: no meshes, physics or stairs; floors are flat grids.

Scenes are small JSON files (a ".glb" here holds JSON): floors at heights, their walls, and
semantic objects with raw HM3D-style names (``"office chair"``), each floor rendered by the
embedded simulator's raycaster. ``"aabb": "range3d"`` gives objects habitat-sim 0.3.3's box
(``center()`` and ``size()`` methods), ``"bbox"`` the older one (``center`` and ``sizes``).

    {"aabb": "range3d", "resolution_m": 0.05,
     "floors": [{"height": 0.1, "x": [-1, 7], "y": [-1, 6], "walls": [[x0, y0, x1, y1]],
                 "objects": [{"semantic_id": 11, "name": "office chair",
                              "box": [x0, y0, x1, y1], "height": 0.9}]}]}

Floor boxes and walls are in the world frame the harness uses (x, y on the floor, y_world =
-z_habitat). ``LOG`` records each configuration built, for contract tests.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from service.planning import distance_field, sample_field, traversible_mask
from sim_runner.embedded.house import SURFACE_WALL, WALL_HEIGHT_M, House
from sim_runner.embedded.render import render
from sim_runner.nav_env import SimCamera

from . import agent  # noqa: F401  (habitat_sim.agent)
from .agent import AgentState

__version__ = "0.3.3-fake"
LOG: list[Configuration] = []


class SensorType:
    COLOR, DEPTH, SEMANTIC = "color", "depth", "semantic"


class SensorSubType:
    PINHOLE = "pinhole"


@dataclass
class CameraSensorSpec:
    uuid: str = ""
    sensor_type: str = SensorType.COLOR
    sensor_subtype: str = SensorSubType.PINHOLE
    resolution: list[int] = field(default_factory=lambda: [128, 128])  # [rows, cols]
    position: list[float] = field(default_factory=lambda: [0.0, 1.5, 0.0])
    hfov: float = 90.0


@dataclass
class SimulatorConfiguration:
    scene_id: str = ""
    scene_dataset_config_file: str = "default"
    enable_physics: bool = True
    allow_sliding: bool = True
    gpu_device_id: int = 0


@dataclass
class Configuration:
    sim_cfg: SimulatorConfiguration
    agents: list[Any]


@dataclass
class NavMeshSettings:
    agent_radius: float = 0.1
    agent_height: float = 1.5

    def set_defaults(self) -> None:
        self.agent_radius, self.agent_height = 0.1, 1.5


@dataclass
class MultiGoalShortestPath:
    requested_start: Any = None
    requested_ends: Any = None
    geodesic_distance: float = math.inf


class _Category:
    def __init__(self, name: str) -> None:
        self._name = name

    def name(self, mapping: str = "") -> str:
        return self._name


class Range3D:
    """habitat-sim >= 0.3.3's box: center() and size() are methods."""

    def __init__(self, center: np.ndarray, size: np.ndarray) -> None:
        self._c, self._s = center, size

    def center(self) -> np.ndarray:
        return self._c

    def size(self) -> np.ndarray:
        return self._s


class BBox:
    """habitat-sim < 0.3.3's box: center and sizes are properties."""

    def __init__(self, center: np.ndarray, size: np.ndarray) -> None:
        self.center, self.sizes = center, size


@dataclass
class SemanticObject:
    semantic_id: int
    category: _Category
    aabb: Any


class _Floor:
    """One storey: its house grid, the navmesh (agent centres) and the semantic ids."""

    def __init__(self, spec: dict[str, Any], res: float) -> None:
        self.height = float(spec["height"])
        (x0, x1), (y0, y1) = spec["x"], spec["y"]
        shape = (round((y1 - y0) / res), round((x1 - x0) / res))
        house = House.blank(shape, res, (x0, y0))
        house.room[:] = 0
        edge = np.ones(shape, bool)
        edge[2:-2, 2:-2] = False  # the outer wall, two cells thick
        for wx0, wy0, wx1, wy1 in spec.get("walls", []):
            r0, c0 = house.world_to_cell(wx0, wy0)
            r1, c1 = house.world_to_cell(wx1, wy1)
            edge[min(r0, r1) : max(r0, r1) + 1, min(c0, c1) : max(c0, c1) + 1] = True
        house.height[edge], house.surface[edge], house.room[edge] = WALL_HEIGHT_M, SURFACE_WALL, -1
        self.semantic_of: dict[int, int] = {}
        for obj in spec.get("objects", []):
            # Rendered as a target box (the raycaster gives instance ids of targets only).
            made = house.add_object("bed", tuple(obj["box"]), float(obj["height"]), "bed")
            self.semantic_of[made.id] = int(obj["semantic_id"])
        self.house = house
        self.occupancy = house.occupancy_grid()
        self.navigable = np.zeros(shape, bool)

    def fit(self, radius: float) -> None:
        self.navigable = traversible_mask(self.occupancy, radius, "occupied")


class PathFinder:
    def __init__(self, sim: Simulator) -> None:
        self._sim = sim
        self.is_loaded = False
        self.nav_mesh_settings: NavMeshSettings | None = None
        self._rng = np.random.default_rng(0)

    # -- geometry ------------------------------------------------------------------------------

    def _floor_near(self, y: float) -> _Floor:
        return min(self._sim._floors, key=lambda f: abs(f.height - y))

    def _cell(self, floor: _Floor, x: float, z: float) -> tuple[int, int]:
        return floor.occupancy.world_to_cell(x, -z)

    def get_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        floors = self._sim._floors
        g = floors[0].occupancy
        (h, w), res, (ox, oy) = g.shape, g.resolution_m, g.origin_xy
        lo = np.array([ox, min(f.height for f in floors), -(oy + h * res)], np.float32)
        hi = np.array([ox + w * res, max(f.height for f in floors) + 1.0, -oy], np.float32)
        return lo, hi

    def snap_point(self, point: Any) -> np.ndarray:
        x, y, z = (float(v) for v in point)
        floor = self._floor_near(y)
        if abs(floor.height - y) > 4.0:
            return np.full(3, np.nan, np.float32)
        r, c = self._cell(floor, x, z)
        nav = floor.navigable
        if 0 <= r < nav.shape[0] and 0 <= c < nav.shape[1] and nav[r, c]:
            return np.array([x, floor.height, z], np.float32)
        rows, cols = np.nonzero(nav)
        if rows.size == 0:
            return np.full(3, np.nan, np.float32)
        g = floor.occupancy
        cx = g.origin_xy[0] + (cols + 0.5) * g.resolution_m
        cy = g.origin_xy[1] + (rows + 0.5) * g.resolution_m
        k = int(np.argmin(np.hypot(cx - x, cy + z)))
        return np.array([cx[k], floor.height, -cy[k]], np.float32)

    def is_navigable(self, point: Any) -> bool:
        s = self.snap_point(point)
        return bool(np.all(np.isfinite(s)) and math.hypot(s[0] - point[0], s[2] - point[2]) < 0.01)

    def try_step_no_sliding(self, start: Any, end: Any) -> np.ndarray:
        """The farthest point of the segment whose 1 cm sub-steps all stay navigable: habitat's
        filter stops at the navmesh's edge instead of sliding along it."""
        a, b = np.asarray(start, np.float64), np.asarray(end, np.float64)
        floor = self._floor_near(float(a[1]))
        nav = floor.navigable
        n = max(1, math.ceil(float(np.hypot(*(b - a)[[0, 2]])) / 0.01))
        last = a
        for k in range(1, n + 1):
            p = a + (b - a) * (k / n)
            r, c = self._cell(floor, p[0], p[2])
            if not (0 <= r < nav.shape[0] and 0 <= c < nav.shape[1] and nav[r, c]):
                break
            last = p
        return np.array([last[0], floor.height, last[2]], np.float32)

    def get_topdown_view(self, meters_per_pixel: float, height: float) -> np.ndarray:
        floor = self._floor_near(height)
        lo, hi = self.get_bounds()
        xs = lo[0] + meters_per_pixel * np.arange(math.floor((hi[0] - lo[0]) / meters_per_pixel))
        zs = lo[2] + meters_per_pixel * np.arange(math.floor((hi[2] - lo[2]) / meters_per_pixel))
        g = floor.occupancy
        cols = np.floor((xs - g.origin_xy[0]) / g.resolution_m).astype(int)
        rows = np.floor((-zs - g.origin_xy[1]) / g.resolution_m).astype(int)
        rows = np.clip(rows, 0, g.shape[0] - 1)
        cols = np.clip(cols, 0, g.shape[1] - 1)
        return floor.navigable[rows[:, None], cols[None, :]]

    # -- queries -------------------------------------------------------------------------------

    def seed(self, s: int) -> None:
        self._rng = np.random.default_rng(s)

    @property
    def num_islands(self) -> int:
        return len(self._sim._floors)

    def island_area(self, i: int) -> float:
        f = self._sim._floors[i]
        return float(f.navigable.sum()) * f.occupancy.resolution_m**2

    def get_random_navigable_point(self, island_index: int = -1) -> np.ndarray:
        floors = self._sim._floors
        floor = floors[island_index] if island_index >= 0 else floors[0]
        rows, cols = np.nonzero(floor.navigable)
        k = int(self._rng.integers(rows.size))
        g = floor.occupancy
        x = g.origin_xy[0] + (cols[k] + 0.5) * g.resolution_m
        y = g.origin_xy[1] + (rows[k] + 0.5) * g.resolution_m
        return np.array([x, floor.height, -y], np.float32)

    def find_path(self, path: MultiGoalShortestPath) -> bool:
        start = np.asarray(path.requested_start, np.float64)
        floor = self._floor_near(float(start[1]))
        ends = [
            e
            for e in np.asarray(path.requested_ends, np.float64).reshape(-1, 3)
            if abs(e[1] - floor.height) < 0.5
        ]  # no stairs: other floors are unreachable
        if not ends:
            path.geodesic_distance = math.inf
            return False
        g = floor.occupancy
        src = np.array(
            [
                [
                    (-e[2] - g.origin_xy[1]) / g.resolution_m,
                    (e[0] - g.origin_xy[0]) / g.resolution_m,
                ]
                for e in ends
            ]
        )
        field = distance_field(floor.navigable, src, g.resolution_m)
        rc = (
            (-start[2] - g.origin_xy[1]) / g.resolution_m,
            (start[0] - g.origin_xy[0]) / g.resolution_m,
        )
        d = float(sample_field(field, rc))
        path.geodesic_distance = d
        return math.isfinite(d)


class _Agent:
    def __init__(self, sim: Simulator) -> None:
        self._sim = sim
        self.state = AgentState(np.zeros(3, np.float32), np.array([0, 0, 0, 1], np.float64))

    def get_state(self) -> AgentState:
        return AgentState(self.state.position.copy(), self.state.rotation.copy())

    def set_state(self, state: AgentState) -> None:
        self.state = AgentState(
            np.asarray(state.position, np.float32).copy(),
            np.asarray(state.rotation, np.float64).copy(),
        )


class Simulator:
    def __init__(self, config: Configuration) -> None:
        self.pathfinder = PathFinder(self)
        self._agent = _Agent(self)
        self.reconfigure(config)

    def reconfigure(self, config: Configuration) -> None:
        LOG.append(config)
        self.config = config
        spec = json.loads(Path(config.sim_cfg.scene_id).read_text())
        res = float(spec.get("resolution_m", 0.05))
        self._floors = [_Floor(f, res) for f in spec["floors"]]
        box = Range3D if spec.get("aabb", "range3d") == "range3d" else BBox
        objects = []
        for f, fspec in zip(self._floors, spec["floors"], strict=True):
            for o in fspec.get("objects", []):
                x0, y0, x1, y1 = o["box"]
                center = np.array([(x0 + x1) / 2, f.height + o["height"] / 2, -(y0 + y1) / 2])
                size = np.array([abs(x1 - x0), o["height"], abs(y1 - y0)])
                objects.append(
                    SemanticObject(int(o["semantic_id"]), _Category(o["name"]), box(center, size))
                )
        self.semantic_scene = type("SemanticScene", (), {"objects": objects})()
        # As a scene's shipped .navmesh: built for habitat's default agent (0.1 m radius).
        self.recompute_navmesh(self.pathfinder, NavMeshSettings())
        self._agent.set_state(
            AgentState(self.pathfinder.get_random_navigable_point(0), np.array([0, 0, 0, 1.0]))
        )

    def recompute_navmesh(self, pathfinder: PathFinder, settings: NavMeshSettings) -> bool:
        for f in self._floors:
            f.fit(settings.agent_radius)
        pathfinder.is_loaded = True
        pathfinder.nav_mesh_settings = NavMeshSettings(settings.agent_radius, settings.agent_height)
        return True

    def get_agent(self, index: int) -> _Agent:
        return self._agent

    def close(self) -> None:
        self._floors = []

    # -- acting and seeing ---------------------------------------------------------------------

    def _amount(self, name: str) -> float:
        return float(self.config.agents[0].action_space[name].actuation.amount)

    def step(self, action: str) -> dict[str, Any]:
        s = self._agent.state
        theta = 2.0 * math.atan2(s.rotation[1], s.rotation[3])
        collided = False
        if action in ("turn_left", "turn_right"):
            theta += math.radians(self._amount(action)) * (1 if action == "turn_left" else -1)
        elif action == "move_forward":
            step = self._amount(action)
            direction = np.array([-math.sin(theta), 0.0, -math.cos(theta)])
            target = s.position + step * direction
            if self.pathfinder.is_navigable(target):
                s.position = target.astype(np.float32)
            else:  # the navmesh filter: as far as the mesh goes, no sliding
                for k in range(100, -1, -1):
                    p = s.position + (k / 100) * step * direction
                    if self.pathfinder.is_navigable(p):
                        s.position = p.astype(np.float32)
                        break
                collided = True
        s.rotation = np.array([0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)])
        obs = self.get_sensor_observations()
        obs["collided"] = collided
        return obs

    def get_sensor_observations(self) -> dict[str, Any]:
        s = self._agent.state
        floor = self.pathfinder._floor_near(float(s.position[1]))
        theta = 2.0 * math.atan2(s.rotation[1], s.rotation[3])
        out: dict[str, Any] = {}
        for spec in self.config.agents[0].sensor_specifications:
            rows, cols = spec.resolution
            camera = SimCamera(
                width=cols, height=rows, hfov_deg=spec.hfov, height_m=spec.position[1]
            )
            obs = render(
                floor.house,
                float(s.position[0]),
                float(-s.position[2]),
                theta + math.pi / 2,
                camera,
            )
            if spec.sensor_type == SensorType.COLOR:
                alpha = np.full((rows, cols, 1), 255, np.uint8)
                out[spec.uuid] = np.concatenate([obs.rgb, alpha], axis=2)
            elif spec.sensor_type == SensorType.DEPTH:
                out[spec.uuid] = obs.depth
            else:
                table = np.zeros(max(floor.semantic_of, default=0) + 2, np.uint32)
                for house_id, sid in floor.semantic_of.items():
                    table[house_id] = sid
                ids = np.where(obs.instance >= 0, table[np.maximum(obs.instance, 0)], 0)
                out[spec.uuid] = ids.astype(np.uint32)
        return out
