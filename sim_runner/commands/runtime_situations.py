"""``python -m sim_runner runtime-situations``: record the next_goal situations a server checks
its runtimes' decisions on (VLV_RUNTIME=auto), from val episodes
(sim_runner.learning.analysis.runtime_situations).

    python -m sim_runner runtime-situations --split val --episodes 16 --max-calls 5 \\
        --out service/model/default/runtime-situations.npz
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sim_runner.commands.common import add_camera_options, positive_int
from sim_runner.nav_env import SPLIT_HELP, SimCamera, split_arg

NAME = "runtime-situations"
HELP = "record the goal choices runtimes are checked on"
DESCRIPTION = (
    "Run episodes with the agent against a spawned fp32 server and record every next_goal "
    "call: the session's config, the pose, the panorama, its detections and the map. A server "
    "choosing its runtime (VLV_RUNTIME=auto) replays them with each runtime's values and "
    "accepts a runtime only where it picks the goals fp32 picks. The server reads the shipped "
    "file, service/model/default/runtime-situations.npz (the default --out): record it again "
    "with the model it ships beside after changing the model, the camera or the houses."
)
EXAMPLES = (
    "python -m sim_runner runtime-situations --episodes 2 --max-calls 3 \\\n"
    "    --out runs/situations.npz",
    "python -m sim_runner runtime-situations --split val --episodes 16 --max-calls 5 \\\n"
    "    --out service/model/default/runtime-situations.npz   # the shipped file",
)
DEFAULT_OUT = Path("service/model/default/runtime-situations.npz")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``runtime-situations`` command's options."""
    from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS

    p.add_argument("--split", type=split_arg, default="val", help=f"which houses: {SPLIT_HELP}")
    p.add_argument("--episodes", type=positive_int, default=16, help="episodes to run")
    p.add_argument(
        "--max-calls", type=positive_int, default=5, help="next_goal calls kept per episode"
    )
    p.add_argument("--world", choices=WORLDS, default=DEFAULT_WORLD, help="the houses' looks")
    p.add_argument("--checkpoint", type=Path, help="the model to serve (default: the shipped)")
    add_camera_options(p, hfov=False)
    p.add_argument("--seed", type=int, default=0, help="random seed of the episodes")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the .npz file to write")


def run(args: argparse.Namespace) -> int:
    """Record the situations and write them with their manifest."""
    from service.inference.runtimes.decisions import save_situations
    from sim_runner.embedded import EmbeddedEnv
    from sim_runner.episodes import generate_episodes
    from sim_runner.learning.analysis.runtime_situations import record_situations

    camera = SimCamera(width=args.resolution, height=args.resolution)
    env = EmbeddedEnv(camera=camera, world=args.world)
    episodes = generate_episodes(env, args.split, args.episodes, args.seed, progress=False)
    source = {
        "split": args.split,
        "episodes": args.episodes,
        "max_calls": args.max_calls,
        "world": args.world,
        "seed": args.seed,
        "checkpoint": str(args.checkpoint) if args.checkpoint else "default",
        "camera": {"width": camera.width, "height": camera.height, "hfov_deg": camera.hfov_deg},
    }
    situations = record_situations(
        env, episodes, args.checkpoint, args.max_calls, args.seed, source, progress=True
    )
    save_situations(args.out, situations)
    size_mb = args.out.stat().st_size / 1e6
    print(
        f"{situations.count} situations ({len(situations.panoramas)} panoramas) of "
        f"{len(situations.episodes)} sessions in {args.split} houses -> {args.out} "
        f"({size_mb:.1f} MB)"
    )
    return 0
