"""``python -m sim_runner report``: merge the records of run folders into one report, or with
``--paired`` compare two runs episode by episode.

    python -m sim_runner report runs/vlv runs/topological --out runs/report
    python -m sim_runner report --paired runs/right-head runs/shuffled
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim_runner.commands.common import positive_int
from sim_runner.embedded import EmbeddedEnv
from sim_runner.metrics import summarise
from sim_runner.protocol_metrics import merged_protocol
from sim_runner.report import format_tables, merge_runs, read_records, scene_top_down, write_run
from sim_runner.report_terminal import closing_lines

NAME = "report"
HELP = "merge run folders into one report, or compare two"
DESCRIPTION = (
    "Merge the records of run folders into one report (the trajectory maps of embedded runs "
    "are redrawn; a Habitat run's need the simulator: eval draws them), or with --paired "
    "compare two runs episode by episode."
)
EXAMPLES = (
    "python -m sim_runner report runs/vlv runs/topological --out runs/report",
    "python -m sim_runner report --paired runs/right-head runs/shuffled",
)


def add_arguments(r: argparse.ArgumentParser) -> None:
    """The ``report`` command's options (its paired mode's too)."""
    r.add_argument("runs", type=Path, nargs="+", help="run folders (eval --out)")
    r.add_argument("--out", type=Path, help="report folder (required without --paired)")
    r.add_argument(
        "--paired",
        action="store_true",
        help="compare two runs on the episodes both ran: per-episode SPL and success "
        "differences (the second run minus the first) with 95%% intervals that resample houses; "
        "a side given as RUN1,RUN2 is the per-episode mean of those runs (seeds of one recipe)",
    )
    r.add_argument(
        "--methods",
        nargs=2,
        metavar=("FIRST", "SECOND"),
        help="with --paired: the method of each run to compare (default: each run's only one)",
    )
    r.add_argument(
        "--resamples", type=positive_int, default=5000, help="with --paired: bootstrap resamples"
    )
    r.add_argument(
        "--only",
        action="append",
        metavar="METHOD",
        help="without --paired: keep only this method's records (repeatable; default all)",
    )


def run(args: argparse.Namespace) -> int:
    """Merge the records of several run folders (e.g. one per method) into one report."""
    if args.paired:
        return paired(args)
    if args.out is None:
        print("error: report needs --out (a report folder)", file=sys.stderr)
        return 2
    try:
        records, configs = merge_runs(args.runs, args.only)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stops = {c.get("stop") for c in configs}
    splits = {c.get("split") for c in configs}
    config = {
        "runs": configs,
        "stop": stops.pop() if len(stops) == 1 else "mixed",
        "split": splits.pop() if len(splits) == 1 else "mixed",
        "methods": list(dict.fromkeys(r.method for r in records)),
        **merged_protocol(records, configs),  # Habitat runs: habitat-lab's metrics of them all
    }
    classes = [c for cfg in configs for c in cfg.get("classes") or []]
    if classes:  # Habitat runs: their models' classes, the tables' columns
        config["classes"] = list(dict.fromkeys(classes))
    # Records read from a CSV have no path to draw.
    drawable = all(r.scene_id.startswith("embedded/") and r.path_xy for r in records)
    top_down = scene_top_down(EmbeddedEnv()) if records and drawable else None
    files = write_run(args.out, records, config, top_down=top_down)
    summary = {**summarise(records, config.get("classes")), "config": config}
    tally = f"{len(records)} records from {len(args.runs)} runs"
    print(format_tables(summary))
    print("\n".join(closing_lines(summary, args.out, files, "report folder", tally)))
    return 0


def paired(args: argparse.Namespace) -> int:
    """B minus A per episode, with house-clustered intervals (sim_runner.paired). A side given
    as RUN1,RUN2,... is the per-episode mean of those runs (one recipe, several seeds)."""
    from sim_runner.paired import (
        format_paired,
        paired_comparison_of_means,
        pick_method,
        write_paired,
    )

    if len(args.runs) != 2:
        print("error: --paired compares two run folders: RUN_A RUN_B", file=sys.stderr)
        return 2
    try:
        sides, labels = [], []
        for k, side in enumerate(args.runs):
            folders = [Path(part) for part in str(side).split(",") if part]
            if not folders:
                raise ValueError(f"{str(side)!r} names no run folder")
            runs, methods = [], []
            for folder in folders:
                records = read_records(folder)
                wanted = args.methods[k] if args.methods else None
                method = pick_method(records, wanted, str(folder))
                runs.append([r for r in records if r.method == method])
                methods.append(method)
            if len(set(methods)) > 1:
                raise ValueError(f"the runs of {side} hold different methods {methods}")
            sides.append(runs)
            labels.append("+".join(f.name for f in folders) + f":{methods[0]}")
        result = paired_comparison_of_means(*sides, resamples=args.resamples)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_paired(result, *labels))
    if args.out is not None:
        paths = write_paired(args.out, result, *labels)
        print(f"\nwrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0
