"""The test double's configuration and scene records, with fixed attributes.

Every class here (and in agent.py, nav.py) has ``__slots__``: setting or reading a name the
real class lacks raises AttributeError. The real ones differ in how strict they are
(habitat-sim 0.3.3): ``SimulatorConfiguration`` (pybind11, no dynamic attributes),
``AgentConfiguration``, ``AgentState`` and ``Configuration`` (attrs, slots=True) raise as here;
``CameraSensorSpec`` (pybind11 ``py::dynamic_attr()``) and ``ActionSpec``/``ActuationSpec``
(attrs without slots) accept a misspelt name silently, so there the double is stricter on
purpose: a typo that habitat-sim would ignore fails a test here.

``USED`` collects "Class.name" for each public attribute the harness (a module of sim_runner)
reads or writes on these objects, for the contract test of the names the adapter uses.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np

USED: set[str] = set()


def _record_use(obj: object, name: str) -> None:
    if name.startswith("_"):
        return
    caller = sys._getframe(2).f_globals.get("__name__", "")
    if caller.split(".")[0] == "sim_runner":
        USED.add(f"{type(obj).__name__}.{name}")


class Record:
    """Fixed attributes (``__slots__``); uses by the harness are recorded in USED."""

    __slots__ = ()

    def __getattribute__(self, name: str) -> Any:
        value = object.__getattribute__(self, name)  # a name it lacks raises here, unrecorded
        _record_use(self, name)
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        _record_use(self, name)
        object.__setattr__(self, name, value)

    def _fields(self) -> list[str]:
        return [s for c in type(self).__mro__ for s in getattr(c, "__slots__", ())]

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._fields())
        return f"{type(self).__name__}({inner})"


def _defaults(obj: Record, values: dict[str, Any | Callable[[], Any]]) -> None:
    for name, value in values.items():
        object.__setattr__(obj, name, value() if callable(value) else value)


class SensorType:
    NONE, CUSTOM, COLOR, DEPTH, SEMANTIC, AUDIO = (
        "NONE",
        "CUSTOM",
        "COLOR",
        "DEPTH",
        "SEMANTIC",
        "AUDIO",
    )


class SensorSubType:
    NONE, CUSTOM, PINHOLE, ORTHOGRAPHIC, FISHEYE, EQUIRECTANGULAR = (
        "NONE",
        "CUSTOM",
        "PINHOLE",
        "ORTHOGRAPHIC",
        "FISHEYE",
        "EQUIRECTANGULAR",
    )


class CameraSensorSpec(Record):
    """SensorSpec + VisualSensorSpec + CameraSensorSpec's fields (SensorBindings.cpp). The real
    ``hfov`` setter wraps a float in magnum.Deg and its getter returns one; here a float."""

    __slots__ = (
        "channels",
        "clear_color",
        "far",
        "gpu2gpu_transfer",
        "hfov",
        "near",
        "noise_model",
        "orientation",
        "ortho_scale",
        "position",
        "resolution",
        "semantic_target",
        "sensor_subtype",
        "sensor_type",
        "uuid",
    )

    def __init__(self) -> None:
        _defaults(
            self,
            {
                "uuid": "",
                "sensor_type": SensorType.COLOR,
                "sensor_subtype": SensorSubType.PINHOLE,
                "position": lambda: [0.0, 1.5, 0.0],
                "orientation": lambda: [0.0, 0.0, 0.0],
                "noise_model": "None",
                "near": 0.01,
                "far": 1000.0,
                "resolution": lambda: [128, 128],
                "gpu2gpu_transfer": False,
                "channels": 4,
                "semantic_target": "SEMANTIC_ID",
                "clear_color": lambda: [0.0, 0.0, 0.0, 1.0],
                "hfov": 90.0,
                "ortho_scale": 0.1,
            },
        )


class SimulatorConfiguration(Record):
    """Fields and defaults of esp::sim::SimulatorConfiguration (SimulatorConfiguration.h)."""

    __slots__ = (
        "allow_sliding",
        "create_renderer",
        "default_agent_id",
        "enable_gfx_replay_save",
        "enable_hbao",
        "enable_physics",
        "force_separate_semantic_scene_graph",
        "frustum_culling",
        "gpu_device_id",
        "leave_context_with_background_renderer",
        "load_semantic_mesh",
        "navmesh_settings",
        "override_scene_light_defaults",
        "physics_config_file",
        "random_seed",
        "requires_textures",
        "scene_dataset_config_file",
        "scene_id",
        "scene_light_setup",
        "use_semantic_textures",
    )

    def __init__(self) -> None:
        _defaults(
            self,
            {
                "scene_dataset_config_file": "default",
                "scene_id": "",
                "random_seed": 0,
                "default_agent_id": 0,
                "gpu_device_id": 0,
                "allow_sliding": True,
                "create_renderer": True,
                "leave_context_with_background_renderer": False,
                "frustum_culling": True,
                "enable_physics": False,
                "use_semantic_textures": True,
                "enable_gfx_replay_save": False,
                "physics_config_file": "data/default.physics_config.json",
                "override_scene_light_defaults": False,
                "scene_light_setup": "no_lights",
                "load_semantic_mesh": True,
                "force_separate_semantic_scene_graph": False,
                "requires_textures": True,
                "navmesh_settings": None,
                "enable_hbao": False,
            },
        )


class Configuration(Record):
    """habitat_sim.Configuration (attrs, slots=True): sim_cfg and the agents' configurations."""

    __slots__ = ("agents", "enable_batch_renderer", "metadata_mediator", "sim_cfg")

    def __init__(
        self,
        sim_cfg: SimulatorConfiguration,
        agents: list[Any],
        metadata_mediator: Any = None,
        enable_batch_renderer: bool = False,
    ) -> None:
        self.sim_cfg, self.agents = sim_cfg, agents
        self.metadata_mediator, self.enable_batch_renderer = (
            metadata_mediator,
            enable_batch_renderer,
        )


# ---- the semantic scene ------------------------------------------------------------------------


class SemanticCategory(Record):
    __slots__ = ("_index", "_name")

    def __init__(self, name: str, index: int = -1) -> None:
        self._name, self._index = name, index

    def name(self, mapping: str = "") -> str:
        return self._name

    def index(self, mapping: str = "") -> int:
        return self._index


class Range3D(Record):
    """habitat-sim >= 0.3.3's box (magnum.Range3D): center() and size() are methods."""

    __slots__ = ("_c", "_s")

    def __init__(self, center: np.ndarray, size: np.ndarray) -> None:
        self._c, self._s = center, size

    def center(self) -> np.ndarray:
        return self._c

    def size(self) -> np.ndarray:
        return self._s


class BBox(Record):
    """habitat-sim < 0.3.3's box: center and sizes are properties."""

    __slots__ = ("center", "sizes")

    def __init__(self, center: np.ndarray, size: np.ndarray) -> None:
        self.center, self.sizes = center, size


class SemanticObject(Record):
    __slots__ = ("aabb", "category", "id", "region", "semantic_id")

    def __init__(self, semantic_id: int, category: SemanticCategory, aabb: Any) -> None:
        self.semantic_id, self.category, self.aabb = semantic_id, category, aabb
        self.id, self.region = f"{category.name()}_{semantic_id}", None


class SemanticScene(Record):
    """A scene's annotations; a scene without them has none of anything (as habitat-sim's
    empty SemanticScene)."""

    __slots__ = ("categories", "levels", "objects", "regions")

    def __init__(self, objects: list[SemanticObject]) -> None:
        self.objects = objects
        self.categories = list({o.category.name(): o.category for o in objects}.values())
        self.levels, self.regions = [], []
