"""Peak memory of ``videos ingest`` for a 1-hour and a 10-hour synthetic walkthrough.

    nice -n 5 python benchmarks/bench_ingest_memory.py [--hours 1 10] [--memory-mb 64 512]
        [--baseline-root /path/to/an/older/checkout]
        [--json benchmarks/results/ingest-memory/ingest-memory.json]

1. A walkthrough is made here, cheaply: ``--source-fps`` frames/s (default 2) at 160x120,
   H.264 (ultrafast): a piecewise-constant colour texture (8-pixel blocks, sharp, so no frame is
   dropped as blurred) panned one pixel per frame, a cut to another texture every
   ``--shot-minutes`` (default 10). The 1-hour video and the 10-hour one differ only in length.
2. ``python -m sim_runner videos ingest`` runs on each as a child process, at ``--keep-fps``
   (default 0.5 kept frames/s: the 10-hour run keeps 18000 frames, a minutes-long run on a
   loaded 2-core machine) and ``--size`` 128, once per ``--memory-mb`` budget (default 64 and
   512); its peak resident memory is the child's ru_maxrss (os.wait4). Must hold: the
   10-hour peak within 20% of the 1-hour peak at a budget the 1-hour run already fills (what
   the code holds is set by --memory-mb, not by the video's length).
3. ``--baseline-root``: the same runs with another checkout's code (run from that folder, on
   its PYTHONPATH, without --memory-mb), for the code before frames were streamed to shards
   (it held every kept frame until the end).

The default budget (512 MB) holds 7800 frames of 128 px, more than the 1-hour run keeps at
0.5 frames/s (1800): at that budget the 1-hour run holds all its frames and the 10-hour run a
full buffer, so the 64 MB budget, which both runs fill, is the one that shows flatness; the
512 MB runs show the ceiling.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT, BLOCK = 160, 120, 8
FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx512_bf16")


def cpu() -> dict[str, Any]:
    """The CPU's model name, logical CPUs and which of FLAGS it has (lscpu)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except OSError:
        out = ""
    for line in out.splitlines():
        if line.startswith("Model name:"):
            model = line.split(":", 1)[1].strip()
        if line.startswith("Flags:"):
            flags = set(line.split(":", 1)[1].split())
    return {"model": model, "cpus": os.cpu_count(), "flags": {f: f in flags for f in FLAGS}}


def _texture(rng: np.random.Generator, width: int, hue: int) -> np.ndarray:
    """An (HEIGHT, width, 3) RGB texture of BLOCK-pixel blocks of bright colours near hue
    (OpenCV's 0-179): one shot's colours, far from the next shot's."""
    import cv2

    shape = (HEIGHT // BLOCK, width // BLOCK)
    hsv = np.stack(
        [
            (hue + rng.integers(-4, 5, shape)) % 180,
            rng.integers(90, 256, shape),
            rng.integers(110, 256, shape),
        ],
        axis=-1,
    ).astype(np.uint8)
    blocks = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.repeat(np.repeat(blocks, BLOCK, axis=0), BLOCK, axis=1)


def make_walkthrough(path: Path, hours: float, fps: int, shot_minutes: float) -> int:
    """Write the synthetic walkthrough (module docstring); its frame count."""
    from sim_runner.learning.videos.export import VideoWriter

    frames = round(hours * 3600 * fps)
    shot = max(1, round(shot_minutes * 60 * fps))
    rng = np.random.default_rng(0)
    writer = VideoWriter(path, fps, WIDTH, HEIGHT, crf=23, preset="ultrafast")
    texture = _texture(rng, WIDTH + shot, 0)
    for k in range(frames):
        if k and k % shot == 0:
            texture = _texture(rng, WIDTH + shot, (k // shot) * 67 % 180)
        x = k % shot
        writer.add(texture[:, x : x + WIDTH])
    writer.close()
    return frames


def commit(root: Path) -> str | None:
    """The checked-out commit of root (None when it is not a git checkout)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except OSError:
        return None
    return out.stdout.strip() or None


def run_ingest(
    video: Path, out: Path, code_root: Path, args: argparse.Namespace, memory_mb: float | None
) -> dict:
    """videos ingest of video as a child process with code_root's code (run from code_root:
    ``-m`` puts the working folder first on sys.path), with --memory-mb unless None; its peak
    RSS, wall time, exit status and what it wrote."""
    command = [sys.executable, "-m", "sim_runner", "videos", "ingest", str(video)]
    command += ["--out", str(out), "--fps", str(args.keep_fps), "--size", str(args.size)]
    if memory_mb is not None:
        command += ["--memory-mb", str(memory_mb)]
    env = {**os.environ, "PYTHONPATH": str(code_root)}
    t0 = time.perf_counter()
    # Files, not pipes: nothing reads a pipe while wait4 waits, and a full one stops the child.
    with tempfile.TemporaryFile() as out_file, tempfile.TemporaryFile() as err_file:
        child = subprocess.Popen(command, env=env, stdout=out_file, stderr=err_file, cwd=code_root)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - t0
        out_file.seek(0)
        err_file.seek(0)
        stdout = out_file.read().decode(errors="replace")
        stderr = err_file.read().decode(errors="replace")
    manifest_path = out / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    return {
        "exit_status": os.waitstatus_to_exitcode(status),
        "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),
        "wall_s": round(wall, 1),
        "cpu_s": round(usage.ru_utime + usage.ru_stime, 1),
        "kept_frames": manifest.get("steps"),
        "shards": len(manifest.get("shards", [])),
        "segments": manifest.get("tours"),
        "traceback": "Traceback" in stderr,
        "summary": stdout.strip()[-400:],
        "stderr_tail": stderr.strip()[-400:],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, nargs="+", default=[1.0, 10.0])
    p.add_argument("--source-fps", type=int, default=2)
    p.add_argument("--keep-fps", type=float, default=0.5)
    p.add_argument("--shot-minutes", type=float, default=10.0)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--memory-mb", type=float, nargs="+", default=[64.0, 512.0])
    p.add_argument("--baseline-root", type=Path, help="another checkout to measure the same way")
    p.add_argument("--json", type=Path, help="write the results here")
    args = p.parse_args(argv)
    results: dict[str, Any] = {
        "cpu": cpu(),
        "load_average_before": list(os.getloadavg()),
        "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "commit": commit(ROOT),
        "baseline_commit": commit(args.baseline_root) if args.baseline_root else None,
        "runs": [],
    }
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as tmp:
        for hours in args.hours:
            video = Path(tmp) / f"walk-{hours:g}h.mp4"
            t0 = time.perf_counter()
            frames = make_walkthrough(video, hours, args.source_fps, args.shot_minutes)
            made = {"hours": hours, "source_frames": frames, "video_mb": video.stat().st_size / 1e6}
            made["make_s"] = round(time.perf_counter() - t0, 1)
            runs: list[tuple[str, Path, float | None]] = [
                ("this", ROOT, mb) for mb in args.memory_mb
            ]
            if args.baseline_root:
                runs.append(("baseline", args.baseline_root.resolve(), None))
            for label, root, mb in runs:
                out = Path(tmp) / f"out-{label}-{mb}-{hours:g}h"
                found = run_ingest(video, out, root, args, mb)
                run = {**made, "code": label, "memory_mb": mb, **found}
                print(json.dumps(run), flush=True)
                results["runs"].append(run)
            video.unlink()
    results["peak_ratio_longest_to_shortest"] = ratios = {}
    for mb in args.memory_mb:
        mine = [r for r in results["runs"] if r["code"] == "this" and r["memory_mb"] == mb]
        if len(mine) >= 2:
            ratio = mine[-1]["peak_rss_mb"] / mine[0]["peak_rss_mb"]
            ratios[f"memory_mb={mb:g}"] = round(ratio, 3)
    results["flat_within_20_percent"] = {k: abs(v - 1.0) <= 0.20 for k, v in ratios.items()}
    results["tracebacks"] = sum(r["traceback"] for r in results["runs"])
    results["load_average_after"] = list(os.getloadavg())
    text = json.dumps(results, indent=2) + "\n"
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
