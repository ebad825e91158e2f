"""A run folder's reports: episode logs, summary, the paper's tables (S2-S5) and plots.

write_run() writes, into one folder: episodes.jsonl, episodes.csv, summary.json, tables.md,
spl_by_difficulty.png, success_by_difficulty.png and (given top-down maps) trajectories.png.
This module holds the file names, the data writers and the tables (markdown and terminal);
the titles both the tables and the plots print are in sim_runner.report_titles. The plots live
in sim_runner.report_plots, which imports matplotlib only inside its drawing functions, so
importing this module stays light.
"""

from __future__ import annotations

import csv
import gzip
import importlib.util
import io
import json
import sys
import textwrap
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from client.grid import OccupancyGrid
from sim_runner.metrics import (
    DIFFICULTIES,
    METRICS,
    EpisodeRecord,
    MeanSE,
    summarise,
)
from sim_runner.nav_env import NavEnv
from sim_runner.protocol_metrics import protocol_section
from sim_runner.report_plots import SceneObjects, TopDown, plot_by_difficulty, plot_trajectories
from sim_runner.report_terminal import GAP, WIDTH, fit_columns
from sim_runner.report_titles import DIFFICULTY_TITLES, METRIC_TITLES, STOP_TITLES, class_title

EPISODES_JSONL = "episodes.jsonl"
EPISODES_CSV = "episodes.csv"
SUMMARY_JSON = "summary.json"
TABLES_MD = "tables.md"
SPL_PNG = "spl_by_difficulty.png"
SUCCESS_PNG = "success_by_difficulty.png"
TRAJECTORIES_PNG = "trajectories.png"

DIFFICULTY_NOTE = (
    "Difficulty by d, the start's geodesic distance to the goal: easy d ≤ 3 m, medium "
    "3 < d ≤ 5 m, hard 5 < d ≤ 15 m. SPL's l is the geodesic distance to the success region "
    "(the points from which success holds). Cells: mean ± standard error (— for one "
    "episode, which gives none)."
)
LEGACY_L_NOTE = (
    "Some of these records come from runs that measured SPL's l to the goal itself, not to "
    "the success region: their SPL is not comparable with the others'."
)
#: One letter per action for the CSV's compact action string.
ACTION_CODES = {"move_forward": "F", "turn_left": "L", "turn_right": "R", "stop": "S"}
ACTION_NAMES = {code: name for name, code in ACTION_CODES.items()}

CSV_COLUMNS = (
    "episode_id",
    "scene_id",
    "method",
    "stop",
    "category",
    "difficulty",
    "goal_distance_m",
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
    summary = summarise(records, config.get("classes"))
    out: dict[str, Path] = {}

    out[EPISODES_JSONL] = write_jsonl(run_dir / EPISODES_JSONL, records)
    out[EPISODES_CSV] = write_csv(run_dir / EPISODES_CSV, records)

    full = {**summary, "config": config, "counts": _counts(records, summary["categories"])}
    path = run_dir / SUMMARY_JSON
    # allow_nan=False: summarise() already writes None for empty groups; fail loudly otherwise.
    path.write_text(json.dumps(full, indent=2, allow_nan=False, default=str) + "\n", "utf-8")
    out[SUMMARY_JSON] = path

    path = run_dir / TABLES_MD
    path.write_text(format_markdown(summary, config), "utf-8")
    out[TABLES_MD] = path

    if records and importlib.util.find_spec("matplotlib") is None:
        # The harness also runs in a simulator's own environment, which may lack it.
        print(
            f"note: matplotlib is not installed here: {run_dir} has the tables and records, "
            "no plots (pip install matplotlib, or run `python -m sim_runner report` on the "
            "folder where it is)",
            file=sys.stderr,
        )
    elif records:
        for metric, name in (("spl", SPL_PNG), ("success", SUCCESS_PNG)):
            out[name] = plot_by_difficulty(summary, metric, run_dir / name, config)
        if top_down is not None and sample_trajectories > 0:
            path = plot_trajectories(
                records, top_down, run_dir / TRAJECTORIES_PNG, sample_trajectories, objects
            )
            if path is not None:
                out[TRAJECTORIES_PNG] = path
    return out


def scene_top_down(env: NavEnv) -> TopDown:
    """write_run's top_down from a simulator: a scene's ground-truth occupancy, the scene
    loaded into env first."""

    def top_down(scene_id: str) -> OccupancyGrid:
        env.load(scene_id)
        return env.top_down_map()

    return top_down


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


def read_csv(path: Path) -> list[EpisodeRecord]:
    """The records of an episodes.csv (or .csv.gz), as write_csv wrote them.

    The CSV keeps every field but the path, the goals' positions and the reasoning steps, so
    its records serve the tables and the paired comparisons, not the trajectory maps. An empty
    goal_distance_m (or none: a CSV of the earlier protocol) loads as a legacy record.
    """
    path = Path(path)
    raw = path.read_bytes()
    text = gzip.decompress(raw).decode("utf-8") if raw[:2] == b"\x1f\x8b" else raw.decode()
    records = []
    for n, row in enumerate(csv.DictReader(io.StringIO(text, newline="")), start=2):
        try:
            goal = row.get("goal_distance_m") or None
            cause = row["failure_cause"] or None
            records.append(
                EpisodeRecord(
                    episode_id=row["episode_id"],
                    scene_id=row["scene_id"],
                    category=row["category"],
                    method=row["method"],
                    stop=row["stop"],
                    start=(
                        float(row["start_x"]),
                        float(row["start_y"]),
                        float(row["start_heading_rad"]),
                    ),
                    shortest_m=float(row["shortest_m"]),
                    difficulty=row["difficulty"],
                    success=row["success"] == "1",
                    spl=float(row["spl"]),
                    travelled_m=float(row["travelled_m"]),
                    steps=int(row["steps"]),
                    final_distance_m=float(row["final_distance_m"]),
                    outcome=row["outcome"],
                    failure_cause=cause,
                    actions=expand_actions(row["actions"]),
                    path_xy=[],
                    timings_s={
                        k[len("time_") : -len("_s")]: float(v)
                        for k, v in row.items()
                        if k.startswith("time_") and k.endswith("_s") and v
                    },
                    goal_distance_m=None if goal is None else float(goal),
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}, line {n}: not an episode record ({exc})") from None
    return records


def read_records(run: Path) -> list[EpisodeRecord]:
    """A run folder's records: episodes.jsonl, else episodes.csv or episodes.csv.gz.

    Shipped results keep only the compressed CSV; this reads them as a run folder.
    """
    run = Path(run)
    if (run / EPISODES_JSONL).is_file():
        try:
            return read_jsonl(run / EPISODES_JSONL)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(
                f"{run / EPISODES_JSONL}: not a readable episodes file ({exc})"
            ) from None
    for name in (EPISODES_CSV, EPISODES_CSV + ".gz"):
        if (run / name).is_file():
            return read_csv(run / name)
    raise FileNotFoundError(
        f"{run}: no {EPISODES_JSONL}, {EPISODES_CSV} or {EPISODES_CSV}.gz (is it a run folder?)"
    )


def merge_runs(
    runs: Sequence[Path], methods: Sequence[str] | None = None
) -> tuple[list[EpisodeRecord], list[dict[str, Any]]]:
    """The records of several run folders, as one run (e.g. one folder per method, or one
    test set evaluated in parts), with each folder's config. methods: keep only their
    records. ValueError when two folders hold the same episode of the same method under the
    same stop (it would count twice), or when a kept method is in none of them."""
    records: list[EpisodeRecord] = []
    configs: list[dict[str, Any]] = []
    seen: dict[tuple[str, str, str], Path] = {}
    for run in runs:
        run = Path(run)
        for record in read_records(run):
            if methods and record.method not in methods:
                continue
            key = (record.method, record.stop, record.episode_id)
            if key in seen:
                raise ValueError(
                    f"episode {record.episode_id} of method {record.method} ({record.stop} "
                    f"stop) is in both "
                    f"{seen[key]} and {run}: a merged report would count it twice"
                )
            seen[key] = run
            records.append(record)
        summary_path = run / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
        configs.append({"run": str(run), **summary.get("config", {})})
    missing = [m for m in methods or () if all(r.method != m for r in records)]
    if missing:
        where = ", ".join(map(str, runs))
        raise ValueError(f"no records of method {', '.join(missing)} in {where}")
    return records, configs


def compact_actions(actions: Sequence[str]) -> str:
    """Actions as one letter each (F forward, L left, R right, S stop); others as [name]."""
    return "".join(ACTION_CODES.get(a, f"[{a}]") for a in actions)


def expand_actions(text: str) -> list[str]:
    """Inverse of compact_actions."""
    actions, k = [], 0
    while k < len(text):
        if text[k] == "[":
            end = text.index("]", k)
            actions.append(text[k + 1 : end])
            k = end + 1
        else:
            if text[k] not in ACTION_NAMES:
                raise ValueError(f"unknown action code {text[k]!r}")
            actions.append(ACTION_NAMES[text[k]])
            k += 1
    return actions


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
                    "" if r.goal_distance_m is None else r.goal_distance_m,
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


def _counts(records: Sequence[EpisodeRecord], categories: Sequence[str]) -> dict[str, Any]:
    """Episode counts for summary.json: records, distinct episodes, scenes, bins, outcomes."""
    unique = {(r.scene_id, r.episode_id): r for r in records}
    return {
        "records": len(records),
        "episodes": len(unique),
        "scenes": len({r.scene_id for r in records}),
        "by_difficulty": {d: sum(r.difficulty == d for r in unique.values()) for d in DIFFICULTIES},
        "by_class": {c: sum(r.category == c for r in unique.values()) for c in categories},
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
        split = ", ".join(f"{d} {k}" for d, k in zip(DIFFICULTIES, bins))
        return f"{n_methods}, {sum(bins)} episodes each ({split})"
    return f"{n_methods}; episodes: " + ", ".join(f"{m} {g['n']}" for m, g in methods.items())


def _tables(summary: Mapping[str, Any]) -> list[tuple[str, list[Table]]]:
    """Sections (one per stop mode) of the S2-S5 tables plus failure causes and timings."""
    sections = []
    for stop, methods in summary["stops"].items():
        tables: list[Table] = []
        for axis in ("difficulty", "class"):
            if axis == "difficulty":
                keys = [*DIFFICULTIES, "overall"]
                titles = [DIFFICULTY_TITLES[k] for k in keys]
            else:
                keys = list(summary["categories"])
                titles = [class_title(k) for k in keys]
            for metric in METRICS:
                header = ["Method", "Episodes", *titles]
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


def _notes(summary: Mapping[str, Any]) -> list[str]:
    """The lines under a run's title: how difficulty and SPL are measured, and a warning when
    records of the earlier SPL measure are mixed in."""
    lines = [DIFFICULTY_NOTE, ""]
    if summary.get("legacy_l_records"):
        lines += [LEGACY_L_NOTE, ""]
    return lines


def format_markdown(summary: Mapping[str, Any], config: Mapping[str, Any] | None = None) -> str:
    """tables.md: the S2-S5 tables of a summary as markdown, one section per stop mode."""
    lines = [f"# {_run_title(summary, config)}", "", *_notes(summary)]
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
    cfg = config if config is not None else summary.get("config")
    return "\n".join([*lines, *protocol_section(cfg, markdown=True)])


def format_tables(summary: Mapping[str, Any], config: Mapping[str, Any] | None = None) -> str:
    """The terminal's fixed-width tables (same layout as tables.md) for a summarise() result;
    a table wider than the terminal's 100 columns goes on in a second part, and so on.

    Also accepts a summary.json dict; config (split...) defaults to its "config" entry.
    """
    notes = [textwrap.fill(note, WIDTH) for note in _notes(summary)]
    lines = [_run_title(summary, config), *notes]
    if not summary["stops"]:
        lines += ["No episodes.", ""]
    for section_title, tables in _tables(summary):
        lines += [f"== {section_title} ==", ""]
        for title, full_header, full_rows in tables:
            for k, (header, rows) in enumerate(fit_columns(full_header, full_rows)):
                widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

                def fmt(row: list[str], widths: list[int] = widths) -> str:
                    cells = [row[0].ljust(widths[0])]
                    cells += [c.rjust(w) for c, w in zip(row[1:], widths[1:])]
                    return GAP.join(cells).rstrip()

                lines += [title + (" (continued)" if k else ""), fmt(header)]
                lines += [GAP.join("-" * w for w in widths), *map(fmt, rows), ""]
    cfg = config if config is not None else summary.get("config")
    return "\n".join([*lines, *protocol_section(cfg)])
