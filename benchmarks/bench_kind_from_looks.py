"""Benchmark whether a piece of furniture is told by its colour or by its shape and texture.

    python benchmarks/bench_kind_from_looks.py [--train-houses 40] [--val-houses 20]
        [--views 2] [--size 96] [--epochs 25] [--json benchmarks/results/kind_from_looks.json]

For each world, every piece of furniture (all 20 kinds, targets and the rest) of TRAIN and VAL
houses is looked at from up to --views random navigable points of its room 1-2.5 m away, the
camera turned to it (jittered by up to 10 degrees); a view counts when at least 40 pixels see
the piece (render_surfaces names the piece each pixel sees). Three classifiers of the kind,
trained on the TRAIN views and scored on the VAL views:

- colour: the mean RGB of the piece's pixels, by a logistic regression and a small MLP;
- CNN: a small convolutional network on a 32x32 crop around the piece (RGB and the piece's
  mask), and the same on luminance and mask only (no hue at all).

Reported: accuracy against chance as the majority kind's share of the VAL views, and balanced
accuracy (mean per-kind recall) against 1 / kinds. The contents world's targets: colour near
chance, the CNN well above it.
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np
from bench_room_from_paint import classify, probe_parser, report_worlds, scores, split_houses

from sim_runner.embedded.looks import KINDS
from sim_runner.embedded.render import render, render_surfaces

CROP = 32
MIN_PIXELS = 40


def object_views(world: str, split: str, houses: int, views: int, size: int, seed: int = 0):
    """(crops (N, 4, CROP, CROP) float32: RGB and mask, mean colour (N, 3), kind index (N,))
    of views of every piece of furniture of the first `houses` houses of split."""
    crops, means, kinds = [], [], []
    for env, cam, rng in split_houses(world, split, houses, size, seed):
        house = env.house
        for obj in house.objects:
            cx, cy = obj.center_xy
            got = 0
            for _ in range(40):
                if got == views:
                    break
                x, y = env.sample_navigable(rng)
                if not 1.0 <= math.hypot(x - cx, y - cy) <= 2.5:
                    continue
                if house.room[house.world_to_cell(x, y)] != obj.room:
                    continue
                heading = math.atan2(cy - y, cx - x) + rng.uniform(-0.17, 0.17)
                mask = render_surfaces(house, x, y, heading, cam)[1] == obj.id
                if mask.sum() < MIN_PIXELS:
                    continue
                rgb = render(house, x, y, heading, cam).rgb
                crops.append(_crop(rgb, mask))
                means.append(rgb[mask].mean(axis=0) / 255.0)
                kinds.append(KINDS.index(obj.kind))
                got += 1
    return np.stack(crops), np.array(means, np.float32), np.array(kinds)


def _crop(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(4, CROP, CROP) float32: a square around the mask's box (10% margin), RGB and mask."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    side = int(max(r1 - r0, c1 - c0) * 1.2) + 2
    rc, cc = (r0 + r1) // 2, (c0 + c1) // 2
    pad = side
    image = np.pad(np.dstack([rgb, mask.astype(np.uint8) * 255]), ((pad, pad), (pad, pad), (0, 0)))
    top, left = rc - side // 2 + pad, cc - side // 2 + pad
    window = image[top : top + side, left : left + side]
    small = cv2.resize(window, (CROP, CROP), interpolation=cv2.INTER_AREA)
    return np.transpose(small.astype(np.float32) / 255.0, (2, 0, 1))


def train_cnn(
    x_train: np.ndarray, y_train: np.ndarray, x_val: np.ndarray, epochs: int, seed: int = 0
) -> np.ndarray:
    """Val predictions of a small CNN (three conv blocks) trained with Adam, random flips."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    channels = x_train.shape[1]

    def block(a: int, b: int) -> nn.Sequential:
        return nn.Sequential(
            nn.Conv2d(a, b, 3, padding=1), nn.BatchNorm2d(b), nn.ReLU(), nn.MaxPool2d(2)
        )

    model = nn.Sequential(
        block(channels, 24), block(24, 48), block(48, 64), nn.Flatten(),
        nn.Dropout(0.3), nn.Linear(64 * (CROP // 8) ** 2, len(KINDS)),
    )  # fmt: skip
    opt = torch.optim.Adam(model.parameters(), lr=2e-3, weight_decay=1e-4)
    xt, yt = torch.from_numpy(x_train), torch.from_numpy(y_train).long()
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        model.train()
        for batch in torch.randperm(len(xt), generator=gen).split(64):
            xb = xt[batch]
            flip = torch.rand(len(xb), generator=gen) < 0.5
            xb = torch.where(flip[:, None, None, None], xb.flip(3), xb)
            opt.zero_grad()
            nn.functional.cross_entropy(model(xb), yt[batch]).backward()
            opt.step()
    model.eval()
    with torch.no_grad():
        return torch.cat([model(b).argmax(1) for b in torch.from_numpy(x_val).split(256)]).numpy()


def _gray(crops: np.ndarray) -> np.ndarray:
    """Crops as luminance and mask: (N, 2, CROP, CROP)."""
    return np.stack([crops[:, :3].mean(axis=1), crops[:, 3]], axis=1)


def measure(world: str, args: argparse.Namespace) -> dict:
    """Every classifier's scores for one world."""
    t0 = time.perf_counter()
    crops_t, mean_t, y_t = object_views(world, "train", args.train_houses, args.views, args.size)
    crops_v, mean_v, y_v = object_views(world, "val", args.val_houses, args.views, args.size, 1)
    n = len(KINDS)
    result: dict = {
        "train_views": len(y_t),
        "val_views": len(y_v),
        "val_kinds": {k: int((y_v == i).sum()) for i, k in enumerate(KINDS)},
    }
    predictions = {
        "colour_logistic": classify(mean_t, y_t, mean_v, n),
        "colour_mlp": classify(mean_t, y_t, mean_v, n, hidden=64),
        "cnn_rgb": train_cnn(crops_t, y_t, crops_v, args.epochs),
        "cnn_luminance": train_cnn(_gray(crops_t), y_t, _gray(crops_v), args.epochs),
    }
    for name, predicted in predictions.items():
        result[name] = scores(y_v, predicted, n, KINDS)
    result["seconds"] = time.perf_counter() - t0
    return result


def main() -> None:
    parser = probe_parser(__doc__, 2, "views per piece at most", "kind_from_looks.json")
    parser.add_argument("--epochs", type=int, default=25, help="CNN training epochs")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    report_worlds(args, measure, ("colour_logistic", "colour_mlp", "cnn_rgb", "cnn_luminance"))


if __name__ == "__main__":
    main()
