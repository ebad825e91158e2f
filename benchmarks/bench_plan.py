"""Benchmark planning.plan() against a bare skfmm.distance call on house-like maps.

    python benchmarks/bench_plan.py [--repeats N] [--json PATH]

Maps are seeded houses (rooms split recursively, 0.1 m walls with 0.9-1.2 m door gaps, a few
furniture boxes) of 240, 480 and 960 cells a side at 0.05 m. "bare" times one skfmm.distance on
the same masked (inflated) obstacles from a one-cell source; "plan" times the whole plan():
inflation, the field, the path and the next action. The planner targets plan <= 1.3 x bare.
"10m" times the high-level policy's field: distance_field from mid-house cut at 10 m.
With --http, a real server on loopback answers the same plans: "http ms" is the client's whole
request (PNG encoding, upload, decoding, planning, response), "server ms" its planning_ms.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import skfmm

from client import Client, encode_grid
from client.grid import OccupancyGrid
from service.planning import distance_field, plan, traversible_mask
from sim_runner.launcher import spawn_server

RES = 0.05
WALL = 2  # cells: 0.1 m walls


def house_map(size: int, seed: int = 0) -> OccupancyGrid:
    """A (size, size) grid of rooms with door gaps and furniture, at RES metres a cell."""
    rng = np.random.default_rng(seed)
    data = np.zeros((size, size), dtype=np.int8)
    data[:WALL, :] = data[-WALL:, :] = data[:, :WALL] = data[:, -WALL:] = 100
    min_room = round(2.5 / RES)

    def split(r0: int, c0: int, r1: int, c1: int) -> None:
        h, w = r1 - r0, c1 - c0
        if max(h, w) < 2 * min_room:
            for _ in range(rng.integers(0, 3)):  # furniture: boxes away from the walls
                bh, bw = rng.integers(8, 24, size=2)
                if h - bh > 30 and w - bw > 30:
                    i = rng.integers(r0 + 15, r1 - bh - 15)
                    j = rng.integers(c0 + 15, c1 - bw - 15)
                    data[i : i + bh, j : j + bw] = 100
            return
        door = rng.integers(round(0.9 / RES), round(1.2 / RES) + 1)
        if h >= w:
            cut = rng.integers(r0 + min_room, r1 - min_room + 1)
            gap = rng.integers(c0 + 5, c1 - door - 5)
            data[cut : cut + WALL, c0:c1] = 100
            data[cut : cut + WALL, gap : gap + door] = 0
            split(r0, c0, cut, c1)
            split(cut + WALL, c0, r1, c1)
        else:
            cut = rng.integers(c0 + min_room, c1 - min_room + 1)
            gap = rng.integers(r0 + 5, r1 - door - 5)
            data[r0:r1, cut : cut + WALL] = 100
            data[gap : gap + door, cut : cut + WALL] = 0
            split(r0, c0, r1, cut)
            split(r0, cut + WALL, r1, c1)

    split(WALL, WALL, size - WALL, size - WALL)
    return OccupancyGrid(data, RES)


def far_apart_points(traversible: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    """Traversible cells nearest two opposite corners: a long path across the house."""
    rows, cols = np.nonzero(traversible)
    h, w = traversible.shape
    a = int(np.argmin(rows + cols))
    b = int(np.argmin((h - rows) + (w - cols)))
    return (int(rows[a]), int(cols[a])), (int(rows[b]), int(cols[b]))


def median_ms_pair(first, second, repeats: int) -> tuple[float, float]:
    """Median wall times in ms of two callables, timed alternately so drift hits both alike."""
    first(), second()  # warm-up: first-touch allocation, caches
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, out in ((first, times[0]), (second, times[1])):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
    return float(np.median(times[0]) * 1e3), float(np.median(times[1]) * 1e3)


def run_in_process(sizes: list[int], repeats: int) -> list[dict]:
    """One row per grid size: bare skfmm ms, plan() ms (medians) and their ratio."""
    rows = []
    for size in sizes:
        grid = house_map(size, seed=size)
        traversible = traversible_mask(grid, 0.1)
        start, goal = far_apart_points(traversible)
        start_xy = grid.cell_to_world(*start)
        goal_xy = grid.cell_to_world(*goal)

        phi = np.ones(grid.shape)
        phi[goal] = -1.0
        masked = np.ma.MaskedArray(phi, mask=~traversible)

        def run_bare(masked=masked):
            return skfmm.distance(masked, dx=1.0)

        def run_plan(grid=grid, start_xy=start_xy, goal_xy=goal_xy):
            return plan(grid, start_xy, [goal_xy], heading_rad=0.0)

        # The high-level policy's field: from the agent, cut at 10 m (agent mid-house).
        rows_free, cols_free = np.nonzero(traversible)
        middle = int(np.argmin(np.abs(rows_free - size / 2) + np.abs(cols_free - size / 2)))
        agent_rc = np.array([[rows_free[middle] + 0.5, cols_free[middle] + 0.5]])

        def run_band(traversible=traversible, agent_rc=agent_rc):
            return distance_field(traversible, agent_rc, RES, max_distance_m=10.0)

        bare, planned = median_ms_pair(run_bare, run_plan, repeats)
        band, _ = median_ms_pair(run_band, lambda: None, repeats)
        result = run_plan()
        rows.append(
            {
                "grid": f"{size}x{size}",
                "cells": size * size,
                "resolution_m": RES,
                "distance_m": round(result.distance_m, 3),
                "straight_m": round(math.dist(start_xy, goal_xy), 3),
                "waypoints": len(result.path_xy),
                "bare_fmm_ms": round(bare, 2),
                "plan_ms": round(planned, 2),
                "ratio": round(planned / bare, 3),
                "field_10m_ms": round(band, 2),
            }
        )
    return rows


def run_http(rows: list[dict], repeats: int) -> None:
    """Add the whole-request latency over HTTP (PNG upload included) to each row."""
    with (
        tempfile.TemporaryDirectory() as tmp,
        spawn_server(Path(tmp)) as server,
        Client(server.url, timeout=60) as c,
    ):
        for row in rows:
            size = int(row["grid"].split("x")[0])
            grid = house_map(size, seed=size)
            start, goal = far_apart_points(traversible_mask(grid, 0.1))
            start_xy, goal_xy = grid.cell_to_world(*start), grid.cell_to_world(*goal)
            c.plan(grid, (*start_xy, 0.0), goal_xy)  # warm-up
            totals, server_ms = [], []
            for _ in range(repeats):
                t = time.perf_counter()
                result = c.plan(grid, (*start_xy, 0.0), goal_xy)
                totals.append(time.perf_counter() - t)
                server_ms.append(result.planning_ms)
            assert abs(result.distance_m - row["distance_m"]) < 1e-3
            row["png_kib"] = round(len(encode_grid(grid, "png")["data"]) * 3 / 4 / 1024, 1)
            row["http_ms"] = round(float(np.median(totals)) * 1e3, 2)
            row["server_plan_ms"] = round(float(np.median(server_ms)), 2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[240, 480, 960])
    parser.add_argument("--http", action="store_true", help="also time requests to a server")
    parser.add_argument("--json", type=Path, default=None, help="write the rows here")
    args = parser.parse_args()

    rows = run_in_process(args.sizes, args.repeats)
    if args.http:
        run_http(rows, args.repeats)
    head = f"{'grid':>9} {'path m':>7} {'bare ms':>9} {'plan ms':>9} {'ratio':>6} {'10m ms':>8}"
    if args.http:
        head += f" {'png KiB':>8} {'server ms':>9} {'http ms':>8}"
    print(head)
    for row in rows:
        line = (
            f"{row['grid']:>9} {row['distance_m']:>7.2f} {row['bare_fmm_ms']:>9.2f} "
            f"{row['plan_ms']:>9.2f} {row['ratio']:>6.2f} {row['field_10m_ms']:>8.2f}"
        )
        if args.http:
            line += f" {row['png_kib']:>8.1f} {row['server_plan_ms']:>9.2f} {row['http_ms']:>8.2f}"
        print(line)
    if args.json is not None:
        args.json.write_text(json.dumps({"repeats": args.repeats, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
