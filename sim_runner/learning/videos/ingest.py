"""``videos ingest``: walkthrough videos and their detections as a dataset ``train`` reads.

Each video becomes one shard of a tours dataset (sim_runner.learning.tours.data, "source":
"videos"): its kept frames (sim_runner.learning.videos.read), one tour per segment, and per
frame the detector's best score and covered area per class (sim_runner.learning.videos.
detections). The manifest records, per video, its file, stream, segments (time ranges,
source frames) and how many frames were dropped and why; for the run, the decoding settings,
the reward rule and the detections' origin; and the files that were skipped, with the reason.

A video that cannot be used (not a video, truncated, frames too large or too many, no usable
segment) or whose detections cannot (malformed, too large, an unknown category, a frame the
video does not have) is reported and skipped: nothing is kept of it, and the others go on.

**Memory.** Kept frames go to shards as they are kept: a video is written as one or more
shards of at most ``memory_mb`` (default 512 MB; three quarters to the shard being filled, a
quarter to an in-process detector's batch of full-size frames), so what ingest holds does not
grow with the videos' length (benchmarks/README.md measures its peak for 1- and 10-hour
walkthroughs). The manifest's "videos" lists each video with its shards.

**Replacing --out.** The dataset is written to a folder beside out_dir and swapped in only when
at least one video was ingested; until then out_dir is as it was (other files in it are kept).
"""

from __future__ import annotations

import json
import os
import shutil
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
    shard_name,
    write_shard,
)
from sim_runner.learning.videos.coco_check import DEFAULT_MAX_FILE_MB
from sim_runner.learning.videos.detections import (
    DetectionsError,
    FrameDetections,
    check_frames,
    frame_arrays,
    from_detector,
    load_coco,
    load_detector,
)
from sim_runner.learning.videos.read import (
    Crop,
    ReadConfig,
    StreamedVideo,
    VideoError,
    probe,
    require_av,
    stream_video,
)
from sim_runner.nav_env import SimCamera

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".webm", ".avi")
#: Frames handed to an in-process detector at once (fewer when the memory budget says so).
DETECTOR_BATCH = 16
#: The frames ingest may hold, MB, unless told otherwise.
DEFAULT_MEMORY_MB = 512.0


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
    max_mb: float = DEFAULT_MAX_FILE_MB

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
    batch: int = DETECTOR_BATCH
    pending: list[tuple[int, np.ndarray]] = field(default_factory=list)
    found: FrameDetections = field(default_factory=dict)

    def __call__(self, index: int, rgb: np.ndarray) -> None:
        self.pending.append((index, rgb))
        if len(self.pending) >= self.batch:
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


class _VideoShards:
    """One video's kept frames (stream_video's on_kept), written to shards of at most `rows`
    frames in `out` as they come, with their detections' score and area per class."""

    def __init__(self, out: Path, first_shard: int, first_tour: int, rows: int, **given: Any):
        self.out, self.first_shard, self.first_tour, self.rows = out, first_shard, first_tour, rows
        self.size: int = given["size"]
        self.detections: FrameDetections = given["detections"]
        self.detecting: _Detecting | None = given["detecting"]
        self.frame: tuple[int, int, Crop] = given["frame"]  # source width, height, crop
        self.rule: RewardRule = given["rule"]
        self.where: str = given["where"]
        self.video: str = given["video"]
        self.rgb = np.empty((rows, self.size, self.size, 3), np.uint8)
        self.meta = np.empty((rows, 4), np.float64)  # source index, time, segment, step
        self.n, self.step, self.last_segment = 0, 0, -1
        self.shards: list[dict[str, Any]] = []
        self.segments: list[dict[str, Any]] = []  # the manifest's account of each

    def __call__(self, j: int, t: float, segment: int, rgb: np.ndarray) -> None:
        if self.n == self.rows:
            self._flush(next_segment=segment)
        self.step = self.step + 1 if segment == self.last_segment else 0
        self.last_segment = segment
        if self.step == 0:
            self.segments.append(
                {"tour": self.first_tour + segment, "frames": 0, "start_s": round(t, 4)}
            )
            self.segments[-1]["source_frames"] = [j, j]
        seg = self.segments[-1]
        seg["frames"] += 1
        seg["end_s"] = round(t, 4)
        seg["source_frames"][1] = j
        self.rgb[self.n] = rgb
        self.meta[self.n] = (j, t, segment, self.step)
        self.n += 1

    def _flush(self, next_segment: int | None) -> None:
        if self.detecting is not None:  # the frames held have all been seen by it
            self.detecting.flush()
            self.detections = self.detecting.found
        n, meta = self.n, self.meta[: self.n]
        segment = meta[:, 2].astype(np.int64)
        following = np.r_[segment[1:], -1 if next_segment is None else next_segment]
        action = np.where(following == segment, UNKNOWN_ACTION, -1).astype(np.int8)
        source_index = meta[:, 0].astype(np.int64)
        width, height, crop = self.frame
        score, area = frame_arrays(
            self.detections, source_index, 2**31, width, height, crop, self.rule, self.where
        )
        arrays = {
            "rgb": self.rgb[:n, None],
            "tour": (self.first_tour + segment).astype(np.int32),
            "t": meta[:, 3].astype(np.int16),
            "action": action,
            "det_score": score[:, None],
            "det_area": area[:, None],
            "source_frame": source_index.astype(np.int32),
            "time_s": meta[:, 1].astype(np.float32),
        }
        name = shard_name(self.first_shard + len(self.shards))
        self.shards.append(write_shard(str(self.out / name), self.video, arrays, 0))
        self.n = 0
        if self.detecting is not None:  # what it found up to here is written: let it go
            last = int(source_index[-1])
            for frame in [f for f in self.detecting.found if f <= last]:
                del self.detecting.found[frame]

    def finish(self) -> list[dict[str, Any]]:
        """Write what is held; the shards' manifest entries."""
        if self.n:
            self._flush(next_segment=None)
        return self.shards

    def remove(self) -> None:
        """Delete the shards written (the video is skipped)."""
        for entry in self.shards:
            (self.out / entry["file"]).unlink(missing_ok=True)


def _detections_of(video: Path, source: DetectionSource) -> tuple[FrameDetections, Path | None]:
    coco = source.file_for(video)
    if coco is None:
        return {}, None
    if not coco.is_file():
        raise DetectionsError(f"{coco}: no such detections file for {video.name}")
    found = load_coco(
        coco,
        source.labels,
        source.class_map,
        source.images,
        source.first_frame_number,
        source.max_mb,
    )
    return found, coco


def _one_video(
    video: Path, out: Path, first: tuple[int, int], run: dict[str, Any]
) -> tuple[StreamedVideo, list[dict[str, Any]], str | None, list[dict[str, Any]]]:
    """Stream one video into shards in out, numbered from first = (shard, tour); what was
    read, the shards' entries, its detections file and its segments. run: config, rule,
    source, memory_mb, progress. On any error the video's shards are deleted."""
    config, source = run["config"], run["source"]
    detections, coco = _detections_of(video, source)
    info = probe(video)
    width, height = info["width"], info["height"]
    budget = run["memory_mb"] * 1e6
    rows = max(2, int(0.75 * budget) // (3 * config.size**2))
    hook = None
    if source.detector:
        batch = max(1, min(DETECTOR_BATCH, int(0.25 * budget) // max(3 * width * height, 1)))
        hook = _Detecting(source.detector, load_detector(source.detector), source, batch)
    where = str(coco) if coco is not None else f"detector {source.detector}"
    writer = _VideoShards(
        out,
        *first,
        rows,
        size=config.size,
        detections=detections,
        detecting=hook,
        frame=(width, height, Crop.centre(max(width, 1), max(height, 1))),
        rule=run["rule"],
        where=where,
        video=str(video),
    )
    try:
        read = stream_video(video, writer, config, on_frame=hook, progress=run["progress"])
        if read.segments == 0:
            raise VideoError(
                f"{video}: no segment of {config.min_segment_frames} or more usable frames "
                f"({read.counts})"
            )
        if coco is not None:
            check_frames(detections, read.info["frames_decoded"], where)
        written = writer.finish()
        return read, written, str(coco) if coco is not None else None, writer.segments
    except BaseException:
        writer.remove()
        raise


def ingest_videos(
    videos: Sequence[str | Path],
    out_dir: str | Path,
    config: ReadConfig | None = None,
    rule: RewardRule | None = None,
    detections: DetectionSource | None = None,
    hfov_deg: float = 90.0,
    progress: bool = True,
    memory_mb: float = DEFAULT_MEMORY_MB,
) -> tuple[dict[str, Any] | None, list[dict[str, str]]]:
    """Ingest the videos into out_dir; (the manifest or None when no video could be used, the
    skipped files with their errors). The new dataset replaces the one in out_dir only when
    a video was ingested (it is written beside out_dir, then swapped in). memory_mb: the
    frames held at once (the module docstring)."""
    av = require_av()
    config, rule = config or ReadConfig(), rule or RewardRule()
    detections = detections or DetectionSource()
    if not (memory_mb > 0 and 3 * config.size**2 * 2 <= 0.75 * memory_mb * 1e6):
        raise ValueError(f"memory_mb must hold two {config.size}-pixel frames, got {memory_mb}")
    paths = expand_videos(videos)
    if detections.path is not None and not detections.path.is_dir() and len(paths) > 1:
        raise ValueError(
            "one detections file serves one video: give a folder of <video name>.json files"
        )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} is a file, not a folder")
    staging = out.parent / f".{out.name}.ingest-{os.getpid()}"
    staging.mkdir(parents=True, exist_ok=False)
    try:
        t0 = time.perf_counter()
        run = {
            "config": config,
            "rule": rule,
            "source": detections,
            "memory_mb": memory_mb,
            "progress": progress,
        }
        found = _ingest_all(paths, staging, run)
        if not found["shards"]:
            return None, found["skipped"]
        manifest = {
            **_manifest_head(config, rule, detections, hfov_deg, av.__version__),
            **found,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        _swap_in(staging, out)
        return manifest, found["skipped"]
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _ingest_all(paths: list[Path], out: Path, run: dict[str, Any]) -> dict[str, Any]:
    """Each video streamed into out in turn, the ones that cannot be used skipped; the
    manifest's scenes, tours, steps, shards, videos and skipped files."""
    shards: list[dict[str, Any]] = []
    entries: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    tours = 0
    for video in paths:
        writer_first = (len(shards), tours)
        try:
            read, written, coco, segments = _one_video(video, out, writer_first, run)
        except (VideoError, DetectionsError) as exc:
            skipped.append({"file": str(video), "error": str(exc)})
            print(f"skipped {video}: {exc}", file=sys.stderr)
            continue
        shards += written
        entries.append(
            {
                "scene": str(video),
                "steps": sum(e["steps"] for e in written),
                "shards": [e["file"] for e in written],
                "source": read.info,
                "detections": coco,
                "counts": read.counts,
                "segments": segments,
            }
        )
        tours += read.segments
    return {
        "scenes": [e["scene"] for e in entries],
        "tours": tours,
        "steps": sum(s["steps"] for s in shards),
        "reached": 0,
        "shards": shards,
        "videos": entries,
        "skipped": skipped,
    }


def _manifest_head(
    config: ReadConfig, rule: RewardRule, source: DetectionSource, hfov_deg: float, av: str
) -> dict[str, Any]:
    size = config.size
    camera = SimCamera(width=size, height=size, hfov_deg=hfov_deg)
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "source": VIDEO_SOURCE,
        "split": VIDEO_SOURCE,
        "camera": asdict(camera),
        "views": 1,
        "config": {
            **config.to_dict(),
            "decoder": f"PyAV {av}",
            "crop": "centre square",
            "hfov_deg": hfov_deg,
            "detections": source.kind,
        },
        "detections": {"source": source.kind, **rule.to_dict()},
        "seed": None,
    }


def _is_dataset_file(path: Path) -> bool:
    return path.name == MANIFEST or (path.name.startswith("shard-") and path.suffix == ".npz")


def _swap_in(staging: Path, out: Path) -> None:
    """Make the dataset in staging out's: out's old dataset goes, its other files stay."""
    if not out.exists():
        os.replace(staging, out)
        return
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    os.replace(out, old)
    os.replace(staging, out)
    for entry in old.iterdir():
        if not _is_dataset_file(entry):
            os.replace(entry, out / entry.name)
    shutil.rmtree(old, ignore_errors=True)
