"""The semantic checks of models whose values have other scales, on one footing.

A Monte Carlo return is near 0 for most views and above 1 for some; a Q-value sits near 0.7.
Their raw object and paint effects do not compare. This reads the per-view CSVs that
``semantic-checks`` (and ``train``'s own checks) write, summarises them again with the project's
own ``summarise``, and reports the class-specific object effect and the paint effect in units
of each head's spread over the checked views (``object_specific_sd``, ``paint_target_sd``), with
the raw figures beside them; the intervals resample houses, as the checks' own do.

    python benchmarks/semantic_spread.py runs/train-a/semantic-checks/views.csv \\
        runs/train-b/semantic-checks/views.csv --names a b --out benchmarks/results/x
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

FIGURES = ("object_specific", "paint_target", "object_specific_sd", "paint_target_sd")


def read_views(path: Path) -> tuple[list[Any], np.ndarray]:
    """(views, values (n, variants, classes)) of a semantic checks' views.csv."""
    from client.vocabulary import CATEGORIES
    from sim_runner.learning.analysis.semantic_checks import VARIANTS, View

    views, values = [], []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            views.append(
                View(
                    scene_id=row["scene_id"],
                    x=float(row["x"]),
                    y=float(row["y"]),
                    heading_rad=float(np.radians(float(row["heading_deg"]))),
                    category=row["category"],
                    object_ids=(),
                    share=float(row["share"]),
                )
            )
            values.append([[float(row[f"{v}_{c}"]) for c in CATEGORIES] for v in VARIANTS])
    return views, np.asarray(values, np.float64)


def spread_summary(path: Path, resamples: int) -> dict[str, Any]:
    """The checks summarised again: overall and per class, FIGURES with their intervals."""
    from sim_runner.learning.analysis.semantic_checks import summarise

    views, values = read_views(path)
    summary = summarise(views, values, resamples=resamples)

    def keep(block: dict[str, Any]) -> dict[str, Any]:
        return {k: block[k] for k in ("views", "houses", *FIGURES) if k in block}

    return {
        "views_csv": str(path),
        "overall": keep(summary["overall"]),
        "by_category": {c: keep(b) for c, b in summary["by_category"].items()},
    }


def _cell(e: dict[str, float]) -> str:
    return f"{e['mean']:+.3f} [{e['lo']:+.3f}, {e['hi']:+.3f}]"


def plot(rows: dict[str, dict[str, Any]], path: Path) -> None:
    """Class-specific object effect and paint effect, in spread units, one bar pair per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rows)
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(names)), 4))
    for k, (fig_name, colour) in enumerate(
        (("object_specific_sd", "tab:green"), ("paint_target_sd", "tab:grey"))
    ):
        e = [rows[n]["overall"][fig_name] for n in names]
        x = np.arange(len(names)) + (k - 0.5) * 0.38
        mean = np.array([v["mean"] for v in e])
        err = np.array([[v["mean"] - v["lo"] for v in e], [v["hi"] - v["mean"] for v in e]])
        label = "object (class-specific)" if k == 0 else "paint"
        ax.bar(x, mean, width=0.36, yerr=err, color=colour, label=label, capsize=3)
    ax.axhline(0, color="black", linewidth=0.8)
    ax.set_xticks(np.arange(len(names)), names, rotation=20, ha="right")
    ax.set_ylabel("effect, in the head's spread over the views")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("views", type=Path, nargs="+", help="semantic checks' views.csv files")
    p.add_argument("--names", nargs="+", help="a name per file (default: its model folder)")
    p.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples")
    p.add_argument("--out", type=Path, help="folder of semantic-spread.json, .csv and .png")
    args = p.parse_args(argv)
    names = args.names or [v.parent.parent.name for v in args.views]
    if len(names) != len(args.views) or len(set(names)) != len(names):
        p.error("--names needs one distinct name per views.csv")
    missing = [str(v) for v in args.views if not v.is_file()]
    if missing:
        p.error(f"no such file: {', '.join(missing)}")
    rows = {n: spread_summary(v, args.resamples) for n, v in zip(names, args.views, strict=True)}
    print("| model | views | class-specific | paint | class-specific (spread) | paint (spread) |")
    print("|---|---|---|---|---|---|")
    for name, row in rows.items():
        o = row["overall"]
        cells = " | ".join(_cell(o[f]) for f in FIGURES)
        print(f"| {name} | {o['views']} | {cells} |")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        record = {"command": " ".join(["python", *sys.argv]), "models": rows}
        (args.out / "semantic-spread.json").write_text(json.dumps(record, indent=2) + "\n")
        with (args.out / "semantic-spread.csv").open("w", newline="") as f:
            w = csv.writer(f)
            stats = ("mean", "lo", "hi")
            w.writerow(["model", "class", "views", *[f"{f}_{s}" for f in FIGURES for s in stats]])
            for name, row in rows.items():
                for cls, block in [("all", row["overall"]), *row["by_category"].items()]:
                    vals = [block[f][k] if f in block else "" for f in FIGURES for k in stats]
                    w.writerow([name, cls, block["views"], *vals])
        plot(rows, args.out / "semantic-spread.png")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
