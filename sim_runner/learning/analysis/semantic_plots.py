"""The semantic checks' pictures: per-class effects with their intervals, and a contact sheet.

effects_plot draws effects.png from a summary (sim_runner.learning.analysis.semantic_checks);
contact_sheet draws the images it is given in a grid (the checks give a few views as they are,
without their target, with the paint swapped and stripped to their target), for a person to
look at. matplotlib is imported inside the functions (rendered with FigureCanvasAgg, no
pyplot).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.report_plots import save_figure

_BARS = (
    ("object_target", "object: target head"),
    ("object_others", "object: other heads"),
    ("object_specific", "object: target - others"),
    ("paint_target", "paint: |target head|"),
    ("contents_target", "contents: target head"),
)


def effects_plot(summary: dict[str, Any], path: Path) -> Path:
    """Grouped bars per class and overall: the object effects and the paint effect, 95%
    house-resampled intervals as error bars; the verdict as the title."""
    from matplotlib.figure import Figure

    groups = [("overall", summary["overall"])] + [
        (c, summary["by_category"][c]) for c in CATEGORIES
    ]
    fig = Figure(figsize=(9.5, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / len(_BARS)
    for k, (key, label) in enumerate(_BARS):
        xs, means, errs = [], [], [[], []]
        for g, (_, block) in enumerate(groups):
            e = block.get(key)
            if e is None:
                continue
            xs.append(g + (k - (len(_BARS) - 1) / 2) * width)
            means.append(e["mean"])
            errs[0].append(e["mean"] - e["lo"])
            errs[1].append(e["hi"] - e["mean"])
        ax.bar(xs, means, width, yerr=np.array(errs), capsize=2, label=label)
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([f"{name}\n({b.get('views', 0)} views)" for name, b in groups])
    ax.set_ylabel("change of the value")
    ax.legend(fontsize=8, loc="upper left")
    settings = summary.get("settings", {})
    where = f"{settings.get('world', 'classic')} world, look noise {settings.get('look_noise')}"
    title = f"{where}: {summary.get('verdict', '')}"
    ax.set_title(textwrap.fill(title, 120), fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def contact_sheet(rows: Sequence[Sequence[tuple[np.ndarray, str]]], path: Path) -> Path:
    """A grid of images, one row per view and one column per variant, each with its title."""
    from matplotlib.figure import Figure

    cols = max((len(r) for r in rows), default=1)
    fig = Figure(figsize=(3 * cols, 3.1 * max(1, len(rows))))
    for r, row in enumerate(rows):
        for c, (image, title) in enumerate(row):
            ax = fig.add_subplot(len(rows), cols, r * cols + c + 1)
            ax.imshow(image)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
