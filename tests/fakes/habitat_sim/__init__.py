"""A TEST DOUBLE of habitat_sim: habitat-sim ships through conda only and cannot be installed here.

It implements the part of habitat-sim 0.3.x's Python API that ``sim_runner.habitat_env`` uses,
with the real names, constructor signatures and conventions (checked against habitat-sim's
v0.3.0 to v0.3.3 sources; tests/sim_runner/test_habitat_names.py keeps the table):

- records with fixed attributes (habitat_sim._records, agent.py): a misspelt name raises
  AttributeError;
- y up, agents look along their local -z; ``Agent.get_state().rotation`` is a quaternion
  (numpy-quaternion's type, habitat_sim._quaternion), ``set_state`` takes a quaternion or
  ``[x, y, z, w]`` coefficients (agent.py);
- a navmesh of the agent centres, snapping inside Detour's search box, steps with or without
  sliding as ``SimulatorConfiguration.allow_sliding`` says, ``"collided"`` in ``step``'s
  observations when the filter shortened a move, islands, and its own geodesic (nav.py,
  _geodesic.py: nothing of the project's planner);
- scenes of several floors, each a flat grid (_floors.py); no stairs, so floors never connect.

What it is not: no meshes, physics or stairs; ``scene_dataset_config_file`` is accepted
whatever it names (habitat-sim, too, goes on with a missing file: it makes an empty dataset).

Scenes are small JSON files (a ".glb" here holds JSON): floors at heights, their walls, and
semantic objects with raw HM3D-style names (``"office chair"``), each floor rendered by the
embedded simulator's raycaster. ``"aabb": "range3d"`` gives objects habitat-sim 0.3.3's box
(``center()`` and ``size()`` methods), ``"bbox"`` the older one (``center`` and ``sizes``);
``"semantic": false`` a scene without semantic annotations (its objects stand there, but the
semantic scene is empty and the semantic camera sees id 0).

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
from pathlib import Path
from typing import Any

import numpy as np

from sim_runner.embedded.render import render
from sim_runner.nav_env import SimCamera

from . import agent, utils  # noqa: F401  (habitat_sim.agent, habitat_sim.utils)
from ._floors import Floor
from ._records import (
    BBox,
    CameraSensorSpec,
    Configuration,
    Range3D,
    Record,
    SemanticCategory,
    SemanticObject,
    SemanticScene,
    SensorSubType,
    SensorType,
    SimulatorConfiguration,
)
from .agent import ActionSpec, ActuationSpec, Agent, AgentConfiguration, AgentState
from .nav import MultiGoalShortestPath, NavMeshSettings, PathFinder, ShortestPath
from .utils.common import quat_rotate_vector

__version__ = "0.3.3-fake"
LOG: list[Configuration] = []

__all__ = [
    "LOG", "ActionSpec", "ActuationSpec", "Agent", "AgentConfiguration", "AgentState",
    "CameraSensorSpec", "Configuration", "MultiGoalShortestPath", "NavMeshSettings",
    "PathFinder", "SensorSubType", "SensorType", "ShortestPath", "Simulator",
    "SimulatorConfiguration",
]  # fmt: skip


def _semantic_scene(spec: dict[str, Any], floors: list[Floor]) -> SemanticScene:
    if not spec.get("semantic", True):
        return SemanticScene([])
    box = Range3D if spec.get("aabb", "range3d") == "range3d" else BBox
    objects = []
    for f, fspec in zip(floors, spec["floors"], strict=True):
        for o in fspec.get("objects", []):
            x0, y0, x1, y1 = o["box"]
            center = np.array([(x0 + x1) / 2, f.height + o["height"] / 2, -(y0 + y1) / 2])
            size = np.array([abs(x1 - x0), o["height"], abs(y1 - y0)])
            category = SemanticCategory(o["name"])
            objects.append(SemanticObject(int(o["semantic_id"]), category, box(center, size)))
    return SemanticScene(objects)


class Simulator(Record):
    __slots__ = ("_agent", "_floors", "_pathfinder", "_semantic", "_semantic_ids", "config")

    def __init__(self, config: Configuration) -> None:
        self._pathfinder = PathFinder()
        self.reconfigure(config)

    @property
    def pathfinder(self) -> PathFinder:
        return self._pathfinder

    @property
    def semantic_scene(self) -> SemanticScene:
        return self._semantic

    def reconfigure(self, configuration: Configuration) -> None:
        LOG.append(configuration)
        self.config = configuration
        spec = json.loads(Path(configuration.sim_cfg.scene_id).read_text())
        res = float(spec.get("resolution_m", 0.05))
        self._floors = [Floor(f, res) for f in spec["floors"]]
        self._semantic = _semantic_scene(spec, self._floors)
        self._semantic_ids = bool(spec.get("semantic", True))
        # As a scene's shipped .navmesh: built for habitat's default agent (0.1 m radius).
        self.recompute_navmesh(self._pathfinder, NavMeshSettings())
        wanted = configuration.sim_cfg.navmesh_settings
        if wanted is not None and wanted != self._pathfinder.nav_mesh_settings:
            self.recompute_navmesh(self._pathfinder, wanted)
        self._agent = Agent(configuration.agents[0], self.step_filter)
        start = self._pathfinder.get_random_navigable_point()
        self._agent.set_state(AgentState(start, [0.0, 0.0, 0.0, 1.0]), is_initial=True)

    def recompute_navmesh(self, pathfinder: PathFinder, navmesh_settings: NavMeshSettings) -> bool:
        pathfinder._load(self._floors, navmesh_settings)
        return True

    def get_agent(self, agent_id: int) -> Agent:
        if agent_id != 0:
            raise IndexError(f"agent {agent_id}: the double has one agent")
        return self._agent

    def seed(self, new_seed: int) -> None:
        self._pathfinder.seed(new_seed)

    def close(self, destroy: bool = True) -> None:
        self._floors = []

    # -- acting and seeing ---------------------------------------------------------------------

    def step_filter(self, start_pos: Any, end_pos: Any) -> np.ndarray:
        """The navmesh filter of a move, as configured: sliding or not."""
        if not self._pathfinder.is_loaded:
            return np.asarray(end_pos)
        if self.config.sim_cfg.allow_sliding:
            return self._pathfinder.try_step(start_pos, end_pos)
        return self._pathfinder.try_step_no_sliding(start_pos, end_pos)

    def step(self, action: Any, dt: float = 1.0 / 60.0) -> dict[str, Any]:
        collided = self._agent.act(action)
        obs = self.get_sensor_observations()
        obs["collided"] = collided
        return obs

    def get_sensor_observations(self, agent_ids: int = 0) -> dict[str, Any]:
        state = self._agent.get_state()
        y = float(state.position[1])
        floor = min(self._floors, key=lambda f: abs(f.height - y))
        forward = quat_rotate_vector(state.rotation, np.array([0.0, 0.0, -1.0]))
        heading = math.atan2(-forward[2], forward[0])
        out: dict[str, Any] = {}
        for spec in self.config.agents[0].sensor_specifications:
            rows, cols = spec.resolution
            camera = SimCamera(
                width=cols, height=rows, hfov_deg=float(spec.hfov), height_m=spec.position[1]
            )
            x, yw = float(state.position[0]), float(-state.position[2])
            obs = render(floor.house, x, yw, heading, camera)
            if spec.sensor_type == SensorType.COLOR:
                alpha = np.full((rows, cols, 1), 255, np.uint8)
                out[spec.uuid] = np.concatenate([obs.rgb, alpha], axis=2)
            elif spec.sensor_type == SensorType.DEPTH:
                out[spec.uuid] = obs.depth
            else:
                out[spec.uuid] = self._semantic_frame(floor, obs.instance)
        return out

    def _semantic_frame(self, floor: Floor, instance: np.ndarray) -> np.ndarray:
        table = np.zeros(max(floor.semantic_of, default=0) + 2, np.uint32)
        if self._semantic_ids:
            for house_id, sid in floor.semantic_of.items():
                table[house_id] = sid
        return np.where(instance >= 0, table[np.maximum(instance, 0)], 0).astype(np.uint32)
