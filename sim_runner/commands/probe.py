"""``python -m sim_runner probe``: does a model point the right way? The direction ranking of
a checkpoint against the ground truth (sim_runner.learning.analysis.probe), printed and saved.

    python -m sim_runner probe --checkpoint data/train-vlv/vlv-qnet.pt --json probe.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim_runner.commands.common import add_camera_options, add_look_noise_option
from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS
from sim_runner.nav_env import SPLIT_HELP, SimCamera, split_arg

NAME = "probe"
HELP = "rank 12 directions with a model vs the ground truth"
DESCRIPTION = (
    "Does a model point the right way? The ranking of 12 directions by a checkpoint's values "
    "against the ground truth, printed and saved."
)
EXAMPLES = ("python -m sim_runner probe --checkpoint data/train-vlv/vlv-qnet.pt --json probe.json",)
REQUIRES = ("torch",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``probe`` command's options."""
    p.add_argument("--checkpoint", type=Path, help="default: what the server loads")
    p.add_argument("--untrained", action="store_true", help="the untrained network instead")
    p.add_argument("--split", type=split_arg, default="val", help=f"which houses: {SPLIT_HELP}")
    p.add_argument("--houses", type=int, default=10, help="houses to probe")
    p.add_argument("--points-per-house", type=int, default=6, help="places probed per house")
    add_camera_options(p, hfov=False)
    add_look_noise_option(p)
    p.add_argument(
        "--world", choices=WORLDS, default=DEFAULT_WORLD, help="the houses' looks (see eval)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the places")
    p.add_argument("--json", type=Path, help="write the statistics here")


def run(args: argparse.Namespace) -> int:
    """Probe the model, print the statistics (and write them with --json)."""
    from service.inference.loading import load_runtime
    from sim_runner.embedded import EmbeddedEnv
    from sim_runner.learning.analysis.probe import direction_ranking

    loaded = load_runtime(args.checkpoint, untrained=args.untrained)
    runtime, label = loaded.runtime, loaded.label
    camera = SimCamera(width=args.resolution, height=args.resolution)
    env = EmbeddedEnv(camera=camera, look_noise=args.look_noise, world=args.world)
    stats = direction_ranking(
        env, runtime, args.split, args.houses, args.points_per_house, args.seed, progress=True
    )
    stats["checkpoint"] = label
    stats["trained"] = runtime.metadata.trained
    print(
        f"{label}: {stats['points']} points of {args.houses} {args.split} houses: spearman "
        f"{stats['spearman']:+.3f}, category-specific {stats['specific']:+.3f}, best direction "
        f"gets closer {stats['top1_good']:.2f}"
    )
    for c, v in stats["by_category"].items():
        if v["n"]:
            print(
                f"  {c:<13} spearman {v['spearman']:+.3f}  specific {v['specific'] or 0:+.3f}  "
                f"top1 {v['top1_good']:.2f}  n {v['n']}"
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(stats, indent=2) + "\n")
    return 0
