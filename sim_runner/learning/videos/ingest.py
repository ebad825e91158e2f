"""``videos ingest``: walkthrough videos and their detections as a dataset ``train`` reads.

Each video becomes one shard of a tours dataset (sim_runner.learning.tours.data, "source":
"videos"): its kept frames (sim_runner.learning.videos.read), one tour per segment, and per
frame the detector's best score and covered area per class (sim_runner.learning.videos.
detections). The manifest records, per video, its file, stream, segments (time ranges,
source frames) and how many frames were dropped and why; for the run, the decoding settings,
the reward rule and the detections' origin; and the files that were skipped, with the reason.

A video that cannot be used (not a video, truncated, no usable segment) or whose detections
cannot (malformed, an unknown category, a frame the video does not have) is reported and
skipped: nothing is written for it, and the others go on.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from sim_runner.learning.labels.rewards import RewardRule
from sim_runner.learning.tours.data import (
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    UNKNOWN_ACTION,
    VIDEO_SOURCE,
    clear_dataset,
    shard_name,
    write_shard,
)
from sim_runner.learning.videos.detections import (
    DetectionsError,
    FrameDetections,
    frame_arrays,
    from_detector,
    load_coco,
    load_detector,
)
from sim_runner.learning.videos.read import (
    ReadConfig,
    VideoError,
    VideoFrames,
    read_video,
    require_av,
)
from sim_runner.nav_env import SimCamera

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".webm", ".avi")
#: Frames handed to an in-process detector at once.
DETECTOR_BATCH = 16


@dataclass(frozen=True)
class DetectionSource:
    """Where the detections come from: COCO files (one per video, or a folder of
    ``<video stem>.json``), a detector function, or none (every reward 0)."""

    path: Path | None = None
    images: Path | None = None
    first_frame_number: int = 1
    detector: str | None = None
    labels: Mapping[int, str] | None = None
    class_map: Mapping[str, str] | None = None

    @property
    def kind(self) -> str:
        return "detector" if self.detector else "coco" if self.path else "none"

    def file_for(self, video: Path) -> Path | None:
        if self.path is None:
            return None
        return self.path / f"{video.stem}.json" if self.path.is_dir() else self.path


def expand_videos(paths: Sequence[str | Path]) -> list[Path]:
    """The given files, and the video files (by suffix, sorted) in any given folder."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.iterdir() if f.suffix.lower() in VIDEO_SUFFIXES)
        else:
            out.append(p)
    return out


@dataclass
class _Detecting:
    """An in-process detector fed the kept frames in batches, at full resolution."""

    spec: str
    function: Callable[[list[np.ndarray]], Any]
    source: DetectionSource
    pending: list[tuple[int, np.ndarray]] = field(default_factory=list)
    found: FrameDetections = field(default_factory=dict)

    def __call__(self, index: int, rgb: np.ndarray) -> None:
        self.pending.append((index, rgb))
        if len(self.pending) >= DETECTOR_BATCH:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        frames = [i for i, _ in self.pending]
        try:
            results = self.function([rgb for _, rgb in self.pending])
        except Exception as exc:  # the user's code: report it as this video's failure
            why = f"{type(exc).__name__}: {exc}"
            raise DetectionsError(f"detector {self.spec} failed: {why}") from exc
        self.pending = []
        batch = from_detector(results, frames, self.spec, self.source.class_map, self.source.labels)
        for frame, dets in batch.items():
            self.found.setdefault(frame, []).extend(dets)


def _one_video(
    video: Path,
    config: ReadConfig,
    rule: RewardRule,
    source: DetectionSource,
    progress: bool,
) -> tuple[VideoFrames, np.ndarray, np.ndarray, str | None]:
    """The video's kept frames, det_score and det_area (T, 5), and its detections file."""
    coco = source.file_for(video)
    detections: FrameDetections = {}
    if coco is not None:
        if not coco.is_file():
            raise DetectionsError(f"{coco}: no such detections file for {video.name}")
        detections = load_coco(
            coco, source.labels, source.class_map, source.images, source.first_frame_number
        )
    hook = None
    if source.detector:
        hook = _Detecting(source.detector, load_detector(source.detector), source)
    read = read_video(video, config, on_frame=hook, progress=progress)
    if hook is not None:
        hook.flush()
        detections = hook.found
    if read.segments == 0:
        raise VideoError(
            f"{video}: no segment of {config.min_segment_frames} or more usable frames "
            f"({read.counts})"
        )
    where = str(coco) if coco is not None else f"detector {source.detector}"
    score, area = frame_arrays(
        detections,
        read.source_index,
        read.info["frames_decoded"],
        read.info["width"],
        read.info["height"],
        read.crop,
        rule,
        where,
    )
    return read, score, area, str(coco) if coco is not None else None


def _arrays(read: VideoFrames, score: np.ndarray, area: np.ndarray, first_tour: int) -> dict:
    seg = read.segment
    n = len(seg)
    starts = np.r_[True, seg[1:] != seg[:-1]] if n else np.zeros(0, bool)
    ends = np.r_[seg[1:] != seg[:-1], True] if n else np.zeros(0, bool)
    first = np.maximum.accumulate(np.where(starts, np.arange(n), 0)) if n else np.zeros(0, int)
    action = np.full(n, UNKNOWN_ACTION, np.int8)
    action[ends] = -1
    return {
        "rgb": read.frames[:, None],
        "tour": (first_tour + seg).astype(np.int32),
        "t": (np.arange(n) - first).astype(np.int16),
        "action": action,
        "det_score": score[:, None].astype(np.float32),
        "det_area": area[:, None].astype(np.float32),
        "source_frame": read.source_index.astype(np.int32),
        "time_s": read.time_s.astype(np.float32),
    }


def _segments(read: VideoFrames, first_tour: int) -> list[dict[str, Any]]:
    out = []
    for s in range(read.segments):
        rows = np.flatnonzero(read.segment == s)
        out.append(
            {
                "tour": first_tour + s,
                "frames": len(rows),
                "start_s": round(float(read.time_s[rows[0]]), 4),
                "end_s": round(float(read.time_s[rows[-1]]), 4),
                "source_frames": [
                    int(read.source_index[rows[0]]),
                    int(read.source_index[rows[-1]]),
                ],
            }
        )
    return out


def ingest_videos(
    videos: Sequence[str | Path],
    out_dir: str | Path,
    config: ReadConfig | None = None,
    rule: RewardRule | None = None,
    detections: DetectionSource | None = None,
    hfov_deg: float = 90.0,
    progress: bool = True,
) -> tuple[dict[str, Any] | None, list[dict[str, str]]]:
    """Ingest the videos into out_dir; (the manifest or None when no video could be used, the
    skipped files with their errors). A rerun replaces the dataset in out_dir."""
    av = require_av()
    config, rule = config or ReadConfig(), rule or RewardRule()
    detections = detections or DetectionSource()
    paths = expand_videos(videos)
    if detections.path is not None and not detections.path.is_dir() and len(paths) > 1:
        raise ValueError(
            "one detections file serves one video: give a folder of <video name>.json files"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clear_dataset(out)
    t0 = time.perf_counter()
    shards: list[dict[str, Any]] = []
    scenes: list[str] = []
    skipped: list[dict[str, str]] = []
    tours = 0
    for video in paths:
        try:
            read, score, area, coco = _one_video(video, config, rule, detections, progress)
        except (VideoError, DetectionsError) as exc:
            skipped.append({"file": str(video), "error": str(exc)})
            print(f"skipped {video}: {exc}", file=sys.stderr)
            continue
        arrays = _arrays(read, score, area, tours)
        entry = write_shard(str(out / shard_name(len(shards))), str(video), arrays, 0)
        entry.update(
            {
                "source": read.info,
                "detections": coco,
                "counts": read.counts,
                "segments": _segments(read, tours),
            }
        )
        shards.append(entry)
        scenes.append(str(video))
        tours += read.segments
    if not shards:
        return None, skipped
    size = config.size
    camera = SimCamera(width=size, height=size, hfov_deg=hfov_deg)
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "source": VIDEO_SOURCE,
        "split": VIDEO_SOURCE,
        "scenes": scenes,
        "camera": asdict(camera),
        "views": 1,
        "config": {
            **config.to_dict(),
            "decoder": f"PyAV {av.__version__}",
            "crop": "centre square",
            "hfov_deg": hfov_deg,
            "detections": detections.kind,
        },
        "detections": {"source": detections.kind, **rule.to_dict()},
        "seed": None,
        "tours": tours,
        "steps": sum(s["steps"] for s in shards),
        "reached": 0,
        "shards": shards,
        "skipped": skipped,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest, skipped
