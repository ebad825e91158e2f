"""A run folder's plots: SPL and success by difficulty, and example trajectories (Figure S5).

plot_by_difficulty draws spl_by_difficulty.png and success_by_difficulty.png from a summary,
plot_trajectories draws trajectories.png from a sample of the records (sample_episodes picks
it); sim_runner.report.write_run calls both. matplotlib is imported inside the functions that
draw, and figures are rendered with FigureCanvasAgg (no pyplot), so importing this module stays
light and changes no global matplotlib state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from client.grid import OccupancyGrid
from sim_runner.metrics import DIFFICULTIES, EpisodeRecord, MeanSE
from sim_runner.nav_env import ObjectInstance
from sim_runner.report_titles import (
    DIFFICULTY_RANGES,
    DIFFICULTY_TITLES,
    METRIC_TITLES,
    STOP_TITLES,
    class_title,
)

#: scene id -> the scene's ground-truth occupancy (for the trajectory maps).
TopDown = Callable[[str], OccupancyGrid]
#: scene id -> the scene's target objects (to mark the goal instances there).
SceneObjects = Callable[[str], Sequence[ObjectInstance]]


def _method_colours(labels: Sequence[str]) -> dict[str, Any]:
    """A stable colour per label (tab10 order, then tab20 for many methods)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(labels) <= 10 else "tab20"]
    return {m: cmap(i % cmap.N) for i, m in enumerate(labels)}


def save_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    # FigureCanvasAgg directly, not pyplot: no global backend switch, no figure registry.
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi)
    return Path(path)


# --------------------------------------------------------------------------- by difficulty


def plot_by_difficulty(
    summary: Mapping[str, Any], metric: str, path: Path, config: Mapping[str, Any] | None = None
) -> Path:
    """Grouped bars (one per method, mean ± s.e. error bars) of a metric by difficulty.

    One panel per stop mode; x: easy / medium / hard / overall; y: the metric as a fraction.
    """
    from matplotlib.figure import Figure

    stops = list(summary["stops"])
    methods = list(dict.fromkeys(m for s in stops for m in summary["stops"][s]))
    colours = _method_colours(methods)
    keys = [*DIFFICULTIES, "overall"]
    width_in = max(6.0, 2.0 + 0.55 * len(keys) * len(methods))
    fig = Figure(figsize=(width_in * len(stops), 4.8), layout="constrained")
    axes = fig.subplots(1, len(stops), squeeze=False)[0]
    for ax, stop in zip(axes, stops):
        groups = summary["stops"][stop]
        _difficulty_bars(ax, groups, methods, colours, metric, keys, multi_stop=len(stops) > 1)
        _difficulty_axes(ax, groups, metric, keys, STOP_TITLES[stop])
    _figure_legend(fig, axes)
    cfg = config or {}
    split = f", split {cfg['split']!r}" if cfg.get("split") else ""
    fig.suptitle(f"ObjectGoal {METRIC_TITLES[metric]} by episode difficulty{split}")
    return save_figure(fig, path)


def _block_stats(block: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """A metric block's statistics of one difficulty bin, or "overall"."""
    return block["overall"] if key == "overall" else block["by_difficulty"][key]


def _difficulty_bars(
    ax: Any,
    groups: Mapping[str, Any],
    methods: list[str],
    colours: dict[str, Any],
    metric: str,
    keys: list[str],
    multi_stop: bool,
) -> None:
    """One panel's bars: a group per difficulty key, a bar per method of groups (mean ± s.e.),
    value labels while they fit."""
    bar_w = 0.8 / len(methods)
    x = np.arange(len(keys))
    for i, method in enumerate(methods):
        if method not in groups:
            continue
        block = groups[method][metric]
        stats = [MeanSE.from_dict(_block_stats(block, k)) for k in keys]
        xs = x - 0.4 + bar_w * (i + 0.5)
        means = np.array([s.mean for s in stats])
        ses = np.array([0.0 if s.n == 0 else s.se for s in stats])
        ax.bar(
            xs,
            np.nan_to_num(means),
            bar_w * 0.92,
            yerr=ses,
            capsize=3,
            color=colours[method],
            edgecolor="black",
            linewidth=0.5,
            # Counts differ between stop modes, so the legend gives n only for one.
            label=method if multi_stop else f"{method} (n = {groups[method]['n']})",
        )
        for xi, s in zip(xs, stats):
            # Value labels only while they fit; "n=0" marks a bin the method never saw.
            text = "n=0" if s.n == 0 else (f"{s.mean:.2f}" if len(methods) <= 4 else None)
            if text is not None:
                y = 0.0 if s.n == 0 else s.mean + s.se
                ax.text(xi, y + 0.015, text, ha="center", va="bottom", fontsize=7)


def _difficulty_axes(
    ax: Any, groups: Mapping[str, Any], metric: str, keys: list[str], title: str
) -> None:
    """One panel's ticks (each bin with its range and largest count), labels, limits, grid."""
    n_bins = {
        k: max((_block_stats(g[metric], k)["n"] for g in groups.values()), default=0) for k in keys
    }
    ticks = [
        f"{DIFFICULTY_TITLES[k]}\n{DIFFICULTY_RANGES.get(k, 'all')}\n(n = {n_bins[k]})"
        for k in keys
    ]
    ax.set_xticks(np.arange(len(keys)), ticks)
    ax.set_ylim(0.0, 1.1)
    ax.set_yticks(np.linspace(0.0, 1.0, 6))
    ax.set_ylabel(f"{METRIC_TITLES[metric]} (fraction, mean ± s.e.)")
    ax.set_xlabel("episode difficulty (geodesic start-goal distance)")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)


def _figure_legend(fig: Any, axes: Sequence[Any]) -> None:
    """One legend below the panels, each label once (first panel's handle)."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 3), fontsize=9)


# --------------------------------------------------------------------------- trajectories


def sample_episodes(records: Sequence[EpisodeRecord], k: int) -> list[list[EpisodeRecord]]:
    """k episodes (all methods' records of each), sorted by mean SPL, spread over that order.

    Like Figure S5: the first panels show the best successes, the last the failures.
    """
    by_episode: dict[tuple[str, str], list[EpisodeRecord]] = {}
    for r in records:
        if r.path_xy:
            by_episode.setdefault((r.scene_id, r.episode_id), []).append(r)
    if not by_episode:
        return []
    ranked = sorted(
        by_episode.items(),
        key=lambda kv: (-float(np.mean([r.spl for r in kv[1]])), kv[0]),
    )
    picks = np.unique(np.linspace(0, len(ranked) - 1, min(k, len(ranked))).round().astype(int))
    return [ranked[i][1] for i in picks]


def map_image(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) grey levels: free white, obstacles dark, unknown light grey."""
    img = np.full(grid.shape, 0.78)
    img[grid.free()] = 1.0
    img[grid.occupied()] = 0.25
    return img


def _outcome_text(r: EpisodeRecord, with_method: bool) -> str:
    head = f"{r.method}: " if with_method else ""
    if r.success:
        return f"{head}success, SPL {r.spl:.2f}, {r.steps} steps"
    return f"{head}failure ({r.failure_cause}), {r.steps} steps"


@dataclass(frozen=True)
class _PathStyle:
    """How the paths are coloured: by time with one label (method, and stop mode when the
    records mix them), else by label; time_cmap is the by-time colour map."""

    label_of: Callable[[EpisodeRecord], str]
    labels: list[str]
    colours: dict[str, Any]
    time_cmap: Any

    @property
    def by_time(self) -> bool:
        return len(self.labels) == 1


def _path_style(records: Sequence[EpisodeRecord]) -> _PathStyle:
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    multi_stop = len({r.stop for r in records}) > 1
    label_of: Callable[[EpisodeRecord], str] = (
        (lambda r: f"{r.method} ({r.stop} stop)") if multi_stop else (lambda r: r.method)
    )
    labels = list(dict.fromkeys(label_of(r) for r in records))
    # plasma without its pale-yellow end, which vanishes on the white free space.
    time_cmap = ListedColormap(colormaps["plasma"](np.linspace(0.0, 0.85, 256)))
    return _PathStyle(label_of, labels, _method_colours(labels), time_cmap)


def plot_trajectories(
    records: Sequence[EpisodeRecord],
    top_down: TopDown,
    path: Path,
    sample: int = 6,
    objects: SceneObjects | None = None,
) -> Path | None:
    """Top-down maps of a sample of episodes with the executed paths (Figure S5's layout).

    Map from top_down(scene_id), drawn with origin='lower' over its world extent (metres).
    One method: the path is coloured by time (start dark, end bright); several: by method.
    Green circle: start; cross: end; blue rings: short-term goals; red squares: the target
    category's instances (when objects is given). Returns None when no record has a path.
    """
    episodes = sample_episodes(records, sample)
    if not episodes:
        return None
    style = _path_style(records)
    fig, axes, grids = _trajectory_figure(episodes, top_down)
    time_lines = None
    for ax, group in zip(axes, episodes):
        drawn = _draw_episode(ax, group, grids[group[0].scene_id], style, objects)
        time_lines = drawn if drawn is not None else time_lines
    for ax in axes[len(episodes) :]:
        ax.set_axis_off()

    handles = _trajectory_handles(style, objects is not None)
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
    if style.by_time and time_lines is not None:
        bar = fig.colorbar(time_lines, ax=axes.tolist(), shrink=0.4, pad=0.01)
        bar.set_ticks([0.0, 1.0], labels=["start", "end"])
        bar.set_label(f"{style.labels[0]}: time along the episode")
    fig.suptitle(
        "Example trajectories, sorted by SPL (best first); "
        "map: white free, dark obstacle, grey unknown",
        fontsize=11,
    )
    return save_figure(fig, path, dpi=100)


def _trajectory_figure(
    episodes: list[list[EpisodeRecord]], top_down: TopDown
) -> tuple[Any, np.ndarray, dict[str, OccupancyGrid]]:
    """The figure, its panels (flat, up to 3 per row) and the maps of the episodes' scenes."""
    from matplotlib.figure import Figure

    ncols = min(3, len(episodes))
    nrows = math.ceil(len(episodes) / ncols)
    grids: dict[str, OccupancyGrid] = {}
    for group in episodes:
        if group[0].scene_id not in grids:
            grids[group[0].scene_id] = top_down(group[0].scene_id)
    # Row height from the maps' typical aspect, so equal-aspect panels do not float in space.
    aspect = float(np.clip(np.median([g.shape[0] / g.shape[1] for g in grids.values()]), 0.5, 1.6))
    fig = Figure(figsize=(4.4 * ncols, (3.5 * aspect + 1.3) * nrows + 0.9), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    return fig, axes, grids


def _draw_episode(
    ax: Any,
    group: list[EpisodeRecord],
    grid: OccupancyGrid,
    style: _PathStyle,
    objects: SceneObjects | None,
) -> Any:
    """One panel: the map, the goal objects, every record's path, the start, the zoom and the
    title; returns the last by-time LineCollection drawn (None when there is none)."""
    first = group[0]
    (ox, oy), res = grid.origin_xy, grid.resolution_m
    h, w = grid.shape
    ax.imshow(
        map_image(grid),
        cmap="gray",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=(ox, ox + w * res, oy, oy + h * res),
        interpolation="nearest",
    )
    shown = [np.asarray(r.path_xy) for r in group]
    if objects is not None:
        targets = [o for o in objects(first.scene_id) if o.category == first.category]
        if targets:
            centres = np.array([o.center_xy for o in targets])
            ax.scatter(*centres.T, marker="s", s=70, facecolor="none", edgecolor="red", lw=2)
            shown.append(centres)
    time_lines = None
    for r in group:
        drawn = _draw_path(ax, r, style, shown)
        time_lines = drawn if drawn is not None else time_lines
    ax.plot(*first.start[:2], marker="o", ms=9, color="limegreen", mec="black", mew=1.0)
    _zoom(ax, grid, shown)

    title = [
        f"{first.scene_id} / {first.episode_id}",
        f"find {class_title(first.category).lower()} · {first.difficulty}, "
        f"{first.binned_distance_m:.1f} m from the goal",
        *(_outcome_text(r, with_method=not style.by_time) for r in group),
    ]
    colour = "black"
    if style.by_time:
        colour = "darkgreen" if first.success else "firebrick"
    ax.set_title("\n".join(title), fontsize=8, color=colour)
    return time_lines


def _draw_path(ax: Any, r: EpisodeRecord, style: _PathStyle, shown: list[np.ndarray]) -> Any:
    """One record's path, end cross and short-term goals (appended to shown); the path's
    LineCollection when it is coloured by time, else None."""
    from matplotlib.collections import LineCollection

    xy = np.asarray(r.path_xy)
    time_lines = None
    if style.by_time and len(xy) >= 2:
        segs = np.stack([xy[:-1], xy[1:]], axis=1)
        time_lines = LineCollection(segs, cmap=style.time_cmap, linewidths=2.2)
        time_lines.set_array(np.linspace(0.0, 1.0, len(segs)))
        time_lines.set_clim(0.0, 1.0)
        ax.add_collection(time_lines)
    else:
        # Earlier methods drawn wider so a shared stretch of path shows both colours.
        lw = max(1.2, 3.0 - 0.7 * style.labels.index(style.label_of(r)))
        ax.plot(*xy.T, color=style.colours[style.label_of(r)], lw=lw, alpha=0.9)
    end_colour = "black" if style.by_time else style.colours[style.label_of(r)]
    ax.plot(*xy[-1], marker="X", ms=9, color=end_colour, mec="white", mew=0.8)
    if r.goals_xy:
        g = np.asarray(r.goals_xy)
        # S5 draws them blue; with several methods each ring takes its path's colour.
        ring = "tab:blue" if style.by_time else style.colours[style.label_of(r)]
        ax.scatter(*g.T, s=30, facecolor="none", edgecolor=ring, lw=1.2)
        shown.append(g)
    return time_lines


def _zoom(ax: Any, grid: OccupancyGrid, shown: list[np.ndarray]) -> None:
    """Zoom on the house: known cells plus everything drawn, with a margin; equal aspect."""
    (ox, oy), res = grid.origin_xy, grid.resolution_m
    rows, cols = np.nonzero(~grid.unknown())
    if rows.size:
        corners = np.array(
            [
                [ox + cols.min() * res, oy + rows.min() * res],
                [ox + (cols.max() + 1) * res, oy + (rows.max() + 1) * res],
            ]
        )
        shown.append(corners)
    pts = np.concatenate(shown)
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.tick_params(labelsize=7)


def _trajectory_handles(style: _PathStyle, with_objects: bool) -> list[Any]:
    """The legend's markers (start, end, short-term goal, goal object) and the method lines."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="", marker="o", ms=8, color="limegreen", mec="black", label="start"),
        Line2D([], [], ls="", marker="X", ms=8, color="black", label="end"),
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            ms=6,
            mfc="none",
            mec="tab:blue" if style.by_time else "grey",
            label="short-term goal",
        ),
    ]
    if with_objects:
        handles.append(
            Line2D(
                [], [], ls="", marker="s", ms=8, mfc="none", mec="red", mew=2, label="goal object"
            )
        )
    if not style.by_time:
        handles += [Line2D([], [], color=style.colours[m], lw=2, label=m) for m in style.labels]
    return handles
