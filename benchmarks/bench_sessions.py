"""next_goal server time: the high-level policy against one full-grid FMM on the same map.

    python benchmarks/bench_sessions.py [--sizes 240 480] [--calls 40] [--json PATH]

For each map size: a real server on loopback, one session grown to 20 nodes along a route
through a seeded house (panoramas given as values), then `--calls` next_goal calls that pop a
direction each (feedback "infeasible", the pose moving along the route). Reported per call, as
medians: the server's own time (timings_ms: decode + model + policy, where policy is load,
re-score from one 10 m distance field, pop, sample, feasibility, save) with the map uploaded
on every call and without it, the client's whole round trip, and one bare full-grid
skfmm.distance from the agent on the same map in this process. Then 12-image panoramas at
128x128: the server time split into decode, model and policy.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import skfmm
from bench_plan import house_map
from tqdm import tqdm

from client import Client, encode_grid, encode_image
from service.planning import traversible_mask
from sim_runner.launcher import spawn_server

NODES = 20


def route(traversible: np.ndarray, n: int, seed: int) -> list[tuple[int, int]]:
    """n traversible cells, a random walk of hops so consecutive nodes are 1-2 m apart."""
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(traversible)
    i = int(
        np.argmin(np.abs(rows - traversible.shape[0] / 2) + np.abs(cols - traversible.shape[1] / 2))
    )
    cells = [(int(rows[i]), int(cols[i]))]
    while len(cells) < n:
        r, c = cells[-1]
        d = np.hypot(rows - r, cols - c)
        near = np.nonzero((d > 20) & (d < 40))[0]
        j = int(rng.choice(near)) if len(near) else int(rng.integers(len(rows)))
        cells.append((int(rows[j]), int(cols[j])))
    return cells


def bare_fmm_ms(traversible: np.ndarray, cell: tuple[int, int], repeats: int = 7) -> float:
    phi = np.ones(traversible.shape)
    phi[cell] = -1.0
    masked = np.ma.MaskedArray(phi, mask=~traversible)
    skfmm.distance(masked, dx=0.05)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        skfmm.distance(masked, dx=0.05)
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def run(size: int, calls: int, c: Client) -> dict:
    grid = house_map(size, seed=size)
    trav = traversible_mask(grid, 0.1)
    cells = route(trav, NODES + calls, seed=size)
    poses = [(*grid.cell_to_world(*cell), float(k)) for k, cell in enumerate(cells)]
    wire = encode_grid(grid)
    rng = np.random.default_rng(0)
    sid = c.create_session("toilet", seed=1)
    for pose in poses[:NODES]:
        c.next_goal(sid, pose, values=rng.uniform(0, 1, 12).tolist(), grid=wire, feedback="reached")
    with_map, without_map, round_trip = [], [], []
    for k, pose in enumerate(tqdm(poses[NODES:], desc=f"{size}x{size}", leave=False)):
        send = wire if k % 2 == 0 else None
        t = time.perf_counter()
        r = c.next_goal(sid, pose, grid=send, feedback="infeasible")
        rt = (time.perf_counter() - t) * 1e3
        server = sum(r.timings_ms.values())
        (with_map if send is not None else without_map).append(server)
        if send is not None:
            round_trip.append(rt)
        assert r.nodes == NODES
    view = c.session(sid)
    c.delete_session(sid)
    bare = bare_fmm_ms(trav, cells[NODES])
    return {
        "grid": f"{size}x{size}",
        "nodes": NODES,
        "heap_size": view["heap_size"],
        "server_ms_with_map_p50": float(np.median(with_map)),
        "server_ms_without_map_p50": float(np.median(without_map)),
        "server_ms_with_map_p90": float(np.percentile(with_map, 90)),
        "round_trip_ms_p50": float(np.median(round_trip)),
        "bare_full_fmm_ms": bare,
        "ratio_with_map": float(np.median(with_map)) / bare,
    }


def image_split(c: Client, calls: int) -> dict:
    """Server time of next_goal with 12 images, by phase (medians, ms)."""
    grid = house_map(240, seed=240)
    trav = traversible_mask(grid, 0.1)
    cells = route(trav, calls, seed=1)
    rng = np.random.default_rng(3)
    sid = c.create_session("bed")
    phases: dict[str, list[float]] = {"decode": [], "model": [], "policy": []}
    for k, cell in enumerate(tqdm(cells, desc="12 images", leave=False)):
        images = [
            encode_image(rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)) for _ in range(12)
        ]
        pose = (*grid.cell_to_world(*cell), 0.0)
        r = c.next_goal(sid, pose, images=images, grid=grid if k == 0 else None, feedback="reached")
        for p in phases:
            phases[p].append(r.timings_ms[p])
    c.delete_session(sid)
    return {p: float(np.median(v)) for p, v in phases.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[240, 480])
    parser.add_argument("--calls", type=int, default=40)
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/sessions.json"))
    args = parser.parse_args()
    with (
        tempfile.TemporaryDirectory() as tmp,
        spawn_server(Path(tmp), {"VLV_LOG_LEVEL": "warning"}) as server,
        Client(server.url, timeout=60) as c,
    ):
        rows = [run(size, args.calls, c) for size in args.sizes]
        split = image_split(c, 20)
    print(
        f"{'grid':>9} {'heap':>5} {'server+map':>10} {'server':>7} {'p90':>6} {'trip':>6} "
        f"{'full FMM':>8} {'ratio':>6}"
    )
    for r in rows:
        print(
            f"{r['grid']:>9} {r['heap_size']:>5} {r['server_ms_with_map_p50']:>10.2f} "
            f"{r['server_ms_without_map_p50']:>7.2f} {r['server_ms_with_map_p90']:>6.2f} "
            f"{r['round_trip_ms_p50']:>6.2f} {r['bare_full_fmm_ms']:>8.2f} "
            f"{r['ratio_with_map']:>6.2f}"
        )
    print("12 images (128x128), ms: " + ", ".join(f"{k} {v:.1f}" for k, v in split.items()))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"rows": rows, "images_split_ms": split}, indent=2) + "\n")


if __name__ == "__main__":
    main()
