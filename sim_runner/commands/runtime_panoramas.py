"""``python -m sim_runner runtime-panoramas``: render the panoramas a server checks its model
runtimes on (VLV_RUNTIME=auto), from val houses (sim_runner.learning.analysis.runtime_panoramas).

    python -m sim_runner runtime-panoramas --split val --panoramas 32 \\
        --out service/model/default/runtime-panoramas.npz
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim_runner.commands.common import add_camera_options
from sim_runner.nav_env import SPLIT_HELP, SimCamera, split_arg

NAME = "runtime-panoramas"
HELP = "render the panoramas the server checks runtimes on"
DESCRIPTION = (
    "Render the panoramas a server checks its model runtimes on at start-up (VLV_RUNTIME=auto: "
    "each runtime's values are compared with fp32 torch's on them, and the first 8 calibrate "
    "INT8), 12 views each, from houses of a split. The server reads the shipped file, "
    "service/model/default/runtime-panoramas.npz (the default --out): render it again after "
    "changing the camera or the houses."
)
EXAMPLES = (
    "python -m sim_runner runtime-panoramas --panoramas 8 --out runs/panoramas.npz",
    "python -m sim_runner runtime-panoramas --split val --panoramas 32 \\\n"
    "    --out service/model/default/runtime-panoramas.npz   # the shipped file",
)
#: Where the shipped set lives (the server's default), relative to the repository root.
DEFAULT_OUT = Path("service/model/default/runtime-panoramas.npz")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``runtime-panoramas`` command's options."""
    p.add_argument("--split", type=split_arg, default="val", help=f"which houses: {SPLIT_HELP}")
    p.add_argument("--panoramas", type=int, default=32, help="how many panoramas")
    p.add_argument("--houses", type=int, default=20, help="houses they are spread over")
    add_camera_options(p, hfov=False)
    p.add_argument("--seed", type=int, default=0, help="random seed of the places")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the .npz file to write")


def run(args: argparse.Namespace) -> int:
    """Render the panoramas and write them with their manifest."""
    import numpy as np

    from service.inference.runtimes.agreement import PANORAMA_FORMAT
    from sim_runner.embedded import EmbeddedEnv
    from sim_runner.learning.analysis.runtime_panoramas import render_panoramas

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
