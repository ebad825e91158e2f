"""Which simulator a command drives, and its episodes: ``--sim embedded|habitat``.

- ``embedded`` (the default): the procedural houses, their episodes generated per split (or
  read from a file ``sim_runner episodes`` wrote).
- ``habitat``: habitat-sim over a habitat-lab ObjectNav dataset. ``--episodes-file`` names the
  split file (``objectnav/hm3d/v1/val/val.json.gz``), ``--scenes-dir`` the folder its scene ids
  are relative to (habitat-lab's ``data/scene_datasets``), ``--scene-dataset`` the
  ``*.scene_dataset_config.json`` (default: the episodes' own), ``--scenes`` keeps some scenes.
  Episodes are judged as habitat-lab's ObjectNav judges them (distance to the goals' view
  points, 0.1 m, 500 steps).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import Episode, generate_episodes, load_episodes
from sim_runner.habitat_categories import read_category_table
from sim_runner.nav_env import NavEnv, SimCamera
from sim_runner.objectnav import ObjectNavSplit, is_objectnav_file, read_objectnav

SIMULATORS = ("embedded", "habitat")
HABITAT_INSTALL = (
    "habitat-sim is not installed in this Python: install it with conda (conda install "
    "habitat-sim -c conda-forge -c aihabitat), or use --sim embedded"
)

EnvFactory = Callable[[], NavEnv]


class SimulatorUnavailable(RuntimeError):
    """The chosen simulator, or the data it needs, is not there; the message says what."""


def add_sim_options(parser: argparse.ArgumentParser) -> None:
    """--sim, --scene-dataset, --scenes-dir, --scenes, --category-table, the camera, --seed."""
    add_scene_options(parser)
    parser.add_argument("--resolution", type=int, default=128, help="camera image side (px)")
    parser.add_argument("--hfov", type=float, default=90.0, help="camera HFOV (degrees)")
    parser.add_argument("--seed", type=int, default=0, help="which episodes are drawn")


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """--sim, --scene-dataset, --scenes-dir, --scenes and --category-table."""
    parser.add_argument("--sim", choices=SIMULATORS, default="embedded", help="the simulator")
    parser.add_argument(
        "--scene-dataset", type=Path, help="habitat: the *.scene_dataset_config.json"
    )
    parser.add_argument(
        "--scenes-dir", type=Path, help="habitat: the folder the dataset's scene ids are under"
    )
    parser.add_argument(
        "--scenes", action="append", help="habitat: keep only these scenes (repeatable)"
    )
    parser.add_argument(
        "--look-noise",
        type=look_noise_arg,
        default=0.0,
        help="embedded: the probability that a room looks like a random room type (0: every "
        "room has its type's look; 1: looks say nothing, only furniture and layout do)",
    )
    parser.add_argument(
        "--category-table",
        type=Path,
        help="habitat: the scene dataset's category table (habitat-sim's "
        "hm3dsem_category_mappings.tsv or matterport_category_mappings.tsv), to know its raw "
        "object labels (default: exact names only)",
    )


def look_noise_arg(text: str) -> float:
    """argparse type of --look-noise: a probability."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a probability in [0, 1], got {text!r}")
    return value


def camera_of(args: argparse.Namespace) -> SimCamera:
    return SimCamera(width=args.resolution, height=args.resolution, hfov_deg=args.hfov)


def read_habitat_split(args: argparse.Namespace) -> ObjectNavSplit:
    """The --episodes-file ObjectNav split, filtered by --scenes and cut to --episodes."""
    path = getattr(args, "episodes_file", None)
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
    split = read_objectnav(
        path,
        scenes_dir=args.scenes_dir,
        scenes=args.scenes,
        limit=getattr(args, "episodes", None),
    )
    if not split.episodes:
        raise SimulatorUnavailable(f"{path} has no episode of bed, chair, couch or toilet here")
    return split


def env_factory(args: argparse.Namespace, split: ObjectNavSplit | None = None) -> EnvFactory:
    """A picklable factory of the --sim environment (workers build their own)."""
    camera = camera_of(args)
    world = getattr(args, "world_control", None)
    if args.sim == "embedded":
        noise = getattr(args, "look_noise", 0.0)
        extra = {"world_control": world} if world else {}
        return functools.partial(EmbeddedEnv, camera=camera, look_noise=noise, **extra)
    if world:
        raise SimulatorUnavailable(f"--world-control {world} draws embedded houses: --sim embedded")
    if importlib.util.find_spec("habitat_sim") is None:
        raise SimulatorUnavailable(HABITAT_INSTALL)
    if split is None:
        split = read_habitat_split(args)
    missing = [s for s in split.scenes if not Path(s).exists()]
    if missing and not (args.scene_dataset or split.scene_dataset_config):
        raise SimulatorUnavailable(
            f"scene {missing[0]} is not there ({len(missing)} of {len(split.scenes)} missing): "
            "pass --scenes-dir (the folder of the dataset's scenes) or --scene-dataset"
        )
    from sim_runner.habitat_env import HabitatEnv

    config = str(args.scene_dataset) if args.scene_dataset else split.scene_dataset_config
    table = getattr(args, "category_table", None)
    if table is not None and not Path(table).is_file():
        raise SimulatorUnavailable(f"--category-table {table}: no such file")
    split_name = getattr(args, "split", None) or "test"
    return functools.partial(
        HabitatEnv,
        {split_name: split.scenes},
        scene_dataset_config=config,
        camera=camera,
        category_map=read_category_table(table) if table is not None else None,
        view_points=split.view_points,
    )


def episodes_for(
    args: argparse.Namespace, default_count: int
) -> tuple[EnvFactory, list[Episode], dict[str, Any]]:
    """The factory, the episodes and their metadata for a command's options.

    Embedded: --episodes-file (ours), else --episodes generated for --split with --seed.
    Habitat: the --episodes-file ObjectNav split (first --episodes in file order).
    """
    if args.sim == "habitat":
        split = read_habitat_split(args)
        meta = {
            "split": getattr(args, "split", None),
            "simulator": "habitat",
            "dataset": str(args.episodes_file),
            "scenes_dir": str(args.scenes_dir) if args.scenes_dir else None,
            "skipped_categories": split.skipped,
        }
        return env_factory(args, split), split.episodes, meta
    factory = env_factory(args)
    if getattr(args, "episodes_file", None):
        episodes, meta = load_episodes(args.episodes_file)
        return factory, (episodes[: args.episodes] if args.episodes else episodes), meta
    count = args.episodes or default_count
    meta = {"split": args.split, "seed": args.seed, "simulator": "embedded"}
    return factory, generate_episodes(factory(), args.split, count, args.seed), meta
