"""Every habitat_sim name the Habitat adapter uses, checked against habitat-sim's sources.

HABITAT_NAMES is the table: each name the adapter (sim_runner.habitat_env, habitat_config,
habitat_geometry, objectnav) takes from habitat_sim, with the habitat-sim releases whose source
it was checked in (bindings in src/esp/bindings, Python in src_python/habitat_sim). Module-level
names are read from the adapter's source (``hs.X``, ``self._hs.X``, ``habitat_sim.X`` and
``from habitat_sim... import``); names on habitat-sim's objects are what the adapter touched on
the test double's objects (its records log the uses by sim_runner modules) during a session
that calls every HabitatEnv method. A name outside the table fails here: check it in
habitat-sim's source first, then add it with the releases it is in.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest

from sim_runner.nav_env import AgentState, SimCamera
from tests.sim_runner.test_habitat_fake import SCENE_A, SCENE_B, make_env

ROOT = Path(__file__).resolve().parents[2]
ADAPTER = [ROOT / "sim_runner" / f for f in ("habitat_env.py", "habitat_config.py")]
V030_033 = ("0.3.0", "0.3.1", "0.3.2", "0.3.3")

#: name -> the habitat-sim releases it was checked in.
HABITAT_NAMES: dict[str, tuple[str, ...]] = {
    # module level (habitat_sim/__init__.py re-exports)
    "Simulator": V030_033,
    "Configuration": V030_033,
    "SimulatorConfiguration": V030_033,
    "CameraSensorSpec": V030_033,
    "SensorType.COLOR": V030_033,
    "SensorType.DEPTH": V030_033,
    "SensorType.SEMANTIC": V030_033,
    "SensorSubType.PINHOLE": V030_033,
    "AgentState": V030_033,
    "MultiGoalShortestPath": V030_033,
    "NavMeshSettings": V030_033,
    "agent.ActionSpec": V030_033,
    "agent.ActuationSpec": V030_033,
    "agent.AgentConfiguration": V030_033,
    "utils.common.quat_to_coeffs": V030_033,
    # SimulatorConfiguration (SimBindings.cpp)
    "SimulatorConfiguration.scene_id": V030_033,
    "SimulatorConfiguration.scene_dataset_config_file": V030_033,
    "SimulatorConfiguration.enable_physics": V030_033,
    "SimulatorConfiguration.allow_sliding": V030_033,
    "SimulatorConfiguration.gpu_device_id": V030_033,
    # CameraSensorSpec (SensorBindings.cpp: SensorSpec, VisualSensorSpec, CameraSensorSpec)
    "CameraSensorSpec.uuid": V030_033,
    "CameraSensorSpec.sensor_type": V030_033,
    "CameraSensorSpec.sensor_subtype": V030_033,
    "CameraSensorSpec.resolution": V030_033,
    "CameraSensorSpec.position": V030_033,
    "CameraSensorSpec.hfov": V030_033,
    # Simulator (simulator.py, SimBindings.cpp)
    "Simulator.reconfigure": V030_033,
    "Simulator.get_agent": V030_033,
    "Simulator.get_sensor_observations": V030_033,
    "Simulator.step": V030_033,
    "Simulator.close": V030_033,
    "Simulator.pathfinder": V030_033,
    "Simulator.semantic_scene": V030_033,
    "Simulator.recompute_navmesh": V030_033,
    # Agent, AgentState (agent/agent.py)
    "Agent.get_state": V030_033,
    "Agent.set_state": V030_033,
    "AgentState.position": V030_033,
    "AgentState.rotation": V030_033,
    # PathFinder, NavMeshSettings, MultiGoalShortestPath (ShortestPathBindings.cpp)
    "PathFinder.find_path": V030_033,
    "PathFinder.seed": V030_033,
    "PathFinder.get_random_navigable_point": V030_033,
    "PathFinder.get_bounds": V030_033,
    "PathFinder.get_topdown_view": V030_033,
    "PathFinder.snap_point": V030_033,
    "PathFinder.try_step_no_sliding": V030_033,
    "PathFinder.is_loaded": V030_033,
    "PathFinder.nav_mesh_settings": V030_033,
    "PathFinder.num_islands": V030_033,
    "PathFinder.island_area": V030_033,
    "NavMeshSettings.set_defaults": V030_033,
    "NavMeshSettings.agent_radius": V030_033,
    "NavMeshSettings.agent_height": V030_033,
    "MultiGoalShortestPath.requested_start": V030_033,
    "MultiGoalShortestPath.requested_ends": V030_033,
    "MultiGoalShortestPath.geodesic_distance": V030_033,
    # the semantic scene (SceneBindings.cpp; the box: Bindings.cpp's BBox before 0.3.3)
    "SemanticScene.objects": V030_033,
    "SemanticObject.semantic_id": V030_033,
    "SemanticObject.category": V030_033,
    "SemanticObject.aabb": V030_033,
    "SemanticCategory.name": V030_033,
    "Range3D.center": ("0.3.3",),  # magnum.Range3D: methods
    "Range3D.size": ("0.3.3",),
    "BBox.center": ("0.3.0", "0.3.1", "0.3.2"),  # box3f: properties
    "BBox.sizes": ("0.3.0", "0.3.1", "0.3.2"),
}

_MODULE_ROOTS = ("hs", "habitat_sim")


def _chain(node: ast.AST) -> list[str] | None:
    """["hs", "agent", "ActionSpec"] of an attribute chain rooted at the habitat_sim module
    (hs, self._hs or habitat_sim), else None."""
    names: list[str] = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name) and node.id in _MODULE_ROOTS:
        return names[::-1]
    if names and names[-1] == "_hs" and isinstance(node, ast.Name) and node.id == "self":
        return names[-2::-1]
    return None


def module_names(source: str) -> set[str]:
    """The habitat_sim module-level names a source uses (longest chains: "agent.ActionSpec")."""
    tree = ast.parse(source)
    found: set[str] = set()
    inner = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and id(node) not in inner:
            chain = _chain(node)
            if chain:
                found.add(".".join(chain))
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("habitat_sim"):
            prefix = node.module.removeprefix("habitat_sim").lstrip(".")
            found |= {".".join(filter(None, (prefix, a.name))) for a in node.names}
    return found


def test_the_module_names_reader_sees_each_way_of_naming_habitat_sim() -> None:
    source = (
        "def f(hs, self):\n"
        "    hs.agent.ActionSpec('a', hs.agent.ActuationSpec(amount=1))\n"
        "    self._hs.AgentState(position=1)\n"
        "    from habitat_sim.utils.common import quat_to_coeffs\n"
        "    import habitat_sim\n"
        "    habitat_sim.Simulator\n"
    )
    assert module_names(source) == {
        "agent.ActionSpec", "agent.ActuationSpec", "AgentState", "utils.common.quat_to_coeffs",
        "Simulator",
    }  # fmt: skip


def test_the_adapter_uses_only_checked_module_names() -> None:
    used = set().union(*(module_names(p.read_text()) for p in ADAPTER))
    assert used, "the reader found no habitat_sim name in the adapter"
    assert used <= set(HABITAT_NAMES), sorted(used - set(HABITAT_NAMES))


def _session(habitat_sim) -> None:
    """Every HabitatEnv method, on both scenes (Range3D and BBox boxes)."""
    rng = np.random.default_rng(0)
    env = make_env(habitat_sim, camera=SimCamera(width=16, height=12, hfov_deg=79.0))
    for scene in (SCENE_A, SCENE_B):
        env.load(scene)
        env.objects()
        env.top_down_map()
        env.floor_mask(0.1)
        env.floor_heights()
        x, y = env.sample_navigable(rng)
        env.reset(AgentState(x, y, 0.0))
        for action in ("move_forward", "turn_left", "turn_right", "stop"):
            env.step(action)
        env.geodesic_distance((x, y), "chair")
        env.reach((x, y), 0.3, 1.0)
        env.view((x, y), 1.0)
        _ = env.state
    env.close()


def test_the_adapter_touches_only_checked_names_on_habitat_objects(habitat_sim) -> None:
    from habitat_sim._records import USED

    USED.clear()
    _session(habitat_sim)
    assert {"PathFinder.find_path", "Agent.set_state", "Range3D.center", "BBox.sizes"} <= USED
    assert set(USED) <= set(HABITAT_NAMES), sorted(USED - set(HABITAT_NAMES))


@pytest.mark.parametrize("name", sorted(HABITAT_NAMES))
def test_the_double_has_each_name_of_the_table(habitat_sim, name: str) -> None:
    owner, _, attr = name.rpartition(".")
    holder = habitat_sim
    for part in owner.split(".") if owner else []:
        holder = getattr(holder, part, None) or getattr(habitat_sim._records, part)
    if inspect.isclass(holder) and attr in getattr(holder, "__slots__", ()):
        return  # an instance attribute
    assert hasattr(holder, attr), f"the double lacks {name}"
