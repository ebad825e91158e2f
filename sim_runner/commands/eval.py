"""``python -m sim_runner eval``: run episodes through the server, print SPL and success.

    python -m sim_runner eval --quick
    python -m sim_runner eval --method vlv --method topological_exploration \\
        --split test --episodes 200 --workers 2 --out runs/test200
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
    option_group,
    positive_int,
    track_explicit,
)
from sim_runner.embedded.world_controls import WORLD_CONTROLS, WORLD_HELP
from sim_runner.evaluation import METHODS, EvalOptions, evaluate
from sim_runner.value_controls import VALUE_CONTROLS, control_label

NAME = "eval"
HELP = "run episodes through the server; print SPL and success"
DESCRIPTION = (
    "Run ObjectGoal episodes in a simulator through the server, as a robot would: each method "
    "on the same episodes, against a server it spawns or one at --server. It writes the run "
    "folder (records, summary.json, tables.md, plots) and prints the SPL and success tables, "
    "then one line per method."
)
EXAMPLES = (
    "python -m sim_runner eval --quick",
    "python -m sim_runner eval --method vlv --method topological_exploration --episodes 200 \\\n"
    "    --workers 2 --out runs/test200",
    "python -m sim_runner eval --server http://127.0.0.1:8000 --episodes 20",
    "python -m sim_runner eval --benchmark hm3d-objectnav --server http://127.0.0.1:8000 \\\n"
    "    --scene-dataset data/scene_datasets/hm3d/hm3d_annotated_basis.scene_dataset_config.json",
)
#: --quick: what it sets where the command line does not.
QUICK = {"episodes": 9, "workers": 2, "methods": list(METHODS[:3])}


def add_arguments(e: argparse.ArgumentParser) -> None:
    """The ``eval`` command's options: its own and the run's first, then the simulators' and
    the server's."""
    e.add_argument("--quick", action="store_true", help="3 methods x 9 test episodes, 2 workers")
    e.add_argument("--method", action="append", choices=METHODS, help="repeatable; default vlv")
    e.add_argument(
        "--value-control",
        action="append",
        choices=VALUE_CONTROLS,
        help="repeatable: also run vlv with the agent scoring panoramas itself (/v1/value) "
        "and sending these values; recorded as method vlv+CONTROL. right-head: the target's "
        "head (same decisions as images); wrong-category: another class's head; mean-head: "
        "the mean of the five heads; shuffled: the 12 values permuted; untrained: the "
        "untrained network (a second spawned server)",
    )
    add_run_options(e, "test", "eval", "50; quick 9")
    option_group(e, "embedded").add_argument(
        "--world-control", choices=WORLD_CONTROLS, help=WORLD_HELP
    )
    e.add_argument(
        "--stop",
        choices=["oracle", "policy"],
        default="oracle",
        help="oracle: an episode succeeds when the agent comes near the object; policy: the "
        "agent must also stop there itself (Policy Stop)",
    )
    e.add_argument(
        "--stop-distances",
        type=Path,
        help="Policy Stop's stop distances per method and category, as calibrate writes them "
        "(default: the server's)",
    )
    e.add_argument(
        "--max-steps",
        type=positive_int,
        help="actions per episode, scan turns included, after which it fails (default: the "
        "simulator's, 500 as in habitat-lab's ObjectNav); a smaller budget makes a quick check",
    )
    e.add_argument(
        "--view",
        action="store_true",
        help="print the address of the first episode's live view (a page that draws the "
        "session as the agent runs it, then follows the next episodes); with API keys on, add "
        "#key=<key> to it or type the key in the page",
    )
    add_sim_options(e)
    add_benchmark_options(e)
    add_server_options(e)
    track_explicit(e)


def options(args: argparse.Namespace) -> EvalOptions:
    """The run the options ask for: --benchmark's preset where the command line does not say
    otherwise; --quick's settings where not given; the methods, then vlv under each
    --value-control."""
    benchmark = benchmark_preset(args)
    episodes, workers, method = args.episodes, args.workers, args.method
    if args.quick:
        episodes = episodes or QUICK["episodes"]
        workers = workers or QUICK["workers"]
        method = method or QUICK["methods"]
    controls = list(dict.fromkeys(args.value_control or []))
    methods = (method or ([] if controls else ["vlv"])) + [control_label(c) for c in controls]
    return eval_options(
        args,
        methods=methods,
        stop=args.stop,
        episodes=episodes,
        workers=workers,
        max_steps=args.max_steps,
        view=args.view,
        stop_distances=args.stop_distances,
        value_controls=tuple(controls),
        world_control=args.world_control,
        benchmark=benchmark,
    )


def run(args: argparse.Namespace) -> int:
    """Run the episodes, write the run folder, print the tables."""
    return evaluate(options(args))
