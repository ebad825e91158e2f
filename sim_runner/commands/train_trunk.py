"""``python -m sim_runner train-trunk``: an object-aware ResNet-18 trunk from the simulator.

Supervised perception pretraining on views of the train houses: per cell of the trunk's output
grid, which furniture kinds it shows (and, with a depth weight, how far it is), from the
simulator's own labels. The trunk file it writes is what ``train --trunk-weights`` takes. A
linear probe on val houses compares it with the random trunk training uses by default.

    python -m sim_runner train-trunk --out runs/trunk-small --frames 2000 --epochs 2
    python -m sim_runner train --trunk-weights runs/trunk-small/trunk.pt ...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sim_runner.options import options_from

NAME = "train-trunk"
HELP = "pretrain the ResNet-18 trunk to see furniture"
DESCRIPTION = (
    "Pretrain the ResNet-18 trunk to see furniture, from the simulator's own labels on views "
    "of the train houses; the trunk file it writes is what train --trunk-weights takes."
)
EXAMPLES = (
    "python -m sim_runner train-trunk --out runs/trunk-small --frames 2000 --epochs 2",
    "python -m sim_runner train --trunk-weights runs/trunk-small/trunk.pt --tours data/tours \\\n"
    "    --active data/active --out data/train-trunk",
)
REQUIRES = ("torch",)


def _input_size(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 32 or value % 32:
        raise argparse.ArgumentTypeError(f"a multiple of 32 (96, 128), got {text!r}")
    return value


_INPUT_SIZE_HELP = "network input side (px, a multiple of 32: 96 as the shipped model, or 128)"
_MIN_SHARE_HELP = "a kind is in a cell when it covers at least this share of the cell's pixels"
_INVARIANCE_HELP = (
    "weight of the paint loss: how far the walls' and floors' paint moves the trunk's features "
    "(needs --repaint; 0: none)"
)
_BALANCE_HELP = (
    "how much more a rare kind's cells weigh in the kinds loss: ((1 - share) / share) to this "
    "power, share the kind's part of the training cells (0: all alike; 0.5: a toilet in 0.5%% "
    "of the cells weighs 14 times)"
)
#: (flag, type, default, help) of each option after --out; type bool: a switch.
_OPTIONS: tuple[tuple[str, Any, Any, str], ...] = (
    ("--cache", Path, None, "folder of the rendered frame sets (default OUT)"),
    ("--frames", int, 2000, "training views (train houses)"),
    ("--val-frames", int, 500, "views of val houses (probe)"),
    ("--houses", int, None, "use the first N train houses (default all)"),
    ("--val-houses", int, None, "use the first N val houses (default all)"),
    ("--resolution", int, 128, "camera side (px)"),
    ("--hfov", float, 90.0, "camera field of view (degrees)"),
    ("--input-size", _input_size, 96, _INPUT_SIZE_HELP),
    ("--look-noise", float, 0.0, "chance a room looks like a random type (classic world)"),
    ("--epochs", int, 2, "passes over the training views"),
    ("--batch-size", int, 64, "views per step"),
    ("--lr", float, 1e-3, "Adam learning rate"),
    ("--weight-decay", float, 1e-4, "Adam weight decay"),
    ("--min-share", float, 0.1, _MIN_SHARE_HELP),
    ("--depth-weight", float, 0.5, "weight of the depth loss (0: none)"),
    ("--repaint", bool, False, "render every view again with other walls and floors"),
    ("--invariance", float, 0.0, _INVARIANCE_HELP),
    ("--balance", float, 0.0, _BALANCE_HELP),
    ("--hue-jitter", float, 180.0, "hue turns by up to this (degrees)"),
    ("--saturation-jitter", float, 0.8, "saturation x 1 +- s"),
    ("--brightness-jitter", float, 0.3, "brightness x 1 +- b"),
    ("--contrast-jitter", float, 0.3, "contrast x 1 +- c"),
    ("--no-flip", bool, False, "no left-right flips"),
    ("--probe-frames", int, 2000, "training views the linear probe fits on (0: no probe)"),
    ("--init", Path, None, "start from this trunk file (or torchvision's) and its kind head"),
    ("--seed", int, 0, "random seed (views and training)"),
    ("--threads", int, None, "torch threads (default: torch's)"),
    ("--resume", bool, False, "continue OUT/state.pt"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The command's options: --out, --world, then those of _OPTIONS in its order."""
    from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS

    parser.add_argument("--out", type=Path, required=True, help="output folder (trunk.pt, report)")
    parser.add_argument(
        "--world", choices=WORLDS, default=DEFAULT_WORLD, help="the houses' looks (see eval)"
    )
    for flag, kind, default, text in _OPTIONS:
        if kind is bool:
            parser.add_argument(flag, action="store_true", help=text)
        else:
            parser.add_argument(flag, type=kind, default=default, help=text)


def run(args: argparse.Namespace) -> int:
    """Build the options and run the pretraining."""
    if args.invariance < 0 or (args.invariance > 0 and not args.repaint):
        print("error: --invariance takes a weight >= 0, and needs --repaint", file=sys.stderr)
        return 2
    if args.balance < 0:
        print("error: --balance takes an exponent >= 0", file=sys.stderr)
        return 2
    if args.init is not None:
        from sim_runner.learning.perception.weights import trunk_file_error

        problem = trunk_file_error(args.init)
        if problem:
            print(f"error: --init {problem}", file=sys.stderr)
            return 2
    from sim_runner.learning.perception.frames import FrameSpec
    from sim_runner.learning.perception.model import Jitter
    from sim_runner.learning.perception.pipeline import PretrainOptions, pretrain
    from sim_runner.learning.perception.training import TrainConfig

    jitter = Jitter(
        hue_deg=args.hue_jitter,
        saturation=args.saturation_jitter,
        brightness=args.brightness_jitter,
        contrast=args.contrast_jitter,
        flip=0.0 if args.no_flip else 0.5,
    )
    opts = options_from(
        PretrainOptions,
        args,
        train=options_from(FrameSpec, args, split="train", hfov_deg=args.hfov),
        val=options_from(
            FrameSpec,
            args,
            split="val",
            frames=args.val_frames,
            houses=args.val_houses,
            hfov_deg=args.hfov,
        ),
        config=options_from(TrainConfig, args, jitter=jitter),
        cache_dir=args.cache,
        command=" ".join(["python -m sim_runner", *sys.argv[1:]]),
    )
    try:
        pretrain(opts)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
