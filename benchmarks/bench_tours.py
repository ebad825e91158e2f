"""Benchmark tour generation: panoramas and images per second with 1 and 2 worker processes.

    python benchmarks/bench_tours.py [--houses 6] [--tours-per-house 4] [--resolution 128]
        [--workers 1 2] [--json benchmarks/results/tours.json]

Each row is one full generate_tours run (the V_syn defaults but for the house count) into a
scratch folder: walking, 4 renders per step, the detector, the ground-truth arrays and the
compressed shards, wall clock from the call to the manifest. A step is one 4-view panorama;
images = 4 x steps. CPU ms/step (this process and its workers) does not depend on what else
the shared machine runs, so each row also records the 1-minute load average before it. The
last column extrapolates the row's wall time to the default dataset (120 E_video houses x 4
tours) at this run's mean steps per house.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

from sim_runner.embedded import DEFAULT_HOUSES_PER_SPLIT
from sim_runner.learning.tours.data import VIEWS
from sim_runner.learning.tours.walker import generate_tours
from sim_runner.nav_env import SimCamera


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished children (the workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def measure(houses: int, tours_per_house: int, resolution: int, workers: int) -> dict:
    """One generate_tours run in a scratch folder: its sizes and rates."""
    load = os.getloadavg()[0]
    cpu0 = _cpu_s()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        m = generate_tours(
            out,
            houses=houses,
            tours_per_house=tours_per_house,
            camera=SimCamera(width=resolution, height=resolution),
            workers=workers,
            progress=False,
        )
        wall = time.perf_counter() - t0
        cpu = _cpu_s() - cpu0
        size = sum(p.stat().st_size for p in Path(out).glob("shard-*.npz"))
    steps = m["steps"]
    full_houses = DEFAULT_HOUSES_PER_SPLIT["video"]
    return {
        "workers": workers,
        "houses": houses,
        "tours": m["tours"],
        "steps": steps,
        "wall_s": wall,
        "cpu_ms_per_step": 1e3 * cpu / steps,
        "load_before": load,
        "panoramas_per_s": steps / wall,
        "images_per_s": VIEWS * steps / wall,
        "mb_per_1k_steps": size / 1e6 / steps * 1000,
        "full_default_s": wall / houses * full_houses * 4 / tours_per_house,
    }


#: The table's columns: the header, and the cell's format over a row of measure() plus
#: speed_up (panoramas/s against the first row's).
COLUMNS = (
    ("workers", "{workers}"),
    ("load", "{load_before:.1f}"),
    ("steps", "{steps}"),
    ("wall s", "{wall_s:.1f}"),
    ("CPU ms/step", "{cpu_ms_per_step:.1f}"),
    ("panoramas/s", "{panoramas_per_s:.1f}"),
    ("images/s", "{images_per_s:.0f}"),
    ("MB / 1k steps", "{mb_per_1k_steps:.1f}"),
    ("speed-up", "{speed_up:.2f}"),
    ("120 x 4 tours, est. s", "{full_default_s:.0f}"),
)


def table(rows: list[dict]) -> str:
    """The rows as a markdown table of COLUMNS."""
    lines = ["| " + " | ".join(h for h, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = {**r, "speed_up": r["panoramas_per_s"] / rows[0]["panoramas_per_s"]}
        lines.append("| " + " | ".join(f.format(**cells) for _, f in COLUMNS) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--houses", type=int, default=6)
    parser.add_argument("--tours-per-house", type=int, default=4)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/tours.json"))
    args = parser.parse_args()

    rows = [measure(args.houses, args.tours_per_house, args.resolution, w) for w in args.workers]
    print(
        f"{args.houses} E_video houses x {args.tours_per_house} tours, "
        f"{args.resolution}x{args.resolution}, {VIEWS} views"
    )
    print(table(rows))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "machine": platform.processor() or platform.machine(),
        "resolution": args.resolution,
        "rows": rows,
    }
    args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
