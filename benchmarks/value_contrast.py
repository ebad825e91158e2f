"""Does a value rank the directions at a place as the true values do, and does it owe a small
target's pull to the target or to the rest of the view?

Tours are walked in houses no model trained on (default the first 20 val houses), with the four
views of each step and their true view values (gamma^(d / 0.25), d the geodesic distance along
the view to the nearest object of the class: what strong supervision regresses). For each model
and class, over the steps:

- ``rank``: Spearman's correlation of the model's four view values with the true four, averaged
  over the steps where the true ones differ;
- ``best``: the share of those steps where the model's best view is a truly best one (chance is
  about 0.25-0.3, ties counted);
- ``contrast``: at steps where one view shows the target small (0.5-0.8% of the image: visible,
  below the detector's threshold) and another shows none of it, the first's value minus the
  second's, for the model and for the true values (``true_contrast``), and the same difference
  of the other classes' values (``others``). The semantic checks remove the target from the
  same view; this compares two views of one place. A model can match the true contrast while
  its object counterfactual stays near zero: it then reads the target's direction from
  something else in the view (the room the target stands in), not from the target.

    python benchmarks/value_contrast.py --world spare --tours runs/contrast-tours \\
        runs/train-a/vlv-qnet.pt runs/train-b/vlv-qnet.pt --out benchmarks/results/x
    # the training houses' own tours, on train's cached features, 4,000 steps of them
    python benchmarks/value_contrast.py --tours data/tours --sample 4000 \\
        --features data/work/features-tours-FINGERPRINT.npy \\
        runs/train-a/vlv-qnet.pt --out runs/contrast-train
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

SMALL = (0.005, 0.008)  # the target's share of the view: visible, below the detector's threshold


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", type=Path, help="vlv-qnet.pt files")
    parser.add_argument("--world", default="classic", help="the houses' looks")
    parser.add_argument("--split", default="val", help="the houses (default val)")
    parser.add_argument("--houses", type=int, default=20, help="first N houses of the split")
    parser.add_argument("--tours-per-house", type=int, default=3, help="tours per house")
    parser.add_argument("--tours", type=Path, required=True, help="tours folder (made if absent)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--gamma", type=float, default=0.99, help="the true values' discount")
    parser.add_argument(
        "--features",
        type=Path,
        default=None,
        help="cached trunk features of these tours to use for every model (train's "
        "features-tours-*.npy in its --work folder: its full-precision trunk, of which a "
        "checkpoint keeps a float16 copy); default: each model's own, made in the tours folder",
    )
    parser.add_argument(
        "--sample", type=int, default=0, help="measure this many random steps (default all)"
    )
    parser.add_argument("--out", type=Path, required=True, help="JSON, CSV and plot go here")
    args = parser.parse_args(argv)

    import torch

    from service.model import load_checkpoint
    from sim_runner.learning.tours.data import load_tours, manifest_classes
    from sim_runner.learning.tours.walker import generate_tours
    from sim_runner.learning.training.features import extract_features, trunk_fingerprint
    from sim_runner.learning.training.qlearning import discount_value
    from sim_runner.machine import cpu_name

    torch.set_num_threads(args.threads)
    if not (args.tours / "manifest.json").is_file():
        generate_tours(
            args.tours,
            split=args.split,
            houses=args.houses,
            tours_per_house=args.tours_per_house,
            house_world=args.world,
        )
    tours = load_tours(args.tours)
    classes = manifest_classes(tours.manifest)
    steps = len(tours.action)
    picked = np.arange(steps)
    if 0 < args.sample < steps:
        picked = np.sort(np.random.default_rng(0).choice(steps, args.sample, replace=False))
    truth = discount_value(np.asarray(tours.geodesic_view)[picked], args.gamma, dtype=np.float64)
    visible = np.asarray(tours.visible)[picked]
    given = _given(args.features, steps) if args.features else None
    rows: list[dict[str, Any]] = []
    for ck in args.checkpoints:
        net, meta = load_checkpoint(ck)
        net.eval()
        # Models on one frozen trunk share its features (named as train names its cache).
        cache = args.tours / f"features-tours-{trunk_fingerprint(net)}.npy"
        feats = given if given is not None else extract_features(net, tours, cache)
        values = _values(net, feats[picked], torch)
        names = meta.classes
        for c, name in enumerate(classes):
            if name in names:
                rows.append(
                    {"model": ck.parent.name, "class": name}
                    | _measures(values[..., names.index(name)], values, truth, visible, c)
                )
    args.out.mkdir(parents=True, exist_ok=True)
    report = {
        "command": "python benchmarks/value_contrast.py "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "cpu": cpu_name(),
        "tours": {"folder": str(args.tours), "steps": steps, "measured": len(picked)},
        "rows": rows,
    }
    (args.out / "value-contrast.json").write_text(json.dumps(report, indent=2) + "\n")
    with open(args.out / "value-contrast.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _plot(rows, args.out / "value-contrast.png")
    for r in rows:
        print(
            f"{r['model']:<22} {r['class']:<13} rank {r['rank']:+.2f}  best {r['best']:.2f}  "
            f"contrast {r['contrast']:+.3f} (true {r['true_contrast']:+.3f}, "
            f"others {r['others']:+.3f}, {r['places']} places)"
        )
    return 0


def _given(path: Path, steps: int) -> np.ndarray:
    """The features file at path, memory-mapped; SystemExit unless it has a row per step."""
    feats = np.load(path, mmap_mode="r")
    if feats.ndim != 5 or len(feats) != steps:
        raise SystemExit(f"error: {path} holds {feats.shape}, not ({steps}, views, 512, h, w)")
    return feats


def _values(net: Any, feats: np.ndarray, torch: Any) -> np.ndarray:
    """(N, V, C) the network's values from cached trunk features (N, V, 512, h, w)."""
    n, v = feats.shape[:2]
    out = np.empty((n, v, net.num_classes), np.float32)
    with torch.inference_mode():
        for i in range(0, n, 256):
            f = torch.from_numpy(np.asarray(feats[i : i + 256], np.float32)).flatten(0, 1)
            out[i : i + 256] = net.values(net.head(f)).reshape(-1, v, net.num_classes).numpy()
    return out


def _measures(
    own: np.ndarray,
    values: np.ndarray,
    truth: np.ndarray,
    visible: np.ndarray,
    c: int,
) -> dict[str, Any]:
    """The rank, best and contrast measures of one class (own: (N, V) its values)."""
    from sim_runner.learning.analysis.value_map import spearman

    t = truth[..., c]
    varied = np.ptp(t, axis=1) > 1e-6
    ranks = [spearman(own[i], t[i]) for i in np.where(varied)[0]]
    best = np.isclose(t[np.arange(len(t)), own.argmax(1)], t.max(1))[varied]
    share = visible[..., c]
    small, none = (share >= SMALL[0]) & (share <= SMALL[1]), share == 0
    places = np.where(small.any(1) & none.any(1))[0]
    others = [k for k in range(values.shape[-1]) if k != c]

    def diff(a: np.ndarray) -> float:
        return float(np.mean([a[i][small[i]].mean() - a[i][none[i]].mean() for i in places]))

    return {
        "rank": float(np.nanmean(ranks)),  # nan where the model's views tie
        "best": float(best.mean()),
        "contrast": diff(own),
        "true_contrast": diff(t),
        "others": diff(values[..., others].mean(-1)),
        "places": len(places),
        "steps": int(varied.sum()),
    }


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(dict.fromkeys(r["model"] for r in rows))
    classes = list(dict.fromkeys(r["class"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    width = 0.8 / (len(models) + 1)
    x = np.arange(len(classes))
    for k, m in enumerate(models):
        by = {r["class"]: r for r in rows if r["model"] == m}
        axes[0].bar(x + k * width, [by[c]["rank"] for c in classes], width, label=m)
        axes[1].bar(x + k * width, [by[c]["contrast"] for c in classes], width, label=m)
    truth = {r["class"]: r["true_contrast"] for r in rows}
    axes[1].bar(
        x + len(models) * width, [truth[c] for c in classes], width, color="k", label="true values"
    )
    axes[0].set_title("rank correlation with the true view values")
    axes[1].set_title("small target's view minus a view without it")
    for a in axes:
        a.set_xticks(x + width * len(models) / 2, classes, rotation=20)
        a.axhline(0, color="grey", lw=0.8)
        a.grid(alpha=0.3, axis="y")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
