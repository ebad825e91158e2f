"""What an evaluation prints on the terminal besides the tables' text: tables split to fit
its width, and the closing lines (one per method: SPL, success, episodes and wall time; then
the run folder and the plots written).

Everything here reads a summary as summary.json holds it (sim_runner.metrics.summarise, with
the run's config), so what the terminal says is what the folder records.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sim_runner.metrics import MeanSE

#: Columns a printed table may take (a wider one is split; see fit_columns).
WIDTH = 100
#: The gap between two columns of a printed table.
GAP = "  "


def fit_columns(
    header: Sequence[str], rows: Sequence[Sequence[str]], width: int = WIDTH
) -> list[tuple[list[str], list[list[str]]]]:
    """A table as parts no wider than width: each part repeats the first column (the method)
    and takes as many of the next columns as fit (at least one), in order."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    parts: list[list[int]] = []
    used = widths[0]
    for i in range(1, len(header)):
        step = len(GAP) + widths[i]
        if not parts or used + step > width:
            parts.append([])
            used = widths[0]
        parts[-1].append(i)
        used += step
    if not parts:  # the first column alone
        return [(list(header), [list(r) for r in rows])]
    return [
        ([header[0], *(header[i] for i in part)], [[r[0], *(r[i] for i in part)] for r in rows])
        for part in parts
    ]


def closing_lines(
    summary: Mapping[str, Any],
    run_dir: Path,
    files: Mapping[str, Path] | None = None,
    folder: str = "run folder",
    tally: str | None = None,
) -> list[str]:
    """One line per method (and stop mode, where a run has several): SPL and success (mean ±
    standard error over the episodes), the episodes and the method's wall time where the config
    records it; then the folder (called `folder`) on a line of its own, the plots among files
    (write_run's answer), and `tally` (by default the records and the run's wall time).

    Every line fits WIDTH columns but the folder's, which holds the path alone so that it can
    be copied whole; a method whose label leaves no room has its figures on the next line."""
    config = summary.get("config") or {}
    wall = config.get("method_wall_s") or {}
    stops = summary["stops"]
    rows = []
    for stop, methods in stops.items():
        for method, g in methods.items():
            label = f"{method} ({stop} stop)" if len(stops) > 1 else method
            spl = MeanSE.from_dict(g["spl"]["overall"])
            success = MeanSE.from_dict(g["success"]["overall"])
            seconds = wall.get(method)
            took = f", {_duration(seconds)}" if seconds is not None else ""
            rows.append((label, f"SPL {spl}, success {success}, {g['n']} episodes{took}"))
    pad = max((len(label) for label, _ in rows), default=0)
    lines = []
    for label, text in rows:
        if pad + len(GAP) + len(text) <= WIDTH:
            lines.append(f"{label.ljust(pad)}{GAP}{text}")
        else:
            lines += [label, f"{GAP}{text}"]
    plots = ", ".join(name for name in files or {} if name.endswith(".png")) or "none"
    if tally is None:
        total = config.get("wall_s")
        tally = f"{summary['n_episodes']} episode records"
        tally += f" in {_duration(total)}" if total else ""
    lines.append(f"{folder}: {run_dir}")
    lines += textwrap.wrap(f"plots: {plots}", WIDTH, initial_indent=GAP, subsequent_indent=GAP * 2)
    lines.append(f"{GAP}{tally}")
    return lines


def _duration(seconds: float) -> str:
    """Wall time as people read it: 42 s, 12.5 min, 2.1 h."""
    if seconds < 100:
        return f"{seconds:.0f} s"
    if seconds < 6000:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
