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

NAME = "train-trunk"
HELP = "pretrain the ResNet-18 trunk to see furniture (simulator labels, train houses)"
REQUIRES = ("torch",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The command's options."""
    p = parser
    p.add_argument("--out", type=Path, required=True, help="output folder (trunk.pt, report)")
    p.add_argument("--cache", type=Path, help="folder of the rendered frame sets (default OUT)")
    p.add_argument("--frames", type=int, default=2000, help="training views (train houses)")
    p.add_argument("--val-frames", type=int, default=500, help="views of val houses (probe)")
    p.add_argument("--houses", type=int, help="use the first N train houses (default all)")
    p.add_argument("--val-houses", type=int, help="use the first N val houses (default all)")
    p.add_argument("--resolution", type=int, default=128, help="camera side (px)")
    p.add_argument("--hfov", type=float, default=90.0, help="camera field of view (degrees)")
    p.add_argument(
        "--input-size",
        type=_input_size,
        default=96,
        help="network input side (px, a multiple of 32: 96 as the shipped model, or 128)",
    )
    p.add_argument(
        "--look-noise", type=float, default=0.0, help="chance a room looks like a random type"
    )
    p.add_argument("--epochs", type=int, default=2, help="passes over the training views")
    p.add_argument("--batch-size", type=int, default=64, help="views per step")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--weight-decay", type=float, default=1e-4, help="Adam weight decay")
    p.add_argument(
        "--min-share",
        type=float,
        default=0.1,
        help="a kind is in a cell when it covers at least this share of the cell's pixels",
    )
    p.add_argument(
        "--depth-weight", type=float, default=0.5, help="weight of the depth loss (0: none)"
    )
    p.add_argument(
        "--hue-jitter", type=float, default=180.0, help="hue turns by up to this (degrees)"
    )
    p.add_argument("--saturation-jitter", type=float, default=0.8, help="saturation x 1 +- s")
    p.add_argument("--brightness-jitter", type=float, default=0.3, help="brightness x 1 +- b")
    p.add_argument("--contrast-jitter", type=float, default=0.3, help="contrast x 1 +- c")
    p.add_argument("--no-flip", action="store_true", help="no left-right flips")
    p.add_argument(
        "--probe-frames",
        type=int,
        default=2000,
        help="training views the linear probe fits on (0: no probe)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (views and training)")
    p.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    p.add_argument("--resume", action="store_true", help="continue OUT/state.pt")


def _input_size(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 32 or value % 32:
        raise argparse.ArgumentTypeError(f"a multiple of 32 (96, 128), got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    """Build the options and run the pretraining."""
    from sim_runner.learning.perception.frames import FrameSpec
    from sim_runner.learning.perception.model import Jitter
    from sim_runner.learning.perception.pipeline import PretrainOptions, pretrain
    from sim_runner.learning.perception.training import TrainConfig

    camera = {"resolution": args.resolution, "hfov_deg": args.hfov, "input_size": args.input_size}
    common = {"seed": args.seed, "look_noise": args.look_noise, **camera}
    jitter = Jitter(
        hue_deg=args.hue_jitter,
        saturation=args.saturation_jitter,
        brightness=args.brightness_jitter,
        contrast=args.contrast_jitter,
        flip=0.0 if args.no_flip else 0.5,
    )
    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        min_share=args.min_share,
        depth_weight=args.depth_weight,
        seed=args.seed,
        jitter=jitter,
    )
    opts = PretrainOptions(
        out=args.out,
        train=FrameSpec(split="train", frames=args.frames, houses=args.houses, **common),
        val=FrameSpec(split="val", frames=args.val_frames, houses=args.val_houses, **common),
        config=config,
        probe_frames=args.probe_frames,
        cache_dir=args.cache,
        resume=args.resume,
        threads=args.threads,
        command=" ".join(["python -m sim_runner", *sys.argv[1:]]),
    )
    try:
        pretrain(opts)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
