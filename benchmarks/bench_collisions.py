"""Blocked forward moves and SPL of two eval runs on the same episodes (before/after a change).

    python benchmarks/bench_collisions.py RUN_BEFORE RUN_AFTER [--json out.json]

A forward move that advanced less than COLLISION_MIN_ADVANCE_M is blocked (the agent's own
rule, from each record's actions and path). Reported per run: blocked moves per episode (mean,
max), episodes with 50 or more, the share of all forward moves; and the paired SPL and success
differences (after minus before) with 95% intervals that resample houses.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from client.mapping import COLLISION_MIN_ADVANCE_M
from sim_runner.paired import format_paired, paired_comparison
from sim_runner.report import read_jsonl


def blocked_moves(record: Any) -> tuple[int, int]:
    """(blocked forward moves, forward moves) of an episode record."""
    path = np.asarray(record.path_xy, np.float64)
    moved = np.hypot(*(path[1:] - path[:-1]).T)
    forward = np.array([a == "move_forward" for a in record.actions], bool)
    return int((forward & (moved < COLLISION_MIN_ADVANCE_M)).sum()), int(forward.sum())


def summary(records: list[Any]) -> dict[str, Any]:
    counts = np.array([blocked_moves(r) for r in records])
    blocked, forward = counts[:, 0], counts[:, 1]
    return {
        "episodes": len(records),
        "blocked_per_episode": float(blocked.mean()),
        "blocked_max": int(blocked.max()),
        "episodes_with_50_or_more": int((blocked >= 50).sum()),
        "blocked_share_of_forward": float(blocked.sum() / max(forward.sum(), 1)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    runs = [read_jsonl(run / "episodes.jsonl") for run in (args.before, args.after)]
    paired = paired_comparison(*runs)
    result = {
        "before": summary(runs[0]),
        "after": summary(runs[1]),
        "paired": {k: v for k, v in paired.items() if k != "rows"},
    }
    print(json.dumps({k: result[k] for k in ("before", "after")}, indent=2))
    print(format_paired(paired, "before", "after"))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
