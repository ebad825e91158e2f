"""habitat-sim's side of the Habitat backend: configuration (simulator, sensors, actions,
agent), the scene's target objects, and observations and rotations as habitat returns them.

Written against habitat-sim 0.3.0 to 0.3.3 (``SimulatorConfiguration``, ``CameraSensorSpec``,
``agent.ActionSpec``/``ActuationSpec``, ``agent.AgentConfiguration``, ``Configuration``); the
module ``hs`` is passed in, so this file imports without habitat-sim.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from client.vocabulary import FORWARD_STEP_M, TURN_RAD
from sim_runner.habitat_categories import target_category
from sim_runner.habitat_geometry import habitat_to_world, lookup_ids
from sim_runner.nav_env import ObjectInstance, Observation, SimCamera

#: The sensors' names in an observation.
UUID_RGB = "rgb"
UUID_DEPTH = "depth"
UUID_SEMANTIC = "semantic"


def import_habitat_sim() -> Any:
    """The habitat_sim module, or a RuntimeError that says how to install it."""
    try:
        import habitat_sim
    except ImportError as e:
        raise RuntimeError(
            "habitat-sim is not installed: the Habitat backend needs it; install it with conda "
            "(conda install habitat-sim -c conda-forge -c aihabitat), or use the embedded "
            "simulator"
        ) from e
    return habitat_sim


def disjoint_splits(scenes_by_split: dict[str, list[str]]) -> dict[str, list[str]]:
    """A copy of split -> scene ids; ValueError when a scene is in two splits."""
    splits = {s: list(ids) for s, ids in scenes_by_split.items()}
    seen: dict[str, str] = {}
    for split, ids in splits.items():
        for scene in ids:
            if scene in seen and seen[scene] != split:
                raise ValueError(f"scene {scene!r} is in splits {seen[scene]!r} and {split!r}")
            seen[scene] = split
    return splits


def simulator_configuration(
    hs: Any,
    scene_id: str,
    scene_dataset_config: str | None,
    camera: SimCamera,
    agent_radius_height_m: tuple[float, float],
    *,
    allow_sliding: bool,
    gpu_device_id: int,
) -> Any:
    """A ``habitat_sim.Configuration`` for one scene: RGB, depth and semantic cameras sharing
    ``camera``, the three move actions of the vocabulary, the agent's cylinder, no physics."""
    sim_cfg = hs.SimulatorConfiguration()
    sim_cfg.scene_id = scene_id
    if scene_dataset_config is not None:
        sim_cfg.scene_dataset_config_file = scene_dataset_config
    sim_cfg.enable_physics = False  # navmesh stepping is all the discrete agent needs
    sim_cfg.allow_sliding = allow_sliding
    sim_cfg.gpu_device_id = gpu_device_id
    sensors = [
        camera_spec(hs, UUID_RGB, hs.SensorType.COLOR, camera),
        camera_spec(hs, UUID_DEPTH, hs.SensorType.DEPTH, camera),
        camera_spec(hs, UUID_SEMANTIC, hs.SensorType.SEMANTIC, camera),
    ]
    turn_deg = math.degrees(TURN_RAD)
    actions = {
        "move_forward": hs.agent.ActionSpec(
            "move_forward", hs.agent.ActuationSpec(amount=FORWARD_STEP_M)
        ),
        "turn_left": hs.agent.ActionSpec("turn_left", hs.agent.ActuationSpec(amount=turn_deg)),
        "turn_right": hs.agent.ActionSpec("turn_right", hs.agent.ActuationSpec(amount=turn_deg)),
    }
    radius_m, height_m = agent_radius_height_m
    agent_cfg = hs.agent.AgentConfiguration(
        height=height_m,
        radius=radius_m,
        sensor_specifications=sensors,
        action_space=actions,
    )
    return hs.Configuration(sim_cfg, [agent_cfg])


def fit_navmesh(
    hs: Any, sim: Any, agent_radius_height_m: tuple[float, float], scene_id: str
) -> None:
    """Rebuild sim's navmesh for the agent's cylinder unless the loaded one already fits it."""
    settings = hs.NavMeshSettings()
    settings.set_defaults()
    settings.agent_radius, settings.agent_height = agent_radius_height_m
    pf = sim.pathfinder
    loaded = getattr(pf, "nav_mesh_settings", None) if pf.is_loaded else None
    # A scene's shipped .navmesh is usually built for habitat's default 0.1 m radius.
    if loaded is None or loaded != settings:
        sim.recompute_navmesh(pf, settings)
    if not sim.pathfinder.is_loaded:
        raise RuntimeError(f"no navmesh could be loaded or built for {scene_id!r}")


def largest_island(pf: Any) -> int | None:
    """The index of the pathfinder's largest navmesh island, or None where it cannot say."""
    # num_islands / island_area exist from habitat-sim 0.2.3; older ones sample anywhere.
    if not (hasattr(pf, "num_islands") and hasattr(pf, "island_area")):
        return None
    areas = [float(pf.island_area(i)) for i in range(int(pf.num_islands))]
    return int(np.argmax(areas)) if areas else None


def camera_spec(hs: Any, uuid: str, sensor_type: Any, camera: SimCamera) -> Any:
    """A pinhole ``CameraSensorSpec`` at the camera's height, zero pitch."""
    spec = hs.CameraSensorSpec()
    spec.uuid = uuid
    spec.sensor_type = sensor_type
    spec.sensor_subtype = hs.SensorSubType.PINHOLE
    spec.resolution = [camera.height, camera.width]  # [rows, cols]
    spec.position = [0.0, camera.height_m, 0.0]  # above the agent's base, zero pitch
    spec.hfov = float(camera.hfov_deg)  # degrees; the setter wraps it in magnum.Deg
    return spec


def aabb_center_size(aabb: Any) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), size (3,)) of a semantic object's box, Habitat metres.

    habitat-sim >= 0.3.3 returns a magnum Range3D (center() and size() methods); older releases
    a BBox with center and sizes properties.
    """
    center = aabb.center() if callable(aabb.center) else aabb.center
    size = aabb.size() if callable(getattr(aabb, "size", None)) else aabb.sizes
    center = np.asarray(center, dtype=np.float64).reshape(3)
    return center, np.asarray(size, dtype=np.float64).reshape(3)


def target_objects(
    semantic_scene: Any, category_map: dict[str, str]
) -> tuple[list[ObjectInstance], dict[int, tuple[np.ndarray, np.ndarray]]]:
    """The scene's objects of a target category, and semantic id -> (box centre, box size).

    category_map: normalised object label -> target category; objects of other labels, with
    no category or with a negative semantic id are left out.
    """
    objects: list[ObjectInstance] = []
    boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for obj in getattr(semantic_scene, "objects", None) or []:
        if obj is None or obj.category is None:
            continue
        category = target_category(obj.category.name(), category_map)
        sid = int(obj.semantic_id)
        if category is None or sid < 0:
            continue
        center, size = aabb_center_size(obj.aabb)
        boxes[sid] = (center, size)
        x, y = habitat_to_world(center)
        objects.append(ObjectInstance(sid, category, (x, y)))
    return objects, boxes


def checked_depth_range(
    depth_range_m: tuple[float, float] | None,
) -> tuple[float, float] | None:
    """A depth sensor's (min, max) range as floats; ValueError unless 0 <= min < max."""
    if depth_range_m is None:
        return None
    near, far = (float(v) for v in depth_range_m)
    if not 0 <= near < far:
        raise ValueError(f"depth_range_m must be 0 <= min < max, got {depth_range_m}")
    return near, far


def observation(
    obs: Mapping[str, Any],
    category_of_id: np.ndarray,
    instance_of_id: np.ndarray,
    depth_range_m: tuple[float, float] | None = None,
) -> Observation:
    """Habitat's sensor dict -> Observation (RGB uint8, depth m, category / instance ids).

    depth_range_m: (min, max) of a depth sensor with a range (habitat-lab's ObjectNav: 0.5 to
    5 m): readings nearer than min read min, as habitat-lab clips them; readings beyond max
    read 0, no return (habitat-lab clips them to max, which the mapper would take for an
    obstacle at max). None: the readings as habitat-sim gives them.
    """
    rgb = np.ascontiguousarray(np.asarray(obs[UUID_RGB])[..., :3], dtype=np.uint8)
    depth = np.asarray(obs[UUID_DEPTH], dtype=np.float32)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if depth.ndim == 3:
        depth = depth[..., 0]
    if depth_range_m is not None:
        near, far = depth_range_m
        seen = (depth > 0) & (depth <= far)
        depth = np.where(seen, np.maximum(depth, near), 0.0).astype(np.float32)
    ids = np.asarray(obs[UUID_SEMANTIC])
    if ids.ndim == 3:
        ids = ids[..., 0]
    return Observation(
        rgb=rgb,
        depth=depth,
        semantic=lookup_ids(category_of_id, ids),
        instance=lookup_ids(instance_of_id, ids),
    )


def rotation_coeffs(rotation: Any) -> np.ndarray:
    """[x, y, z, w] of a rotation habitat returns (numpy-quaternion) or an array."""
    if isinstance(rotation, (np.ndarray, list, tuple)):
        return np.asarray(rotation, dtype=np.float64)
    from habitat_sim.utils.common import quat_to_coeffs

    return np.asarray(quat_to_coeffs(rotation), dtype=np.float64)
