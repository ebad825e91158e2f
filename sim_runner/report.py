"""A run folder's reports: episode logs, summary, the paper's tables (S2-S5) and plots.

write_run() writes, into one folder: episodes.jsonl, episodes.csv, summary.json, tables.md,
spl_by_difficulty.png, success_by_difficulty.png and (given top-down maps) trajectories.png.
matplotlib is imported inside the plotting functions so importing this module stays light.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from client.grid import OccupancyGrid
from service.categories import CATEGORIES
from sim_runner.env import ObjectInstance
from sim_runner.metrics import DIFFICULTIES, METRICS, EpisodeRecord, MeanSE, summarise

EPISODES_JSONL = "episodes.jsonl"
EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"
TABLES_MD = "tables.md"
SPL_PNG = "spl_by_difficulty.png"
SUCCESS_PNG = "success_by_difficulty.png"
TRAJECTORIES_PNG = "trajectories.png"

STOP_TITLES = {
    "oracle": "Oracle Stop",
    "policy": "Policy Stop",
    "none": "No stop (calibration runs)",
}
METRIC_TITLES = {"spl": "SPL", "success": "Success rate"}
DIFFICULTY_TITLES = {"easy": "Easy", "medium": "Medium", "hard": "Hard", "overall": "Overall"}
DIFFICULTY_RANGES = {"easy": "≤ 3 m", "medium": "3–5 m", "hard": "5–15 m"}
CLASS_TITLES = {c: c.replace("_", " ").title() for c in CATEGORIES}
DIFFICULTY_NOTE = (
    "Difficulty by l, the start's geodesic distance to the goal: "
    "easy l ≤ 3 m, medium 3 < l ≤ 5 m, hard 5 < l ≤ 15 m. Cells: mean ± standard error."
)
#: One letter per action for the CSV's compact action string.
ACTION_CODES = {"move_forward": "F", "turn_left": "L", "turn_right": "R", "stop": "S"}

CSV_COLUMNS = (
    "episode_id",
    "scene_id",
    "method",
    "stop",
    "category",
    "difficulty",
    "shortest_m",
    "success",
    "spl",
    "travelled_m",
    "steps",
    "final_distance_m",
    "outcome",
    "failure_cause",
    "start_x",
    "start_y",
    "start_heading_rad",
    "n_goals",
    "actions",
)

TopDown = Callable[[str], OccupancyGrid]
SceneObjects = Callable[[str], Sequence[ObjectInstance]]


# --------------------------------------------------------------------------- files


def write_run(
    run_dir: Path,
    records: Sequence[EpisodeRecord],
    config: dict,
    top_down: TopDown | None = None,
    sample_trajectories: int = 6,
    *,
    objects: SceneObjects | None = None,
) -> dict[str, Path]:
    """Write a run's episodes, summary, tables and plots into run_dir; returns name -> path.

    config: the run's settings (JSON-able; split, stop, server...), copied into summary.json
    and used for the tables' titles. top_down(scene_id): the scene's ground-truth occupancy for
    trajectories.png (skipped when None); objects(scene_id): its target objects, to mark the
    goal instances there. Data files are written before plots, so a plotting failure never
    loses the numbers.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    summary = summarise(records)
    out: dict[str, Path] = {}

    out[EPISODES_JSONL] = write_jsonl(run_dir / EPISODES_JSONL, records)
    out[EPISODES_CSV] = write_csv(run_dir / EPISODES_CSV, records)

    full = {**summary, "config": config, "counts": _counts(records)}
    path = run_dir / SUMMARY_JSON
    # allow_nan=False: summarise() already writes None for empty groups; fail loudly otherwise.
    path.write_text(json.dumps(full, indent=2, allow_nan=False, default=str) + "\n", "utf-8")
    out[SUMMARY_JSON] = path

    path = run_dir / TABLES_MD
    path.write_text(format_markdown(summary, config), "utf-8")
    out[TABLES_MD] = path

    if records:
        for metric, name in (("spl", SPL_PNG), ("success", SUCCESS_PNG)):
            out[name] = plot_by_difficulty(summary, metric, run_dir / name, config)
        if top_down is not None and sample_trajectories > 0:
            path = plot_trajectories(
                records, top_down, run_dir / TRAJECTORIES_PNG, sample_trajectories, objects
            )
            if path is not None:
                out[TRAJECTORIES_PNG] = path
    return out


def write_jsonl(path: Path, records: Sequence[EpisodeRecord]) -> Path:
    """One EpisodeRecord.to_dict() per line (an unreachable final distance is `Infinity`)."""
    with Path(path).open("w", encoding="utf-8") as f:
        for r in records:
            f.write(json.dumps(r.to_dict(), ensure_ascii=False) + "\n")
    return Path(path)


def read_jsonl(path: Path) -> list[EpisodeRecord]:
    """The records of an episodes.jsonl, in file order."""
    with Path(path).open(encoding="utf-8") as f:
        return [EpisodeRecord.from_dict(json.loads(line)) for line in f if line.strip()]


def compact_actions(actions: Sequence[str]) -> str:
    """Actions as one letter each (F forward, L left, R right, S stop); others as [name]."""
    return "".join(ACTION_CODES.get(a, f"[{a}]") for a in actions)


def write_csv(path: Path, records: Sequence[EpisodeRecord]) -> Path:
    """Flat table, one row per episode; success as 1/0, timings as time_<stage>_s columns."""
    stages = sorted({k for r in records for k in r.timings_s})
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow([*CSV_COLUMNS, *(f"time_{s}_s" for s in stages)])
        for r in records:
            writer.writerow(
                [
                    r.episode_id,
                    r.scene_id,
                    r.method,
                    r.stop,
                    r.category,
                    r.difficulty,
                    r.shortest_m,
                    int(r.success),
                    r.spl,
                    r.travelled_m,
                    r.steps,
                    r.final_distance_m,
                    r.outcome,
                    r.failure_cause or "",
                    *r.start,
                    len(r.goals_xy),
                    compact_actions(r.actions),
                    *(r.timings_s.get(s, "") for s in stages),
                ]
            )
    return Path(path)


def _counts(records: Sequence[EpisodeRecord]) -> dict[str, Any]:
    """Episode counts for summary.json: records, distinct episodes, scenes, bins, outcomes."""
    unique = {(r.scene_id, r.episode_id): r for r in records}
    return {
        "records": len(records),
        "episodes": len(unique),
        "scenes": len({r.scene_id for r in records}),
        "by_difficulty": {d: sum(r.difficulty == d for r in unique.values()) for d in DIFFICULTIES},
        "by_class": {c: sum(r.category == c for r in unique.values()) for c in CATEGORIES},
        "outcomes": dict(Counter(r.failure_cause or "success" for r in records).most_common()),
    }


# --------------------------------------------------------------------------- tables

# A table is (title, header, rows); the first column is text, the others are right-aligned.
Table = tuple[str, list[str], list[list[str]]]


def _cell(stats: Mapping[str, Any]) -> str:
    return str(MeanSE.from_dict(stats))


def _episode_line(methods: Mapping[str, Any]) -> str:
    """The episode-count line of a section title: per-bin counts, or per method when they differ."""
    per_bin = {
        m: tuple(g["spl"]["by_difficulty"][d]["n"] for d in DIFFICULTIES)
        for m, g in methods.items()
    }
    n_methods = f"{len(methods)} method{'s' if len(methods) != 1 else ''}"
    if len(set(per_bin.values())) == 1:
        bins = next(iter(per_bin.values()))
        split = ", ".join(f"{d} {k}" for d, k in zip(DIFFICULTIES, bins, strict=True))
        return f"{n_methods}, {sum(bins)} episodes each ({split})"
    return f"{n_methods}; episodes: " + ", ".join(f"{m} {g['n']}" for m, g in methods.items())


def _tables(summary: Mapping[str, Any]) -> list[tuple[str, list[Table]]]:
    """Sections (one per stop mode) of the S2-S5 tables plus failure causes and timings."""
    sections = []
    for stop, methods in summary["stops"].items():
        tables: list[Table] = []
        for axis in ("difficulty", "class"):
            keys = [*DIFFICULTIES, "overall"] if axis == "difficulty" else list(CATEGORIES)
            titles = DIFFICULTY_TITLES if axis == "difficulty" else CLASS_TITLES
            for metric in METRICS:
                header = ["Method", "Episodes", *(titles[k] for k in keys)]
                rows = []
                for method, g in methods.items():
                    block = g[metric]
                    cells = [
                        _cell(block["overall"] if k == "overall" else block[f"by_{axis}"][k])
                        for k in keys
                    ]
                    rows.append([method, str(g["n"]), *cells])
                tables.append((f"{METRIC_TITLES[metric]} by {axis}", header, rows))

        causes = sorted({c for g in methods.values() for c in g["failure_causes"]})
        if causes:
            rows = [
                [m, str(g["n"]), *(str(g["failure_causes"].get(c, 0)) for c in causes)]
                for m, g in methods.items()
            ]
            tables.append(("Failure causes (episodes)", ["Method", "Episodes", *causes], rows))

        stages = sorted({s for g in methods.values() for s in g["mean_timings_s"]})
        header = ["Method", "Steps", "Travelled (m)", *(f"{s} time (s)" for s in stages)]
        rows = [
            [
                m,
                f"{g['mean_steps']:.1f}",
                f"{g['mean_travelled_m']:.2f}",
                *(f"{g['mean_timings_s'].get(s, 0.0):.2f}" for s in stages),
            ]
            for m, g in methods.items()
        ]
        tables.append(("Mean per episode", header, rows))
        sections.append((f"{STOP_TITLES[stop]}: {_episode_line(methods)}", tables))
    return sections


def _run_title(summary: Mapping[str, Any], config: Mapping[str, Any] | None) -> str:
    cfg = config if config is not None else summary.get("config") or {}
    split = cfg.get("split")
    where = f" in split {split!r}" if split else ""
    return f"ObjectGoal results{where} ({summary['n_episodes']} episode records)"


def format_markdown(summary: Mapping[str, Any], config: Mapping[str, Any] | None = None) -> str:
    """tables.md: the S2-S5 tables of a summary as markdown, one section per stop mode."""
    lines = [f"# {_run_title(summary, config)}", "", DIFFICULTY_NOTE, ""]
    if not summary["stops"]:
        lines += ["No episodes.", ""]
    for section_title, tables in _tables(summary):
        lines += [f"## {section_title}", ""]
        for title, header, rows in tables:
            lines += [f"### {title}", ""]
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + "|".join([":---", *(["---:"] * (len(header) - 1))]) + "|")
            lines += ["| " + " | ".join(row) + " |" for row in rows]
            lines.append("")
    return "\n".join(lines)


def format_tables(summary: Mapping[str, Any], config: Mapping[str, Any] | None = None) -> str:
    """The terminal's fixed-width tables (same layout as tables.md) for a summarise() result.

    Also accepts a summary.json dict; config (split...) defaults to its "config" entry.
    """
    lines = [_run_title(summary, config), DIFFICULTY_NOTE, ""]
    if not summary["stops"]:
        lines += ["No episodes.", ""]
    for section_title, tables in _tables(summary):
        lines += [f"== {section_title} ==", ""]
        for title, header, rows in tables:
            widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

            def fmt(row: list[str], widths: list[int] = widths) -> str:
                cells = [row[0].ljust(widths[0])]
                cells += [c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True)]
                return "  ".join(cells).rstrip()

            lines += [title, fmt(header), "  ".join("-" * w for w in widths)]
            lines += [fmt(row) for row in rows]
            lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots


def _method_colours(labels: Sequence[str]) -> dict[str, Any]:
    """A stable colour per label (tab10 order, then tab20 for many methods)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(labels) <= 10 else "tab20"]
    return {m: cmap(i % cmap.N) for i, m in enumerate(labels)}


def _save(fig: Any, path: Path, dpi: int = 110) -> Path:
    # FigureCanvasAgg directly, not pyplot: no global backend switch, no figure registry.
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi)
    return Path(path)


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
    bar_w = 0.8 / len(methods)
    for ax, stop in zip(axes, stops, strict=True):
        groups = summary["stops"][stop]
        x = np.arange(len(keys))
        for i, method in enumerate(methods):
            if method not in groups:
                continue
            block = groups[method][metric]
            stats = [
                MeanSE.from_dict(block["overall"] if k == "overall" else block["by_difficulty"][k])
                for k in keys
            ]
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
                label=method if len(stops) > 1 else f"{method} (n = {groups[method]['n']})",
            )
            for xi, s in zip(xs, stats, strict=True):
                # Value labels only while they fit; "n=0" marks a bin the method never saw.
                text = "n=0" if s.n == 0 else (f"{s.mean:.2f}" if len(methods) <= 4 else None)
                if text is not None:
                    y = 0.0 if s.n == 0 else s.mean + s.se
                    ax.text(xi, y + 0.015, text, ha="center", va="bottom", fontsize=7)
        n_bins = {
            k: max(
                (
                    g[metric]["overall"]["n"]
                    if k == "overall"
                    else g[metric]["by_difficulty"][k]["n"]
                    for g in groups.values()
                ),
                default=0,
            )
            for k in keys
        }
        ticks = [
            f"{DIFFICULTY_TITLES[k]}\n{DIFFICULTY_RANGES.get(k, 'all')}\n(n = {n_bins[k]})"
            for k in keys
        ]
        ax.set_xticks(x, ticks)
        ax.set_ylim(0.0, 1.1)
        ax.set_yticks(np.linspace(0.0, 1.0, 6))
        ax.set_ylabel(f"{METRIC_TITLES[metric]} (fraction, mean ± s.e.)")
        ax.set_xlabel("episode difficulty (geodesic start-goal distance)")
        ax.set_title(STOP_TITLES[stop])
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 3), fontsize=9)
    cfg = config or {}
    split = f", split {cfg['split']!r}" if cfg.get("split") else ""
    fig.suptitle(f"ObjectGoal {METRIC_TITLES[metric]} by episode difficulty{split}")
    return _save(fig, path)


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


def _map_image(grid: OccupancyGrid) -> np.ndarray:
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
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    episodes = sample_episodes(records, sample)
    if not episodes:
        return None
    multi_stop = len({r.stop for r in records}) > 1
    label_of: Callable[[EpisodeRecord], str] = (
        (lambda r: f"{r.method} ({r.stop} stop)") if multi_stop else (lambda r: r.method)
    )
    labels = list(dict.fromkeys(label_of(r) for r in records))
    by_time = len(labels) == 1
    colours = _method_colours(labels)
    # plasma without its pale-yellow end, which vanishes on the white free space.
    time_cmap = ListedColormap(colormaps["plasma"](np.linspace(0.0, 0.85, 256)))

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
    time_lines = None
    for ax, group in zip(axes, episodes, strict=False):
        first = group[0]
        grid = grids[first.scene_id]
        (ox, oy), res = grid.origin_xy, grid.resolution_m
        h, w = grid.shape
        ax.imshow(
            _map_image(grid),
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
        for r in group:
            xy = np.asarray(r.path_xy)
            if by_time and len(xy) >= 2:
                segs = np.stack([xy[:-1], xy[1:]], axis=1)
                time_lines = LineCollection(segs, cmap=time_cmap, linewidths=2.2)
                time_lines.set_array(np.linspace(0.0, 1.0, len(segs)))
                time_lines.set_clim(0.0, 1.0)
                ax.add_collection(time_lines)
            else:
                # Earlier methods drawn wider so a shared stretch of path shows both colours.
                lw = max(1.2, 3.0 - 0.7 * labels.index(label_of(r)))
                ax.plot(*xy.T, color=colours[label_of(r)], lw=lw, alpha=0.9)
            end_colour = "black" if by_time else colours[label_of(r)]
            ax.plot(*xy[-1], marker="X", ms=9, color=end_colour, mec="white", mew=0.8)
            if r.goals_xy:
                g = np.asarray(r.goals_xy)
                # S5 draws them blue; with several methods each ring takes its path's colour.
                ring = "tab:blue" if by_time else colours[label_of(r)]
                ax.scatter(*g.T, s=30, facecolor="none", edgecolor=ring, lw=1.2)
                shown.append(g)
        ax.plot(*first.start[:2], marker="o", ms=9, color="limegreen", mec="black", mew=1.0)

        # Zoom on the house: known cells plus everything drawn, with a margin.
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

        lines = [
            f"{first.scene_id} / {first.episode_id}",
            f"find {CLASS_TITLES[first.category].lower()} · {first.difficulty}, "
            f"l = {first.shortest_m:.1f} m",
            *(_outcome_text(r, with_method=not by_time) for r in group),
        ]
        colour = "black"
        if by_time:
            colour = "darkgreen" if first.success else "firebrick"
        ax.set_title("\n".join(lines), fontsize=8, color=colour)
    for ax in axes[len(episodes) :]:
        ax.set_axis_off()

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
            mec="tab:blue" if by_time else "grey",
            label="short-term goal",
        ),
    ]
    if objects is not None:
        handles.append(
            Line2D(
                [], [], ls="", marker="s", ms=8, mfc="none", mec="red", mew=2, label="goal object"
            )
        )
    if not by_time:
        handles += [Line2D([], [], color=colours[m], lw=2, label=m) for m in labels]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
    if by_time and time_lines is not None:
        bar = fig.colorbar(time_lines, ax=axes.tolist(), shrink=0.4, pad=0.01)
        bar.set_ticks([0.0, 1.0], labels=["start", "end"])
        bar.set_label(f"{labels[0]}: time along the episode")
    fig.suptitle(
        "Example trajectories, sorted by SPL (best first); "
        "map: white free, dark obstacle, grey unknown",
        fontsize=11,
    )
    return _save(fig, path, dpi=100)
