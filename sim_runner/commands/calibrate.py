"""``python -m sim_runner calibrate``: Policy Stop's stop distance per category (how close a
detection must be), from episodes run without stopping on the training houses.

    python -m sim_runner calibrate --episodes 100 --write stop_distances.json
    python -m sim_runner eval --stop policy --stop-distances stop_distances.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sim_runner.commands.common import (
    add_benchmark_options,
    add_run_options,
    add_server_options,
    add_sim_options,
    benchmark_preset,
    eval_options,
    track_explicit,
)
from sim_runner.evaluation import METHODS, calibrate_stop

NAME = "calibrate"
HELP = "tune Policy Stop's stop distance per category"
DESCRIPTION = (
    "Tune Policy Stop's stop distance per category (how close a detection must be), from "
    "episodes run without stopping on the training houses; the distances are merged into the "
    "--write file, which eval --stop policy --stop-distances reads."
)
EXAMPLES = (
    "python -m sim_runner calibrate --episodes 100 --write stop_distances.json",
    "python -m sim_runner eval --stop policy --stop-distances stop_distances.json",
)


def add_arguments(c: argparse.ArgumentParser) -> None:
    """The ``calibrate`` command's options."""
    add_sim_options(c)
    add_server_options(c)
    add_run_options(c, "train", "calibrate", "100, as the paper")
    c.add_argument("--method", choices=METHODS, default="vlv", help="the method to tune for")
    c.add_argument(
        "--write",
        type=Path,
        default=Path("stop_distances.json"),
        help="JSON of stop distances per method and category, merged into the file",
    )
    add_benchmark_options(c, unknown=False)
    track_explicit(c)


def run(args: argparse.Namespace) -> int:
    """Run the episodes without stopping, write the stop distances, print the table."""
    # No stopping at all: the whole search is recorded and Policy Stop is replayed on it. A
    # --benchmark preset sets the camera, the task and the episodes (its stop mode aside).
    benchmark = benchmark_preset(args)
    options = eval_options(
        args,
        methods=[args.method],
        stop="none",
        episodes=args.episodes,
        workers=args.workers,
        max_steps=getattr(args, "max_steps", None),
        benchmark=benchmark,
    )
    return calibrate_stop(options, args.write)
