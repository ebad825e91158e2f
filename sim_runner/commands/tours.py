"""``python -m sim_runner tours``: generate a tours dataset and print a summary of it.

run() runs write_tours (sim_runner.learning.tours.walker) with the options as a TourConfig and
prints the summary of the dataset load_tours (sim_runner.learning.tours.data) reads back.

    python -m sim_runner tours --out data/tours
    python -m sim_runner tours --split train --random-action-prob 0.5 --out data/active
    python -m sim_runner tours --sim habitat --episodes-file .../train/train.json.gz \
        --scenes-dir data/scene_datasets --out data/tours-hm3d
    python -m sim_runner tours --sim habitat --classes dataset ...   # HM3D's six classes
    python -m sim_runner tours --world spare --world-control paint-swap --out data/tours-twins
    python -m sim_runner tours --world spare --world-control paint-swap --paint-draw 1 --out ...
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from client.vocabulary import MOVE_ACTIONS
from sim_runner.commands.common import (
    add_camera_options,
    add_walk_options,
    option_group,
    walk_sim_options,
)
from sim_runner.embedded.world_controls import check_paint_draw
from sim_runner.options import options_from
from sim_runner.simulators import env_factory, read_habitat_split

if TYPE_CHECKING:
    from sim_runner.learning.tours.data import Tours

NAME = "tours"
HELP = "render walkthrough tours to learn from"
DESCRIPTION = (
    "Render synthetic walkthrough videos (shortest paths with random actions) to learn from, or "
    "frames with their true actions for the inverse model."
)
EXAMPLES = (
    "python -m sim_runner tours --out data/tours",
    "python -m sim_runner tours --split train --random-action-prob 0.5 --out data/active",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``tours`` command's options."""
    p.add_argument("--out", type=Path, required=True, help="dataset folder")
    p.add_argument(
        "--split",
        choices=["video", "train"],
        default="video",
        help="video: the houses the videos are made in; train: the training houses (for "
        "frames with true actions)",
    )
    p.add_argument("--houses", type=int, help="first N houses of the split (default all)")
    p.add_argument("--tours-per-house", type=int, default=4, help="tours in each house")
    p.add_argument("--min-dist", type=float, default=3.0, help="min geodesic start-goal (m)")
    p.add_argument("--max-dist", type=float, default=10.0, help="max geodesic start-goal (m)")
    p.add_argument("--max-steps", type=int, default=80, help="steps per tour at most")
    p.add_argument(
        "--random-action-prob",
        type=float,
        default=0.2,
        help="chance of a random action instead of the planner's at each step",
    )
    add_camera_options(p)
    p.add_argument("--seed", type=int, default=0, help="random seed of the tours")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    add_walk_options(
        p, "the tours walk its scenes (the main floor of each), --houses the first N of them"
    )
    embedded = option_group(p, "embedded")
    embedded.add_argument(
        "--world-control",
        choices=["paint-swap"],  # recolour-target is per episode; a tour has none
        help="draw the houses differently with the same geometry: the same tours, step for "
        "step, in other looks (paint-swap: other walls and floors; train --twins learns from "
        "both so the value cannot lean on a house's paint)",
    )
    embedded.add_argument(
        "--paint-draw",
        type=_paint_draw,
        default=0,
        metavar="K",
        help="with --world-control paint-swap: which repaint of each house (0, the default: the "
        "one eval --world-control paint-swap draws; every other number another paint, for a "
        "further set of twins)",
    )


def _paint_draw(text: str) -> int:
    """--paint-draw's value: a whole number >= 0."""
    try:
        return check_paint_draw(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    """Generate the tours of args and print a summary paragraph."""
    from sim_runner.learning.tours.data import load_tours
    from sim_runner.learning.tours.walker import TourConfig, write_tours
    from sim_runner.learning.tours.worlds import habitat_world

    sim = walk_sim_options(args)  # --classes dataset: the classes the tours and model have
    world, info = None, None
    if args.world_control is not None and sim.sim != "embedded":
        raise SystemExit("error: --world-control draws the embedded houses: --sim embedded")
    if args.paint_draw and args.world_control != "paint-swap":
        raise SystemExit("error: --paint-draw chooses a repaint: give --world-control paint-swap")
    if sim.sim == "habitat":
        world = functools.partial(habitat_world, env_factory(sim, read_habitat_split(sim)))
        info = {
            "simulator": "habitat",
            "dataset": str(args.episodes_file),
            "scenes_dir": str(args.scenes_dir) if args.scenes_dir else None,
        }
    config = options_from(
        TourConfig, args, min_dist_m=args.min_dist, max_dist_m=args.max_dist, camera=sim.camera
    )
    t0 = time.perf_counter()
    write_tours(args.out, config, workers=args.workers, world=world, world_info=info)
    wall = time.perf_counter() - t0
    print(summary(load_tours(args.out), wall))
    return 0


def summary(tours: Tours, wall_s: float) -> str:
    """One paragraph on a dataset: sizes, tour lengths, the action mix, the rate."""
    m = tours.manifest
    acted = tours.action >= 0
    hist = np.bincount(tours.action[acted].astype(np.intp), minlength=len(MOVE_ACTIONS))
    share = float(tours.random_action[acted].mean()) if acted.any() else 0.0
    frames = len(tours) * m["views"]
    per_tour = max(m["tours"], 1)
    actions = ", ".join(f"{a} {n}" for a, n in zip(MOVE_ACTIONS, hist.tolist()))
    size_mb = sum((tours.root / s["file"]).stat().st_size for s in m["shards"]) / 1e6
    return (
        f"{m['split']} tours in {tours.root}: {len(m['scenes'])} houses, {m['tours']} tours, "
        f"{len(tours)} steps, {frames} frames ({m['views']} views of "
        f"{m['camera']['width']}x{m['camera']['height']}, {size_mb:.0f} MB); mean tour "
        f"{len(tours) / per_tour:.1f} steps, {m['reached'] / per_tour:.0%} reached their goal; "
        f"random actions {share:.1%} of {int(acted.sum())}; actions "
        f"{actions}; {wall_s:.1f} s wall, {frames / max(wall_s, 1e-9):.0f} frames/s."
    )
