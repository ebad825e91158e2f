"""The paint share of trunk files: how much of each trunk's features the walls' and floors'
paint explains, on one frame set with repainted twins.

Each trunk (and the seeded random one) is made as Q-learning freezes it (BatchNorm statistics
re-estimated on the train frames) and run on the val frames and their twins; the paint share
is the mean squared distance between a view's and its twin's features over twice the
features' variance (training.paint_share). Frame sets come from ``train-trunk --repaint``'s
cache (``frames-train-*.npz``, ``frames-val-*.npz``); any trunk file or torchvision's file.

    python benchmarks/paint_share.py --train runs/frames/frames-train-6000-KEY.npz \\
        --val runs/frames/frames-val-1000-KEY.npz runs/trunk128/trunk.pt runs/trunk128p/trunk.pt
        [--json benchmarks/results/paint-share.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trunks", nargs="+", type=Path, help="trunk files")
    parser.add_argument("--train", type=Path, required=True, help="train frame set (BatchNorm)")
    parser.add_argument("--val", type=Path, required=True, help="val frame set with twins")
    parser.add_argument("--seed", type=int, default=0, help="the random trunk's seed")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", type=Path, default=None, help="write the shares here")
    args = parser.parse_args(argv)

    import torch

    from sim_runner.learning.perception.frames import load_frames
    from sim_runner.learning.perception.pipeline import frozen_trunk, trunk_paint_share
    from sim_runner.machine import cpu_name

    torch.set_num_threads(args.threads)
    train, val = load_frames(args.train), load_frames(args.val)
    if val.rgb_paint is None:
        parser.error(f"{args.val} has no repainted twins (train-trunk --repaint writes them)")
    shares: dict[str, float] = {}
    for weights in [None, *args.trunks]:
        trunk = frozen_trunk(weights, train, val.spec.input_size, args.seed)
        name = "random" if weights is None else str(weights)
        shares[name] = trunk_paint_share(trunk, val)
        print(f"{name}: paint share {shares[name]}", flush=True)
    if args.json:
        record = {
            "train": str(args.train),
            "val": str(args.val),
            "cpu": cpu_name(),
            "paint_share": shares,
        }
        args.json.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
