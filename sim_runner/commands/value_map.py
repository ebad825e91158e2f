"""``python -m sim_runner value-map``: colour a house's map by the value the model predicts
there, beside the truth (sim_runner.learning.analysis.value_map); per category a PNG, a JSON
and a CSV.

    python -m sim_runner value-map --scene embedded/test/0000 --category bed --spacing 0.5
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from client.vocabulary import CATEGORIES, DIRECTIONS
from sim_runner.commands.common import add_camera_options, add_walk_options, walk_sim_options
from sim_runner.embedded import EmbeddedEnv
from sim_runner.nav_env import SPLIT_HELP, split_arg
from sim_runner.simulators import env_factory, read_habitat_split

if TYPE_CHECKING:
    from sim_runner.learning.tours.worlds import TourWorld

NAME = "value-map"
HELP = "colour a house's map by the model's value"
DESCRIPTION = (
    "Colour a house's map by the value the model predicts there, beside the truth: per "
    "category a PNG, a JSON and a CSV."
)
EXAMPLES = (
    "python -m sim_runner value-map --scene embedded/test/0000 --category bed --spacing 0.5",
)
REQUIRES = ("torch",)
#: The map's house without --scene or --split: the first test house.
DEFAULT_SCENE = "embedded/test/0000"
#: --reduce: how a point's directions become one value (sim_runner.learning.analysis.value_map).
REDUCTIONS = ("max", "mean")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``value-map`` command's options."""
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scene", help=f"scene id (default {DEFAULT_SCENE}, the first test house)")
    where.add_argument("--split", type=split_arg, help="with --house-index: " + SPLIT_HELP)
    p.add_argument("--house-index", type=int, help="the split's house index (default 0)")
    p.add_argument(
        "--checkpoint",
        type=Path,
        help="Q-network checkpoint (default: the shipped default model)",
    )
    p.add_argument("--untrained", action="store_true", help="the untrained network instead")
    p.add_argument(
        "--untrained-input-size", type=int, default=128, help="its input side (px, default 128)"
    )
    p.add_argument(
        "--category",
        action="append",
        help="repeatable; default every class of the model the scenes have (the shipped "
        f"model's: {', '.join(CATEGORIES)})",
    )
    p.add_argument("--spacing", type=float, default=0.5, help="grid spacing (m, default 0.5)")
    p.add_argument(
        "--directions", type=int, default=DIRECTIONS, help="headings per point (default 12)"
    )
    p.add_argument("--reduce", choices=REDUCTIONS, default="max", help="over directions")
    add_camera_options(p)
    p.add_argument("--batch-size", type=int, default=48, help="views per forward pass")
    add_walk_options(
        p,
        "--scene picks one of its scenes (default its first; the map covers the scene's main "
        "floor)",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/value-map-<time>)")


def _world(args: argparse.Namespace) -> TourWorld:
    """The --sim simulator the map is drawn in."""
    sim = walk_sim_options(args)
    if sim.sim == "embedded":
        return EmbeddedEnv(camera=sim.camera, look_noise=sim.look_noise, world=sim.world)
    from sim_runner.learning.tours.worlds import habitat_world

    return habitat_world(env_factory(sim, read_habitat_split(sim)))


def _scene_id(args: argparse.Namespace, env: TourWorld) -> str:
    """--scene; else the --house-index'th scene of --split (habitat: of the dataset)."""
    if args.scene is not None:
        return args.scene
    if args.split is None and args.sim == "embedded":
        if args.house_index is not None:
            raise ValueError("--house-index needs --split")
        return DEFAULT_SCENE
    split = args.split or "test"  # habitat: the dataset's scenes, under that name
    scenes = env.scenes(split)
    index = args.house_index or 0
    if not 0 <= index < len(scenes):
        raise ValueError(f"--house-index {index} out of range: {split} has {len(scenes)}")
    return scenes[index]


def run(args: argparse.Namespace) -> int:
    """Draw the value maps: per category a PNG, a JSON and a CSV; prints Spearman."""
    from service.inference.loading import load_runtime
    from sim_runner.learning.analysis.value_map import render_value_map, value_maps, write_value_map
    from sim_runner.learning.tours.worlds import world_classes

    env = _world(args)
    try:
        scene_id = _scene_id(args, env)
        # The server's own resolution of its default model, so the map shows what a served
        # robot would get.
        loaded = load_runtime(
            args.checkpoint,
            untrained=args.untrained,
            untrained_input_size=args.untrained_input_size,
        )
        runtime, label = loaded.runtime, loaded.label
        scene_classes = world_classes(env)
        categories = args.category or [c for c in runtime.metadata.classes if c in scene_classes]
    except ValueError as exc:  # CheckpointError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    m = runtime.metadata
    name = "no checkpoint" if label == "untrained" else label
    model_label = f"model: {name}, input {m.input_size[0]}x{m.input_size[1]}"
    if not m.trained:
        model_label += ", untrained: values are meaningless"
        print(f"warning: {model_label}", file=sys.stderr)
    out = args.out or Path("runs") / time.strftime("value-map-%Y%m%d-%H%M%S")

    t0 = time.perf_counter()
    try:
        maps = value_maps(
            env,
            runtime,
            categories,
            scene_id=scene_id,
            spacing_m=args.spacing,
            directions=args.directions,
            reduce=args.reduce,
            batch_size=args.batch_size,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    config = {
        "scene_id": scene_id,
        "spacing_requested_m": args.spacing,
        "directions": args.directions,
        "reduce": args.reduce,
        "camera": asdict(env.camera),
        "checkpoint": label,
        "trained": m.trained,
        "input_size": list(m.input_size),
        "wall_s": round(wall, 2),
    }
    top_down = env.top_down_map()
    objects = env.house.target_objects() if isinstance(env, EmbeddedEnv) else env.objects()
    print(f"{'category':<13} {'spearman':>9} {'points':>7}")
    for category, vm in maps.items():
        write_value_map(vm, out, config)
        render_value_map(vm, top_down, objects, out / f"{category}.png", model_label)
        rho = "n/a" if math.isnan(vm.spearman) else f"{vm.spearman:+.3f}"
        print(f"{category:<13} {rho:>9} {len(vm.values):>7}")
    print(f"\n{len(categories)} value maps of {scene_id} in {wall:.0f} s; folder: {out}")
    return 0
