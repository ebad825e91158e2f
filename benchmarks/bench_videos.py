"""Benchmark the video path: decoders, the ingest pipeline against the bare decoder, cuts.

    python benchmarks/bench_videos.py [--houses 3] [--height 720]
        [--json benchmarks/results/videos.json]

One command, one file, every figure a ratio against a baseline measured in the same run:

1. A walkthrough video is made here: rendered tours (``tours``, ``houses`` houses x 2) exported
   at 30 frames/s (5 steps/s x 6 frames per step, ``videos export``), then scaled to
   ``height`` lines at 16:9 and encoded with H.264 (crf 18), as a phone's video would be.
2. Decoders, each over the whole file: PyAV bare (``container.decode``, frames not converted),
   PyAV to RGB arrays, OpenCV's FFmpeg backend (``VideoCapture.read``, BGR arrays). Seek
   accuracy: for 20 frame indices, seek and decode one frame, then compare it with the frame
   at that index of a sequential decode (exactly equal pixels = accurate).
3. ``read_video`` (what ``videos ingest`` runs per file: a cut histogram of every frame, the
   frames kept at 4/s centre-cropped and resized to 128 px, brightness and blur): frames/s
   against PyAV bare on the same file (target: at least 0.8), in 3 alternating passes of each
   (the median pass's figures, and every pass's ratio), and the time an hour of 30 frames/s
   video takes to ingest at that rate. Then the same ratio in CPU seconds of the process (all
   its threads), 3 more passes, with the load average around them: on a shared machine the
   wall-time ratio follows the others' load, the CPU ratio much less.
4. Cuts: the tours joined in one file at the rendered size; the cuts our histogram test finds
   against the true tour boundaries, and PySceneDetect's content detector (when installed:
   ``pip install scenedetect --no-deps``, it would pull a second OpenCV) on the same file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sim_runner.learning.tours.walker import generate_tours
from sim_runner.learning.videos.export import VideoWriter, export_tours
from sim_runner.learning.videos.read import ReadConfig, read_video, require_av


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _scale_video(src: Path, dst: Path, height: int) -> int:
    """src re-encoded at height lines, 16:9 (the square frame stretched), H.264 crf 18."""
    av = require_av()
    width = round(height * 16 / 9) // 2 * 2
    with av.open(str(src)) as inp:
        rate = int(inp.streams.video[0].average_rate)
        writer = VideoWriter(dst, rate, width, height, crf=18, preset="veryfast")
        for frame in inp.decode(video=0):
            rgb = frame.to_ndarray(format="rgb24")
            writer.add(cv2.resize(rgb, (width, height), interpolation=cv2.INTER_LINEAR))
        writer.close()
    return writer.frames


def _timed_cpu(fn: Any) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process, all its threads) of fn()."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _timed(fn: Any) -> tuple[float, Any]:
    t = time.perf_counter()
    value = fn()
    return time.perf_counter() - t, value


def pyav_bare(path: Path) -> int:
    av = require_av()
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        return sum(1 for _ in c.decode(s))


def pyav_rgb(path: Path) -> list[np.ndarray]:
    av = require_av()
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        return [f.to_ndarray(format="rgb24") for f in c.decode(s)]


def opencv_count(path: Path) -> int:
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def seek_accuracy(path: Path, reference: list[np.ndarray], picks: list[int]) -> dict[str, float]:
    """Fraction of picks where a seek then one decoded frame equals the sequential frame."""
    av = require_av()
    ok_av = ok_cv = 0
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        rate = float(s.average_rate)
        for k in picks:
            # Seek to the keyframe at or before k, then decode forward to frame k's time.
            target = round(k / rate / s.time_base)
            c.seek(target, stream=s, backward=True, any_frame=False)
            for frame in c.decode(s):
                if frame.pts is not None and frame.pts >= target:
                    ok_av += np.array_equal(frame.to_ndarray(format="rgb24"), reference[k])
                    break
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    for k in picks:
        cap.set(cv2.CAP_PROP_POS_FRAMES, k)
        good, bgr = cap.read()
        ok_cv += bool(good) and np.array_equal(bgr[..., ::-1], reference[k])
    cap.release()
    return {"pyav": ok_av / len(picks), "opencv": ok_cv / len(picks)}


def cuts_scenedetect(path: Path) -> list[int] | None:
    try:
        from scenedetect import ContentDetector, detect
    except ImportError:
        return None
    scenes = detect(str(path), ContentDetector())
    return [int(start.frame_num) for start, _ in scenes[1:]]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--houses", type=int, default=3)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        generate_tours(
            root / "tours", houses=args.houses, tours_per_house=2, seed=7, progress=False
        )
        listing = export_tours(
            root / "tours", root / "mp4", fps=5, substeps=6, one_file=True, progress=False
        )
        small = root / "mp4" / "tours.mp4"
        big = root / "big.mp4"
        frames = _scale_video(small, big, args.height)
        row: dict[str, Any] = {
            "cpu": _cpu(),
            "file": f"{frames} frames, H.264, {args.height}p, 30/s",
        }
        t_bare, n = _timed(lambda: pyav_bare(big))
        t_rgb, reference = _timed(lambda: pyav_rgb(big))
        t_cv, n_cv = _timed(lambda: opencv_count(big))
        assert n == len(reference) == frames, (n, len(reference), n_cv, frames)
        # Bare decode and read_video alternated 3 times; the ratio of each pair, and their median.
        pairs = []
        for _ in range(3):
            t_pass, _n = _timed(lambda: pyav_bare(big))
            t_read, read = _timed(lambda: read_video(big, ReadConfig(fps=4), progress=False))
            pairs.append((t_pass, t_read))
        ratios = sorted(b / r for b, r in pairs)
        t_bare, t_read = sorted(pairs, key=lambda p: p[0] / p[1])[1]
        # The same in CPU seconds per frame, which another program's load changes much less
        # than the wall time (on an idle machine the two ratios are close).
        load = os.getloadavg()[0]
        cpu = [
            (
                _timed_cpu(lambda: pyav_bare(big))[1],
                _timed_cpu(lambda: read_video(big, ReadConfig(fps=4), progress=False))[1],
            )
            for _ in range(3)
        ]
        row["read_video_vs_bare_cpu_passes"] = sorted(b / r for b, r in cpu)
        row["load_average"] = [load, os.getloadavg()[0]]
        picks = np.linspace(5, frames - 5, 20).astype(int).tolist()
        row["decoders_fps"] = {
            "pyav_bare": frames / t_bare,
            "pyav_rgb": frames / t_rgb,
            "opencv_bgr": n_cv / t_cv,
        }
        row["opencv_frames"] = n_cv
        row["seek_accuracy"] = seek_accuracy(big, reference, picks)
        row["read_video_fps"] = frames / t_read
        row["read_video_vs_bare"] = t_bare / t_read
        row["read_video_vs_bare_passes"] = ratios
        row["ingest_s_per_hour_30fps"] = 3600 * 30 / (frames / t_read)
        row["kept"] = read.counts
        # Cuts on the joined tours at the rendered size.
        truth = [v["first_frame"] for v in listing["videos"]][1:]
        ours = read_video(small, ReadConfig(fps=5), progress=False)
        found = [int(ours.source_index[ours.segment == s][0]) for s in range(1, ours.segments)]
        row["cuts"] = {"true": truth, "ours": found, "scenedetect_content": cuts_scenedetect(small)}
    print(json.dumps(row, indent=2))
    if args.json:
        args.json.write_text(json.dumps(row, indent=2) + "\n")


if __name__ == "__main__":
    main()
