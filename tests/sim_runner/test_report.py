"""A run folder written from synthetic records: every file exists, parses and agrees."""

from __future__ import annotations

import csv
import dataclasses
import gzip
import json
import math
import re
import statistics
import subprocess
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

from client.grid import OccupancyGrid
from sim_runner.metrics import (
    CATEGORIES,
    DIFFICULTIES,
    EpisodeRecord,
    difficulty,
    path_length,
    spl,
    summarise,
)
from sim_runner.nav_env import ObjectInstance
from sim_runner.report import (
    CSV_COLUMNS,
    EPISODES_CSV,
    EPISODES_JSONL,
    SPL_PNG,
    SUCCESS_PNG,
    SUMMARY_JSON,
    TABLES_MD,
    TRAJECTORIES_PNG,
    compact_actions,
    format_tables,
    read_csv,
    read_jsonl,
    read_records,
    write_csv,
    write_jsonl,
    write_run,
)
from sim_runner.report_plots import sample_episodes

METHODS = ("vlv", "detection_seeker")
RES = 0.05
ORIGIN = (-6.0, -4.0)
CONFIG = {"split": "test", "stop": "oracle", "episodes": 30, "server": "http://127.0.0.1:8000"}


def house() -> OccupancyGrid:
    """12 m x 8 m: outer walls, a wall at y = 0 with a door, a box in the upper room."""
    data = np.zeros((160, 240), np.int8)
    data[:4], data[-4:], data[:, :4], data[:, -4:] = 100, 100, 100, 100
    data[78:82, :] = 100
    data[78:82, 100:130] = 0  # door at x in [-1, 0.5]
    data[110:130, 160:200] = 100
    data[:4, :20] = -1  # some unknown cells
    return OccupancyGrid(data, RES, ORIGIN)


def scene_objects(scene_id: str) -> list[ObjectInstance]:
    return [ObjectInstance(i, c, (-4.0 + 2.0 * i, 2.5)) for i, c in enumerate(CATEGORIES)]


def walk(start: tuple[float, float], legs: list[tuple[str, int]]) -> tuple[list, list[str]]:
    """Positions and actions of forward legs along +-x / +-y in 0.25 m steps."""
    heading = {"+x": (1, 0), "-x": (-1, 0), "+y": (0, 1), "-y": (0, -1)}
    pts, actions = [start], []
    for direction, n in legs:
        dx, dy = heading[direction]
        actions.append("turn_left")  # an in-place turn: a position repeats
        pts.append(pts[-1])
        for _ in range(n):
            pts.append((pts[-1][0] + 0.25 * dx, pts[-1][1] + 0.25 * dy))
            actions.append("move_forward")
    return pts, [*actions, "stop"]


def synthetic_records() -> list[EpisodeRecord]:
    """Two methods x 5 classes x 3 difficulties x 2 episodes, mixed outcomes, in the lower room."""
    rng = np.random.default_rng(7)
    out = []
    eid = 0
    for category in CATEGORIES:
        for shortest in (2.0, 4.0, 7.5):
            for _ in range(2):
                eid += 1
                start = (float(rng.uniform(-4.0, 0.0)), float(rng.uniform(-3.0, -1.5)), 0.0)
                for m, method in enumerate(METHODS):
                    n1, n2 = int(rng.integers(4, 14)), int(rng.integers(1, 5))
                    pts, actions = walk(start[:2], [("+x", n1), ("+y", n2), ("-x", m)])
                    travelled = path_length(np.array(pts))
                    success = bool(rng.random() < (0.75 if m == 0 else 0.45))
                    out.append(
                        EpisodeRecord(
                            episode_id=f"ep{eid:03d}",
                            scene_id=f"house{eid % 2}",
                            category=category,
                            method=method,
                            stop="oracle",
                            start=start,
                            shortest_m=shortest,
                            difficulty=difficulty(shortest),
                            success=success,
                            spl=spl(success, shortest, travelled),
                            travelled_m=travelled,
                            steps=len(actions),
                            final_distance_m=0.6 if success else (math.inf if eid == 3 else 3.0),
                            outcome="success" if success else "failure",
                            failure_cause=None if success else ("step_budget", "exhausted")[m],
                            actions=actions,
                            path_xy=pts,
                            goals_xy=pts[4::6],
                            timings_s={"render": 0.01 * len(actions), "http": 0.002 * eid},
                        )
                    )
    return out


@pytest.fixture(scope="module")
def records() -> list[EpisodeRecord]:
    return synthetic_records()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, records: list[EpisodeRecord]) -> dict:
    run_dir = tmp_path_factory.mktemp("run") / "nested" / "run0"  # created on demand
    return write_run(run_dir, records, CONFIG, top_down=lambda s: house(), objects=scene_objects)


def test_every_file_is_written(run: dict[str, Path]) -> None:
    names = {EPISODES_JSONL, EPISODES_CSV, SUMMARY_JSON, TABLES_MD, SPL_PNG, SUCCESS_PNG}
    assert set(run) == names | {TRAJECTORIES_PNG}
    for name, path in run.items():
        assert path.name == name and path.is_file() and path.stat().st_size > 0


def test_jsonl_round_trips_to_equal_records(run: dict, records: list[EpisodeRecord]) -> None:
    lines = run[EPISODES_JSONL].read_text("utf-8").splitlines()
    assert len(lines) == len(records)
    assert read_jsonl(run[EPISODES_JSONL]) == records


def test_csv_has_one_flat_row_per_episode(run: dict, records: list[EpisodeRecord]) -> None:
    with run[EPISODES_CSV].open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames
    assert header == [*CSV_COLUMNS, "time_http_s", "time_render_s"]
    assert len(rows) == len(records)
    for row, r in zip(rows, records, strict=True):
        assert (row["episode_id"], row["method"], row["category"]) == (
            r.episode_id,
            r.method,
            r.category,
        )
        assert int(row["success"]) == r.success
        assert float(row["spl"]) == r.spl
        assert float(row["final_distance_m"]) == r.final_distance_m
        assert row["failure_cause"] == (r.failure_cause or "")
        assert row["actions"] == compact_actions(r.actions)
        assert float(row["time_render_s"]) == r.timings_s["render"]
    assert rows[0]["actions"].startswith("L") and rows[0]["actions"].endswith("S")


def by_hand(
    records: list[EpisodeRecord], method: str, metric: str, key: str
) -> tuple[float, float, int]:
    """(mean, standard error, n) of one method's `metric` over the records whose difficulty or
    class is `key` ("overall": all of them), computed with the statistics module: an oracle
    that shares no code with sim_runner.metrics. se = stdev / sqrt(n), 0 for a single value."""
    values = [
        float(getattr(r, metric))
        for r in records
        if r.method == method and key in ("overall", r.difficulty, r.category)
    ]
    n = len(values)
    se = statistics.stdev(values) / math.sqrt(n) if n > 1 else 0.0
    return statistics.fmean(values), se, n


#: Every cell the tables show: (metric, key) with key a difficulty, a class or "overall".
CELLS = [(m, k) for m in ("spl", "success") for k in (*DIFFICULTIES, "overall", *CATEGORIES)]


def test_summary_json_holds_the_means_and_errors_by_hand(
    run: dict, records: list[EpisodeRecord]
) -> None:
    text = run[SUMMARY_JSON].read_text("utf-8")
    assert "NaN" not in text and "Infinity" not in text
    summary = json.loads(text)
    assert summary["config"] == CONFIG
    assert summary["n_episodes"] == len(records)
    assert list(summary["stops"]) == ["oracle"]
    for method in METHODS:
        mine = [r for r in records if r.method == method]
        got = summary["stops"]["oracle"][method]
        assert got["n"] == len(mine) == 30
        for metric, key in CELLS:
            block = got[metric]
            cell = (
                block["overall"]
                if key == "overall"
                else block["by_difficulty" if key in DIFFICULTIES else "by_class"][key]
            )
            mean, se, n = by_hand(records, method, metric, key)
            assert cell["n"] == n, (method, metric, key)
            assert cell["mean"] == pytest.approx(mean, rel=1e-12, abs=1e-12), (method, metric, key)
            assert cell["se"] == pytest.approx(se, rel=1e-9, abs=1e-12), (method, metric, key)
        causes = Counter(r.failure_cause for r in mine if r.failure_cause)
        assert got["failure_causes"] == dict(causes)
        assert got["mean_steps"] == pytest.approx(statistics.fmean(r.steps for r in mine))
        assert got["mean_travelled_m"] == pytest.approx(
            statistics.fmean(r.travelled_m for r in mine)
        )
    counts = summary["counts"]
    assert counts["records"] == len(records) == 2 * counts["episodes"]
    assert counts["scenes"] == 2
    assert counts["by_difficulty"] == dict.fromkeys(DIFFICULTIES, 10)
    assert counts["by_class"] == dict.fromkeys(CATEGORIES, 6)
    assert sum(counts["outcomes"].values()) == len(records)


def expected_row(records: list[EpisodeRecord], method: str, metric: str, keys: list[str]) -> list:
    """A metric table's row for a method as the tables must print it, from by_hand."""
    cells = []
    for key in keys:
        mean, se, _ = by_hand(records, method, metric, key)
        cells.append(f"{mean:.3f} ± {se:.3f}")
    return [method, str(sum(r.method == method for r in records)), *cells]


def table_rows(lines: list[str], title: str) -> list[list[str]]:
    """The cells of each method's row of the printed table under title."""
    at = lines.index(title)
    return [re.split(r"\s{2,}", line.strip()) for line in lines[at + 3 : at + 3 + len(METHODS)]]


#: The four metric tables: (title, metric, the columns' keys).
METRIC_TABLES = [
    ("SPL by difficulty", "spl", [*DIFFICULTIES, "overall"]),
    ("Success rate by difficulty", "success", [*DIFFICULTIES, "overall"]),
    ("SPL by class", "spl", list(CATEGORIES)),
    ("Success rate by class", "success", list(CATEGORIES)),
]


def test_tables_md_has_the_papers_layout(run: dict, records: list[EpisodeRecord]) -> None:
    md = run[TABLES_MD].read_text("utf-8")
    assert "'test'" in md and "Oracle Stop" in md and "30 episodes each" in md
    difficulty_header = "| Method | Episodes | Easy | Medium | Hard | Overall |"
    class_header = "| Method | Episodes | Bed | Chair | Couch | Dining Table | Toilet |"
    assert md.count(difficulty_header) == 2  # SPL and success
    assert md.count(class_header) == 2
    for title in ("SPL by difficulty", "Success rate by difficulty", "SPL by class"):
        assert f"### {title}" in md
    tables = {}  # title -> the rows under it, split into cells
    for block in md.split("### ")[1:]:
        title, *lines = block.splitlines()
        tables[title] = [[c.strip() for c in line.strip("|").split("|")] for line in lines[3:]]
    for title, metric, keys in METRIC_TABLES:
        rows = [row for row in tables[title] if row != [""]]
        assert rows == [expected_row(records, m, metric, keys) for m in METHODS], title


def test_pngs_decode_with_a_sensible_size(run: dict) -> None:
    for name in (SPL_PNG, SUCCESS_PNG, TRAJECTORIES_PNG):
        img = cv2.imread(str(run[name]), cv2.IMREAD_COLOR)
        assert img is not None, name
        h, w, c = img.shape
        assert c == 3 and 300 <= h <= 3000 and 500 <= w <= 3000, (name, img.shape)
        assert img.std() > 10  # not a blank canvas


def test_format_tables_has_a_row_per_method(run: dict, records: list[EpisodeRecord]) -> None:
    text = format_tables(summarise(records), CONFIG)
    assert "'test'" in text and "Oracle Stop" in text
    lines = text.splitlines()
    for title, metric, keys in METRIC_TABLES:
        rows = table_rows(lines, title)
        if f"{title} (continued)" in lines:  # split to fit 100 columns: the method repeats
            more = table_rows(lines, f"{title} (continued)")
            rows = [row + extra[1:] for row, extra in zip(rows, more, strict=True)]
        assert rows == [expected_row(records, m, metric, keys) for m in METHODS], title
    header = next(line for line in lines if line.startswith("Method") and "Easy" in line)
    assert header.split() == ["Method", "Episodes", "Easy", "Medium", "Hard", "Overall"]
    # summary.json works too, the split read from its config.
    from_file = format_tables(json.loads(run[SUMMARY_JSON].read_text("utf-8")))
    assert from_file == text


def test_empty_groups_show_a_dash(tmp_path: Path, records: list[EpisodeRecord]) -> None:
    no_hard = [r for r in records if not (r.method == "vlv" and r.difficulty == "hard")]
    text = format_tables(summarise(no_hard))
    vlv_rows = [line for line in text.splitlines() if line.startswith("vlv ")]
    assert "—" in vlv_rows[0]
    assert "vlv 20, detection_seeker 30" in text


def test_without_top_down_there_is_no_trajectory_plot(
    tmp_path: Path, records: list[EpisodeRecord]
) -> None:
    out = write_run(tmp_path, records[:4], {"split": "val"})
    assert TRAJECTORIES_PNG not in out
    assert not (tmp_path / TRAJECTORIES_PNG).exists()
    assert (tmp_path / SPL_PNG).is_file()


def test_no_records_writes_data_files_only(tmp_path: Path) -> None:
    out = write_run(tmp_path, [], {}, top_down=lambda s: house())
    assert set(out) == {EPISODES_JSONL, EPISODES_CSV, SUMMARY_JSON, TABLES_MD}
    assert "No episodes." in (tmp_path / TABLES_MD).read_text("utf-8")
    assert read_jsonl(tmp_path / EPISODES_JSONL) == []


def test_sample_follows_spl_order(records: list[EpisodeRecord]) -> None:
    picks = sample_episodes(records, 6)
    assert len(picks) == 6
    assert all(len(group) == len(METHODS) for group in picks)
    mean_spl = [np.mean([r.spl for r in group]) for group in picks]
    assert mean_spl == sorted(mean_spl, reverse=True)
    assert len(sample_episodes(records, 100)) == len(records) // len(METHODS)


def test_importing_report_does_not_import_matplotlib() -> None:
    code = "import sys, sim_runner.report; sys.exit('matplotlib' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parents[2])
    assert done.returncode == 0


def _without_paths(r: EpisodeRecord) -> EpisodeRecord:
    return dataclasses.replace(r, path_xy=[], goals_xy=[], reasoning=[])


def test_csv_reads_back_as_the_records_less_their_paths(
    tmp_path: Path, records: list[EpisodeRecord]
) -> None:
    """The CSV alone (as results are shipped, gzipped) gives back every field it keeps."""
    new_protocol = dataclasses.replace(
        records[0],
        shortest_m=1.0,
        goal_distance_m=2.0,
        spl=spl(records[0].success, 1.0, records[0].travelled_m),
    )
    odd = dataclasses.replace(records[1], actions=["turn_left", "look_up", "stop"])
    mine = [new_protocol, odd, *records[2:]]
    path = write_csv(tmp_path / EPISODES_CSV, mine)
    expected = [_without_paths(r) for r in mine]
    assert read_csv(path) == expected
    assert read_csv(path)[0].goal_distance_m == 2.0 and not read_csv(path)[0].legacy_l
    assert read_csv(path)[2].legacy_l  # no goal distance written: still the earlier protocol
    gz = tmp_path / "shipped" / (EPISODES_CSV + ".gz")
    gz.parent.mkdir()
    gz.write_bytes(gzip.compress(path.read_bytes()))
    assert read_records(gz.parent) == expected
    # episodes.jsonl, when the folder has it, wins over the CSV.
    write_jsonl(gz.parent / EPISODES_JSONL, mine)
    assert read_records(gz.parent) == mine


def test_a_broken_csv_or_folder_is_named(tmp_path: Path, records: list[EpisodeRecord]) -> None:
    path = write_csv(tmp_path / EPISODES_CSV, records[:3])
    lines = path.read_text("utf-8").splitlines()
    lines[2] = lines[2].replace(",oracle,", ",sometimes,")
    path.write_text("\n".join(lines) + "\n", "utf-8")
    with pytest.raises(ValueError, match=r"episodes\.csv, line 3: not an episode record"):
        read_csv(path)
    path.write_text(lines[0] + "\n" + lines[1].replace(",LF", ",LQ") + "\n", "utf-8")
    with pytest.raises(ValueError, match=r"line 2.*action code 'Q'"):
        read_csv(path)
    with pytest.raises(FileNotFoundError, match="is it a run folder"):
        read_records(tmp_path / "nothing-here")


def test_a_one_episode_bin_shows_a_dash_for_its_error(
    tmp_path: Path, records: list[EpisodeRecord]
) -> None:
    # vlv keeps one hard episode: its hard cell has a mean and no standard error.
    hard = [r for r in records if r.method == "vlv" and r.difficulty == "hard"]
    one = [r for r in records if r.method != "vlv" or r.difficulty != "hard"] + hard[:1]
    files = write_run(tmp_path, one, CONFIG)
    terminal = format_tables(summarise(one)).splitlines()
    markdown = files[TABLES_MD].read_text("utf-8").splitlines()
    header = next(line for line in terminal if line.startswith("Method") and "Hard" in line)
    vlv = next(line for line in terminal if line.startswith("vlv "))
    hard_cell = vlv[: header.index("Hard") + len("Hard")].rsplit("  ", 1)[1].strip()
    assert hard_cell == f"{hard[0].spl:.3f} ± —"
    md_row = next(line for line in markdown if line.startswith("| vlv |")).split(" | ")
    assert md_row[4] == f"{hard[0].spl:.3f} ± —"
    # SPL's and success's hard cell; the classes keep 4 or more episodes each.
    assert sum(line.startswith("vlv ") and "± —" in line for line in terminal) == 2
    assert sum(line.startswith("| vlv |") and "± —" in line for line in markdown) == 2


def test_printed_tables_fit_100_columns(records: list[EpisodeRecord]) -> None:
    # Many timing stages and a long method label: the widest tables a run prints.
    stages = [f"stage_{k}_of_the_robot_loop" for k in range(9)]
    wide = [
        dataclasses.replace(
            r,
            method=f"{r.method}+wrong-category@paint-swap",
            timings_s={s: 0.001 * k for k, s in enumerate(stages)},
        )
        for r in records
    ]
    text = format_tables(summarise(wide), CONFIG)
    assert max(map(len, text.splitlines())) <= 100
    for stage in stages:  # every column is still there, in some part of its table
        assert f"{stage} time (s)" in text
    assert "Mean per episode (continued)" in text


def test_the_closing_lines_say_what_summary_json_says(
    tmp_path: Path, records: list[EpisodeRecord]
) -> None:
    from sim_runner.report_terminal import closing_lines

    config = {**CONFIG, "method_wall_s": {"vlv": 42.0, "detection_seeker": 750.0}, "wall_s": 800}
    files = write_run(tmp_path, records, config, top_down=lambda s: house())
    summary = json.loads(files[SUMMARY_JSON].read_text("utf-8"))
    *lines, where, plots, tally = closing_lines(summary, tmp_path, files)
    assert len(lines) == len(METHODS)
    figures = re.compile(
        r"(\S+) +SPL ([\d.]+) ± ([\d.]+), success ([\d.]+) ± ([\d.]+), (\d+) episodes, (.+)$"
    )
    took = {}
    for line in lines:
        assert len(line) <= 100
        method, spl_, spl_se, success, success_se, n, took[method] = figures.match(line).groups()
        block = summary["stops"]["oracle"][method]
        assert float(spl_) == round(block["spl"]["overall"]["mean"], 3)
        assert float(spl_se) == round(block["spl"]["overall"]["se"], 3)
        assert float(success) == round(block["success"]["overall"]["mean"], 3)
        assert float(success_se) == round(block["success"]["overall"]["se"], 3)
        assert int(n) == block["n"] == len([r for r in records if r.method == method])
    assert took == {"vlv": "42 s", "detection_seeker": "12.5 min"}
    assert where == f"run folder: {tmp_path}"
    assert plots == f"  plots: {SPL_PNG}, {SUCCESS_PNG}, {TRAJECTORIES_PNG}"
    for name in (SPL_PNG, SUCCESS_PNG, TRAJECTORIES_PNG):
        assert (tmp_path / name).is_file()
    assert tally == f"  {len(records)} episode records in 13.3 min"


def test_the_closing_lines_fit_100_columns(tmp_path: Path, records: list[EpisodeRecord]) -> None:
    """The run folder's path stands on a line of its own, the plots and the tally on theirs,
    and a label too long to share its line with the figures puts them on the next."""
    from sim_runner.report_terminal import closing_lines

    long_label = "topological_exploration+wrong-category@recolour-target"
    labelled = [
        dataclasses.replace(r, method=long_label) if r.method == "vlv" else r for r in records
    ]
    config = {**CONFIG, "method_wall_s": {long_label: 4000.0}, "wall_s": 9000.0}
    files = write_run(tmp_path, labelled, config, top_down=lambda s: house())
    summary = json.loads(files[SUMMARY_JSON].read_text("utf-8"))
    run_dir = Path("runs") / "eval-20261220-231500"  # what eval names a run by default
    lines = closing_lines(summary, run_dir, files)
    assert max(map(len, lines)) <= 100, lines
    assert lines[-3:] == [
        f"run folder: {run_dir}",
        f"  plots: {SPL_PNG}, {SUCCESS_PNG}, {TRAJECTORIES_PNG}",
        f"  {len(labelled)} episode records in 2.5 h",
    ]
    at = lines.index(long_label)
    assert re.fullmatch(r"  SPL [\d.]+ ± [\d.]+, success .+ episodes, 66\.7 min", lines[at + 1])
    # A path longer than the terminal is not broken: it is the one line allowed past 100.
    deep = tmp_path / ("a-very-long-folder-name-" * 4) / "eval-20261220-231500"
    *_, where, plots, tally = closing_lines(summary, deep, files, tally="40 records from 2 runs")
    assert where == f"run folder: {deep}" and len(plots) <= 100
    assert tally == "  40 records from 2 runs"
