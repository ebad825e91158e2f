"""Which simulator a command drives, and its episodes: ``--sim embedded|habitat``.

- ``embedded`` (the default): the procedural houses, their episodes generated per split (or
  read from a file ``sim_runner episodes`` wrote); ``--world`` picks their looks (classic, the
  default, or contents) and ``--look-noise`` blurs the classic world's room looks.
- ``habitat``: habitat-sim over a habitat-lab ObjectNav dataset. ``--episodes-file`` names the
  split file (``objectnav/hm3d/v1/val/val.json.gz``), ``--scenes-dir`` the folder its scene ids
  are relative to (habitat-lab's ``data/scene_datasets``), ``--scene-dataset`` the
  ``*.scene_dataset_config.json`` (default: the episodes' own), ``--scenes`` keeps some scenes.
  Episodes are judged as habitat-lab's ObjectNav judges them (distance to the goals' view
  points, 0.1 m, 500 steps). A missing scene dataset config, a scene without semantic
  annotations or a category table that matches none of a scene's objects stops the command
  before its first episode (sim_runner.habitat_checks). ``tours --classes dataset`` keeps the
  dataset's own classes (HM3D's six) for the scenes' objects, where the default maps them to
  the five; ``eval`` maps them onto its served model's classes (SimOptions.classes).

A command's options become a SimOptions in sim_runner.commands.common (add_sim_options,
add_scene_options, sim_options); nothing here reads a command line.
"""

from __future__ import annotations

import functools
import importlib.util
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sim_runner.embedded import DEFAULT_WORLD, EmbeddedEnv
from sim_runner.episodes import Episode, generate_episodes, load_episodes
from sim_runner.habitat_categories import read_category_table
from sim_runner.nav_env import NavEnv, SimCamera, SuccessCriterion
from sim_runner.objectnav import ObjectNavSplit, is_objectnav_file, read_objectnav

SIMULATORS = ("embedded", "habitat")
#: habitat-lab's ObjectNav step budget (objectnav_hm3d.yaml, max_episode_steps).
OBJECTNAV_MAX_STEPS = 500
HABITAT_INSTALL = (
    "habitat-sim is not installed in this Python: install it with conda (conda install "
    "habitat-sim -c conda-forge -c aihabitat), or use --sim embedded"
)

EnvFactory = Callable[[], NavEnv]


class SimulatorUnavailable(RuntimeError):
    """The chosen simulator, or the data it needs, is not there; the message says what."""


@dataclass(frozen=True)
class SimOptions:
    """The simulator a command drives and where its episodes come from.

    sim: "embedded" or "habitat"; resolution, hfov, sensor_height: the camera (square images
    of side resolution, unless image_width / image_height say otherwise: habitat only);
    min_depth, max_depth: habitat, the depth sensor's range (None: as habitat-sim gives it);
    success_distance: habitat, metres to the goals' view points (None: 0.1); look_noise:
    embedded, the chance that a room looks like a random room type; scene_dataset,
    scenes_dir, scenes, category_table: habitat (see the module's docstring); episodes_file:
    an episode file (embedded: one ``sim_runner episodes`` wrote; habitat: a habitat-lab
    ObjectNav split, required); episodes: how many (None: a command's default, or all of the
    file); split: which houses (embedded), or the name a habitat dataset's scenes go under;
    world_control: embedded, one of sim_runner.embedded.world_controls.WORLD_CONTROLS or None;
    world: embedded, the houses' looks, one of sim_runner.embedded.WORLDS; own_categories:
    habitat, the dataset's own classes rather than the five CATEGORIES; classes: habitat, a
    served model's classes the dataset's categories are mapped onto (None: the five).
    """

    sim: str = "embedded"
    resolution: int = 128
    hfov: float = 90.0
    look_noise: float = 0.0
    scene_dataset: Path | None = None
    scenes_dir: Path | None = None
    scenes: tuple[str, ...] | None = None
    category_table: Path | None = None
    episodes_file: Path | None = None
    episodes: int | None = None
    split: str | None = None
    world_control: str | None = None
    world: str = DEFAULT_WORLD
    own_categories: bool = False
    image_width: int | None = None
    image_height: int | None = None
    sensor_height: float = 0.88
    min_depth: float | None = None
    max_depth: float | None = None
    success_distance: float | None = None
    classes: tuple[str, ...] | None = None

    @property
    def camera(self) -> SimCamera:
        return SimCamera(
            width=self.image_width or self.resolution,
            height=self.image_height or self.resolution,
            hfov_deg=self.hfov,
            height_m=self.sensor_height,
        )

    def habitat_extras(self) -> dict[str, Any]:
        """HabitatEnv's keyword arguments for the depth range and the success distance."""
        extra: dict[str, Any] = {}
        if self.min_depth is not None or self.max_depth is not None:
            extra["depth_range_m"] = (self.min_depth or 0.0, self.max_depth or math.inf)
        if self.success_distance is not None:
            if not self.success_distance > 0:
                raise SimulatorUnavailable("--success-distance must be > 0 m")
            extra["success"] = SuccessCriterion(
                self.success_distance, OBJECTNAV_MAX_STEPS, "view_points"
            )
        return extra

    def habitat_only(self) -> list[str]:
        """The Habitat options set here, as --help names them (the embedded simulator's
        camera is square and its depth has no range)."""
        camera = self.camera
        named = {
            "--image-width/--image-height": camera.width != camera.height,
            "--min-depth": self.min_depth is not None,
            "--max-depth": self.max_depth is not None,
            "--success-distance": self.success_distance is not None,
        }
        return [name for name, given in named.items() if given]


def habitat_episodes_file(options: SimOptions) -> Path:
    """The --episodes-file of a Habitat command, checked to be an ObjectNav split file (before
    anything slower, such as a server, starts); SimulatorUnavailable saying what is wrong."""
    path = options.episodes_file
    if path is None:
        raise SimulatorUnavailable(
            "--sim habitat needs --episodes-file: a habitat-lab ObjectNav split file "
            "(e.g. data/datasets/objectnav/hm3d/v1/val/val.json.gz)"
        )
    if not Path(path).is_file():
        raise SimulatorUnavailable(f"--episodes-file {path}: no such file")
    if not is_objectnav_file(path):
        raise SimulatorUnavailable(
            f"--episodes-file {path} is not a habitat-lab ObjectNav dataset file"
        )
    return Path(path)


def check_habitat(options: SimOptions) -> None:
    """SimulatorUnavailable unless habitat-sim is installed, --episodes-file is a split file and
    a --scene-dataset given is there: what a Habitat command checks before it starts a server."""
    if importlib.util.find_spec("habitat_sim") is None:
        raise SimulatorUnavailable(HABITAT_INSTALL)
    habitat_episodes_file(options)
    if options.scene_dataset is not None:
        from sim_runner.habitat_checks import SceneDataError, resolve_scene_dataset

        try:
            resolve_scene_dataset(str(options.scene_dataset), options.scenes_dir, explicit=True)
        except SceneDataError as exc:
            raise SimulatorUnavailable(str(exc)) from None


def read_habitat_split(options: SimOptions) -> ObjectNavSplit:
    """The --episodes-file ObjectNav split, filtered by --scenes and cut to --episodes, its
    categories mapped onto options.classes (or the dataset's own, or the five)."""
    path = habitat_episodes_file(options)
    try:
        split = read_objectnav(
            path,
            scenes_dir=options.scenes_dir,
            scenes=options.scenes,
            limit=options.episodes,
            own_categories=options.own_categories,
            classes=options.classes,
        )
    except ValueError as exc:  # an episode habitat-lab could not read either
        raise SimulatorUnavailable(str(exc)) from None
    if not split.episodes:
        names = ", ".join(split.categories)
        raise SimulatorUnavailable(f"{path} has no episode of {names} here")
    return split


def env_factory(options: SimOptions, split: ObjectNavSplit | None = None) -> EnvFactory:
    """A picklable factory of the --sim environment (workers build their own). Habitat: the
    scene dataset config resolved (sim_runner.habitat_checks) and every scene loaded once to
    check it, so bad data fails here, before the first episode."""
    camera = options.camera
    world = options.world_control
    if options.sim == "embedded":
        habitat_only = options.habitat_only()
        if habitat_only:
            raise SimulatorUnavailable(f"{', '.join(habitat_only)}: --sim habitat only")
        extra = {"world_control": world} if world else {}
        if options.world != DEFAULT_WORLD:
            if options.look_noise > 0:
                raise SimulatorUnavailable("--look-noise applies to --world classic only")
            extra["world"] = options.world
        return functools.partial(EmbeddedEnv, camera=camera, look_noise=options.look_noise, **extra)
    if world:
        raise SimulatorUnavailable(f"--world-control {world} draws embedded houses: --sim embedded")
    if importlib.util.find_spec("habitat_sim") is None:
        raise SimulatorUnavailable(HABITAT_INSTALL)
    if split is None:
        split = read_habitat_split(options)
    missing = [s for s in split.scenes if not Path(s).exists()]
    if missing and not (options.scene_dataset or split.scene_dataset_config):
        raise SimulatorUnavailable(
            f"scene {missing[0]} is not there ({len(missing)} of {len(split.scenes)} missing): "
            "pass --scenes-dir (the folder of the dataset's scenes) or --scene-dataset"
        )
    from sim_runner.habitat_checks import SceneDataError, check_scenes, resolve_scene_dataset
    from sim_runner.habitat_env import HabitatEnv

    table = options.category_table
    if table is not None and not Path(table).is_file():
        raise SimulatorUnavailable(f"--category-table {table}: no such file")
    split_name = options.split or "test"
    try:
        given = str(options.scene_dataset) if options.scene_dataset else None
        config = resolve_scene_dataset(
            given or split.scene_dataset_config, options.scenes_dir, explicit=given is not None
        )
        factory = functools.partial(
            HabitatEnv,
            {split_name: split.scenes},
            scene_dataset_config=config,
            camera=camera,
            category_map=read_category_table(table, split.categories)
            if table is not None
            else None,
            view_points=split.view_points,
            categories=split.categories,
            **options.habitat_extras(),
        )
        # Before the first episode: every scene has annotations and objects of our classes.
        check_scenes(factory, split.scenes, str(table) if table is not None else None)
    except SceneDataError as exc:
        raise SimulatorUnavailable(str(exc)) from None
    return factory


def episodes_for(
    options: SimOptions, seed: int, default_count: int
) -> tuple[EnvFactory, list[Episode], dict[str, Any]]:
    """The factory, the episodes and their metadata for a command's options.

    Embedded: the episodes file (ours), else episodes generated for the split with seed.
    Habitat: the episodes file's ObjectNav split (its first `episodes` in file order).
    """
    if options.sim == "habitat":
        split = read_habitat_split(options)
        meta = {
            "split": options.split,
            "simulator": "habitat",
            "dataset": str(options.episodes_file),
            "scenes_dir": str(options.scenes_dir) if options.scenes_dir else None,
            "skipped_categories": split.skipped,
            "unknown_episodes": [asdict(u) for u in split.unknown],
        }
        return env_factory(options, split), split.episodes, meta
    factory = env_factory(options)
    if options.episodes_file:
        episodes, meta = load_episodes(options.episodes_file)
        return factory, (episodes[: options.episodes] if options.episodes else episodes), meta
    count = options.episodes or default_count
    meta = {"split": options.split, "seed": seed, "simulator": "embedded"}
    return factory, generate_episodes(factory(), options.split, count, seed), meta
