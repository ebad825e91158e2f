"""``semantic-checks``: does a model's value see the target object, or the room's paint?

    python -m sim_runner semantic-checks --out benchmarks/results/semantic-checks/before/noise-0
    python -m sim_runner semantic-checks --look-noise 1 --checkpoint data/train/vlv-qnet.pt --out X

On views of validation houses where a target object is visible but too small to be detected,
the change of the target head's value when the object is taken out of the view (against the
other heads' change), and when the walls and floors are painted again (classic world: room
looks swapped across room types; contents world: new wall and floor pools); with 95%
intervals that resample houses (sim_runner.learning.analysis.semantic_checks).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from sim_runner.commands.common import add_camera_options, add_look_noise_option
from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS
from sim_runner.options import options_from

NAME = "semantic-checks"
HELP = "does the value see the object or the room's paint?"
DESCRIPTION = (
    "Does a model's value see the target object, or the room's paint? Two counterfactuals on "
    "views of validation houses where a target object is visible but too small to be "
    "detected: the object taken out of the view, and the walls and floors painted again; with "
    "95% intervals that resample houses."
)
EXAMPLES = (
    "python -m sim_runner semantic-checks --out runs/semantic-checks",
    "python -m sim_runner semantic-checks --look-noise 1 --checkpoint data/train/vlv-qnet.pt \\\n"
    "    --out runs/semantic-checks-noise-1",
)
REQUIRES = ("torch",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The command's options."""
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped model")
    parser.add_argument(
        "--perception",
        type=Path,
        help="instead of a model: a train-trunk state.pt, whose kind head is checked (does the "
        "trunk see the target at all?); the value of a view for a class is the largest chance "
        "over its cells that the cell shows that class",
    )
    parser.add_argument(
        "--input-size", type=int, help="the trunk's input side with --perception (default: 96)"
    )
    parser.add_argument(
        "--split",
        type=_split,
        default="val",
        help="houses: val, train, or seeds:START:COUNT with START from 5000000 on (houses of no "
        "split, that nobody tuned on); never the test houses",
    )
    parser.add_argument("--houses", type=int, help="the split's first houses (default: all)")
    parser.add_argument("--points-per-house", type=int, default=16, help="panoramas per house")
    parser.add_argument(
        "--views-per-house", type=int, default=15, help="at most this many views per house"
    )
    add_look_noise_option(parser)
    parser.add_argument(
        "--world", choices=WORLDS, default=DEFAULT_WORLD, help="the houses' looks (see eval)"
    )
    add_camera_options(parser, hfov=False)
    parser.add_argument(
        "--min-share",
        type=float,
        default=0.003,
        help="the target's smallest share of the image to count as visible",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the places")
    parser.add_argument("--resamples", type=int, default=5000, help="bootstrap resamples")
    parser.add_argument(
        "--out", type=Path, help="folder of semantic-checks.json, views.csv and the plots"
    )


def _split(text: str) -> str:
    """--split's value, checked (check_split)."""
    from sim_runner.learning.analysis.semantic_checks import check_split

    try:
        return check_split(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces a run of these options."""
    parts = ["python", "-m", "sim_runner", NAME]
    for option in (
        "checkpoint", "perception", "input_size", "split", "houses", "points_per_house",
        "views_per_house", "look_noise", "world", "resolution", "min_share", "seed",
        "resamples", "out",
    ):  # fmt: skip
        value = getattr(args, option)
        if value is not None:
            parts += [f"--{option.replace('_', '-')}", str(value)]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    """Run the checks, print the verdict and the per-class figures, write the files."""
    from client.vocabulary import CATEGORIES
    from sim_runner.learning.analysis.semantic_checks import CheckSettings, semantic_checks

    settings = options_from(CheckSettings, args)  # max_share: unset, no option
    if args.world != "classic" and args.look_noise > 0:
        print("error: look_noise applies to the classic world only", file=sys.stderr)
        return 2
    if args.perception is not None and args.checkpoint is not None:
        print("error: give --checkpoint or --perception, not both", file=sys.stderr)
        return 2
    summary = semantic_checks(
        args.checkpoint,
        args.out,
        settings,
        progress=True,
        command=command_line(args),
        perception=args.perception,
        input_size=args.input_size or 96,
    )
    where = f"{args.world} world, look noise {args.look_noise}"
    print(f"{summary['checkpoint']}, {where}: {summary['verdict']}")
    print(
        f"{'class':<13} {'views':>5} {'houses':>6} {'object':>8} {'others':>8} {'paint':>7} "
        f"{'contents':>8}"
    )
    for name in ("overall", *CATEGORIES):
        b = summary["overall"] if name == "overall" else summary["by_category"][name]
        if "object_target" not in b:
            print(f"{name:<13} {b['views']:>5} {b['houses']:>6}")
            continue
        keys = ("object_target", "object_others", "paint_target", "contents_target")
        figures = [b[k]["mean"] for k in keys]
        print(
            f"{name:<13} {b['views']:>5} {b['houses']:>6} {figures[0]:>+8.3f} "
            f"{figures[1]:>+8.3f} {figures[2]:>7.3f} {figures[3]:>+8.3f}"
        )
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0
