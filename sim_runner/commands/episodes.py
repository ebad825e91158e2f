"""``python -m sim_runner episodes``: generate an episode file of the embedded simulator.

python -m sim_runner episodes --split test --episodes 1075 --out episodes/test.json.gz
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sim_runner.commands.common import add_sim_options, positive_int, sim_options
from sim_runner.episodes import generate_episodes, save_episodes
from sim_runner.nav_env import SPLIT_HELP, split_arg
from sim_runner.simulators import SimulatorUnavailable, env_factory

NAME = "episodes"
HELP = "generate an episode file of the embedded houses"
DESCRIPTION = (
    "Generate an episode file of the embedded simulator (starts and targets in the houses of "
    "a split), for eval --episodes-file to run exactly again."
)
EXAMPLES = (
    "python -m sim_runner episodes --split test --episodes 1075 --out episodes/test.json.gz",
)


def add_arguments(g: argparse.ArgumentParser) -> None:
    """The ``episodes`` command's options."""
    add_sim_options(g)
    g.add_argument("--split", type=split_arg, default="test", help=f"which houses: {SPLIT_HELP}")
    g.add_argument("--episodes", type=positive_int, default=1075, help="how many episodes")
    g.add_argument("--out", type=Path, required=True, help="episode file to write (.json.gz)")


def run(args: argparse.Namespace) -> int:
    """Generate the episodes and write them."""
    if args.sim != "embedded":
        raise SimulatorUnavailable(
            "habitat episodes come from a habitat-lab ObjectNav dataset: pass its split file to "
            "eval or calibrate as --episodes-file"
        )
    env = env_factory(sim_options(args, episodes=args.episodes, split=args.split))()
    episodes = generate_episodes(env, args.split, args.episodes, args.seed)
    meta = {"split": args.split, "seed": args.seed, "simulator": env.name}
    save_episodes(args.out, episodes, meta)
    print(f"wrote {len(episodes)} episodes to {args.out}")
    return 0
