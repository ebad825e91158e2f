"""The panoramas the server checks its model runtimes on, rendered from val houses.

A server started with ``VLV_RUNTIME=auto`` builds each runtime this CPU can run, scores a fixed
set of panoramas with each and with fp32 torch, and serves the fastest whose values agree. The
INT8 runtime takes its activation ranges from the first of these panoramas and is checked on
the rest. The set ships beside the default model; this command makes it again, or a new one
from other houses:

    python -m sim_runner runtime-panoramas --split val --panoramas 32 \\
        --out service/model/default/runtime-panoramas.npz

Each panorama is 12 views, 30 degrees apart, from a random navigable place of a house, as the
robot takes them before it asks for a next goal. The file holds ``panoramas`` (N, 12, S, S, 3)
uint8 and a JSON ``manifest`` (split, seed, houses, camera).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.vocabulary import DIRECTIONS
from service.inference.runtimes.agreement import PANORAMA_FORMAT
from sim_runner.embedded import EmbeddedEnv
from sim_runner.nav_env import SPLIT_HELP, SimCamera, split_arg

DEFAULT_OUT = Path("service/model/default/runtime-panoramas.npz")


def render_panoramas(
    env: EmbeddedEnv, split: str, count: int, houses: int, seed: int = 0, progress: bool = False
) -> np.ndarray:
    """count panoramas, spread evenly over the first `houses` houses of split:
    (count, 12, h, w, 3) uint8, each from a uniformly random navigable place."""
    scenes = env.scenes(split)[:houses]
    if not scenes:
        raise ValueError(f"split {split!r} has no houses")
    rng = np.random.default_rng(seed)
    headings = [2.0 * math.pi * k / DIRECTIONS for k in range(DIRECTIONS)]
    out = []
    with tqdm(total=count, desc="panoramas", unit="pano", disable=not progress) as bar:
        for i in range(count):
            if i == 0 or scenes[i % len(scenes)] != scenes[(i - 1) % len(scenes)]:
                env.load(scenes[i % len(scenes)])
            p = env.sample_navigable(rng)
            out.append(np.stack([env.view(p, h).rgb for h in headings]))
            bar.update(1)
    return np.stack(out)


def add_parser(subparsers: Any) -> None:
    """Add the ``runtime-panoramas`` command."""
    p = subparsers.add_parser(
        "runtime-panoramas",
        help="render the panoramas a server checks its model runtimes on (VLV_RUNTIME=auto)",
    )
    p.add_argument("--split", type=split_arg, default="val", help=f"which houses: {SPLIT_HELP}")
    p.add_argument("--panoramas", type=int, default=32, help="how many panoramas")
    p.add_argument("--houses", type=int, default=20, help="houses they are spread over")
    p.add_argument("--resolution", type=int, default=128, help="camera image side (px)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the places")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the .npz file to write")
    p.set_defaults(func=main_runtime_panoramas)


def main_runtime_panoramas(args: argparse.Namespace) -> int:
    """The ``runtime-panoramas`` command."""
    if args.panoramas < 1 or args.houses < 1:
        raise SystemExit("error: --panoramas and --houses must be at least 1")
    camera = SimCamera(width=args.resolution, height=args.resolution)
    env = EmbeddedEnv(camera=camera)
    panoramas = render_panoramas(
        env, args.split, args.panoramas, args.houses, args.seed, progress=True
    )
    manifest = {
        "format": PANORAMA_FORMAT,
        "split": args.split,
        "houses": args.houses,
        "seed": args.seed,
        "camera": {"width": camera.width, "height": camera.height, "hfov_deg": camera.hfov_deg},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, panoramas=panoramas, manifest=json.dumps(manifest))
    size_mb = args.out.stat().st_size / 1e6
    print(f"{len(panoramas)} panoramas of {args.split} houses -> {args.out} ({size_mb:.1f} MB)")
    return 0
