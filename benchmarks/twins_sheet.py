"""A contact sheet of tours and their repainted twins: the same steps in each paint.

Each row is one step of the tours (steps spread evenly over the dataset, one per house as far
as they go); its first image is the tours' view, then the same view in each twin set given
(``tours --world-control paint-swap [--paint-draw K]``). The furniture, the pose and the
detections are the same across a row; only the walls and floors change.

    python benchmarks/twins_sheet.py data/tours-s data/tours-s-twins data/tours-s-twins1 \\
        --rows 6 --out benchmarks/results/x/twins-contact-sheet.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def sheet_steps(steps: int, rows: int) -> np.ndarray:
    """rows step indices spread evenly over steps (first and last included when rows > 1)."""
    if steps <= 0 or rows <= 0:
        raise ValueError(f"need steps and rows above zero, got {steps} and {rows}")
    return np.unique(np.linspace(0, steps - 1, num=min(rows, steps)).round().astype(np.int64))


def draw_sheet(datasets: list[Path], rows: int, view: int, out: Path) -> Path:
    """Draw the sheet of the tours datasets[0] and its twins datasets[1:] (view: which view of
    each panorama, 0 the front) into out (PNG); the twins must hold the tours' steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim_runner.learning.tours.data import load_tours
    from sim_runner.learning.training.twins import check_twins

    tours = load_tours(datasets[0])
    twins = [load_tours(d) for d in datasets[1:]]
    draws = [check_twins(tours, t)["paint_draw"] for t in twins]
    steps = sheet_steps(len(tours), rows)
    columns = [tours, *twins]
    titles = ["the tours", *(f"twins, paint draw {d}" for d in draws)]
    fig, axes = plt.subplots(
        len(steps), len(columns), figsize=(2.2 * len(columns), 2.2 * len(steps)), squeeze=False
    )
    for c, data in enumerate(columns):
        images = data.rgb(steps)[:, view]
        for r, step in enumerate(steps):
            ax = axes[r][c]
            ax.imshow(images[r])
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(f"step {int(step)}", fontsize=8)
    fig.suptitle("The same steps in each paint: furniture and poses kept, walls and floors new")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse the options, draw the sheet, print its path."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tours", type=Path, help="the tours dataset (tours --out)")
    parser.add_argument("twins", type=Path, nargs="+", help="its repainted twin sets")
    parser.add_argument("--rows", type=int, default=6, help="steps shown (default: 6)")
    parser.add_argument("--view", type=int, default=0, help="which view (default: 0, the front)")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    try:
        print(draw_sheet([args.tours, *args.twins], args.rows, args.view, args.out))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
