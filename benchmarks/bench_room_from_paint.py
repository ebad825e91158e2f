"""Benchmark how much a view's walls and floor alone say about the room it was taken in.

    python benchmarks/bench_room_from_paint.py [--train-houses 40] [--val-houses 20]
        [--views 30] [--size 96] [--json benchmarks/results/room_from_paint.json]

For each world (classic: each room type its own wall colour family and floor pattern;
contents: walls and floors from one pool per house whatever the type), views are taken at
random navigable points and headings of TRAIN houses and VAL houses; a view's label is the
type of the room the camera stands in. Only the pixels that see a wall or the floor are used
(render_surfaces names what each pixel sees): their colour histograms (4x4x4 RGB bins, each
normalised), mean and spread of colour, and floor-pattern statistics (luminance spread, mean
absolute difference between neighbouring floor pixels across and down the image, and the share
of such pairs that differ by more than 0.05). A multinomial logistic regression and a small MLP
(one hidden layer of 64) are trained on the TRAIN views and scored on the VAL views.

Reported per world and classifier: accuracy against chance as the majority class's share of
the VAL views, and balanced accuracy (the mean of the per-type recalls) against chance as
1 / number of types. The contents world's target: at most 1.5x chance.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sim_runner.embedded import ROOM_TYPES, WORLDS, EmbeddedEnv
from sim_runner.embedded.house import SURFACE_FLOOR, SURFACE_WALL
from sim_runner.embedded.render import render, render_surfaces
from sim_runner.machine import cpu_name
from sim_runner.nav_env import SimCamera

BINS = 4


def split_houses(
    world: str, split: str, houses: int, size: int, seed: int
) -> Iterator[tuple[EmbeddedEnv, SimCamera, np.random.Generator]]:
    """(env with the house loaded, the square camera, the house's random generator) of each
    of the first `houses` houses of split in turn (the env closed after the last)."""
    cam = SimCamera(width=size, height=size)
    env = EmbeddedEnv(camera=cam, cache_houses=1, world=world)
    for k, scene in enumerate(env.scenes(split)[:houses]):
        env.load(scene)
        yield env, cam, np.random.default_rng([seed, k])
    env.close()


def room_views(world: str, split: str, houses: int, views: int, size: int, seed: int = 0):
    """(rgb (N, S, S, 3) uint8, surface (N, S, S) uint8, room type index (N,)) of views at
    random navigable points and headings of the first `houses` houses of split."""
    rgbs, surfaces, labels = [], [], []
    for env, cam, rng in split_houses(world, split, houses, size, seed):
        house = env.house
        for _ in range(views):
            x, y = env.sample_navigable(rng)
            heading = float(rng.uniform(-math.pi, math.pi))
            rgbs.append(render(house, x, y, heading, cam).rgb)
            surfaces.append(render_surfaces(house, x, y, heading, cam)[0])
            room = house.room[house.world_to_cell(x, y)]
            labels.append(ROOM_TYPES.index(house.rooms[int(room)].kind))
    return np.stack(rgbs), np.stack(surfaces), np.array(labels)


def _histogram(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(BINS^3,) share of the masked pixels in each RGB bin (zeros when none)."""
    q = (rgb[mask].astype(np.int64) * BINS) // 256
    index = (q[:, 0] * BINS + q[:, 1]) * BINS + q[:, 2]
    counts = np.bincount(index, minlength=BINS**3).astype(np.float64)
    return counts / max(counts.sum(), 1.0)


def _pattern(lum: np.ndarray, mask: np.ndarray) -> list[float]:
    """Floor-pattern statistics of the masked luminance: spread, and for neighbouring pairs
    across and down, the mean absolute difference and the share above 0.05."""
    out = [float(lum[mask].std()) if mask.any() else 0.0]
    for a, b, m in (
        (lum[:, 1:], lum[:, :-1], mask[:, 1:] & mask[:, :-1]),
        (lum[1:], lum[:-1], mask[1:] & mask[:-1]),
    ):
        d = np.abs(a - b)[m]
        out += [float(d.mean()), float((d > 0.05).mean())] if d.size else [0.0, 0.0]
    return out


def paint_features(rgb: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """(N, F) features of the wall and floor pixels of views (see the module's docstring)."""
    rows = []
    for image, surf in zip(rgb, surface, strict=True):
        lum = image.astype(np.float64).mean(axis=2) / 255.0
        feats: list[float] = []
        for sid in (SURFACE_WALL, SURFACE_FLOOR):
            mask = surf == sid
            pixels = image[mask].astype(np.float64) / 255.0
            feats += list(_histogram(image, mask))
            feats += list(pixels.mean(axis=0)) if len(pixels) else [0.0] * 3
            feats += list(pixels.std(axis=0)) if len(pixels) else [0.0] * 3
        feats += _pattern(lum, surf == SURFACE_FLOOR)
        rows.append(feats)
    return np.array(rows, np.float32)


def classify(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_val: np.ndarray,
    n_classes: int,
    hidden: int = 0,
    steps: int = 600,
    weight_decay: float = 1e-3,
    seed: int = 0,
) -> np.ndarray:
    """Val predictions of a classifier trained full-batch with Adam on standardised features:
    multinomial logistic regression (hidden 0) or an MLP with one hidden ReLU layer."""
    import torch

    torch.manual_seed(seed)
    mean, std = x_train.mean(axis=0), x_train.std(axis=0) + 1e-6
    xt = torch.from_numpy((x_train - mean) / std).float()
    xv = torch.from_numpy((x_val - mean) / std).float()
    yt = torch.from_numpy(y_train).long()
    d = xt.shape[1]
    if hidden:
        model = torch.nn.Sequential(
            torch.nn.Linear(d, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, n_classes)
        )
    else:
        model = torch.nn.Linear(d, n_classes)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2, weight_decay=weight_decay)
    for _ in range(steps):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(model(xt), yt).backward()
        opt.step()
    with torch.no_grad():
        return model(xv).argmax(dim=1).numpy()


def scores(y: np.ndarray, predicted: np.ndarray, n_classes: int, names=None) -> dict:
    """Accuracy, the majority class's share, balanced accuracy, 1 / classes present, and each
    present class's recall (by its name in names when given)."""
    present = [c for c in range(n_classes) if (y == c).any()]
    recalls = [float((predicted[y == c] == c).mean()) for c in present]
    majority = float(np.bincount(y, minlength=n_classes).max() / len(y))
    accuracy = float((predicted == y).mean())
    balanced = float(np.mean(recalls))
    return {
        "accuracy": accuracy,
        "chance_majority": majority,
        "accuracy_over_chance": accuracy / majority,
        "balanced_accuracy": balanced,
        "chance_uniform": 1.0 / len(present),
        "balanced_over_chance": balanced * len(present),
        "recall": {
            (names[c] if names else str(c)): r for c, r in zip(present, recalls, strict=True)
        },
    }


def measure(world: str, args: argparse.Namespace) -> dict:
    """Both classifiers' scores for one world."""
    t0 = time.perf_counter()
    train = room_views(world, "train", args.train_houses, args.views, args.size)
    val = room_views(world, "val", args.val_houses, args.views, args.size, seed=1)
    x_train, x_val = paint_features(*train[:2]), paint_features(*val[:2])
    n = len(ROOM_TYPES)
    result = {
        "train_views": len(train[2]),
        "val_views": len(val[2]),
        "val_types": {t: int((val[2] == i).sum()) for i, t in enumerate(ROOM_TYPES)},
    }
    for name, hidden in (("logistic", 0), ("mlp", 64)):
        predicted = classify(x_train, train[2], x_val, n, hidden=hidden)
        result[name] = scores(val[2], predicted, n, ROOM_TYPES)
    wall_share = [float(np.isin(s, (SURFACE_WALL, SURFACE_FLOOR)).mean()) for s in val[1]]
    result["wall_floor_pixel_share"] = float(np.mean(wall_share))
    result["seconds"] = time.perf_counter() - t0
    return result


def probe_parser(doc: str, views: int, views_help: str, json_name: str) -> argparse.ArgumentParser:
    """The options of a benchmark that trains classifiers on TRAIN views and scores them on VAL
    views of each world (this one, bench_kind_from_looks): houses, views, their size, worlds
    and the JSON file."""
    parser = argparse.ArgumentParser(description=doc.split("\n")[0])
    parser.add_argument("--train-houses", type=int, default=40)
    parser.add_argument("--val-houses", type=int, default=20)
    parser.add_argument("--views", type=int, default=views, help=views_help)
    parser.add_argument("--size", type=int, default=96, help="view side (px)")
    parser.add_argument("--worlds", nargs="+", choices=WORLDS, default=list(WORLDS))
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results") / json_name)
    return parser


def report_worlds(args: argparse.Namespace, measure, classifiers: tuple[str, ...]) -> None:
    """measure(world, args) of each of args.worlds: a Markdown row per world and classifier
    (accuracy and balanced accuracy against chance), and all of it in args.json."""
    result = {"cpu": cpu_name(), "config": vars(args) | {"json": str(args.json)}, "worlds": {}}
    print("| world | classifier | accuracy (chance: majority) | balanced acc. (chance: 1/n) |")
    print("|---|---|---|---|")
    for world in args.worlds:
        r = result["worlds"][world] = measure(world, args)
        for name in classifiers:
            s = r[name]
            print(
                f"| {world} | {name} | {s['accuracy']:.3f} ({s['chance_majority']:.3f}; "
                f"{s['accuracy_over_chance']:.2f}x) | {s['balanced_accuracy']:.3f} "
                f"({s['chance_uniform']:.3f}; {s['balanced_over_chance']:.2f}x) |"
            )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")


def main() -> None:
    args = probe_parser(__doc__, 30, "views per house", "room_from_paint.json").parse_args()
    report_worlds(args, measure, ("logistic", "mlp"))


if __name__ == "__main__":
    main()
