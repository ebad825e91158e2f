"""``videos export``: rendered tours as walkthrough videos, with an ideal detector's output.

Each tour becomes an H.264 MP4 and a COCO results JSON, so the video path (``videos ingest``,
``train --videos``) can be exercised and compared here without downloads:

- **Motion.** The camera moves as a person filming would: ``substeps`` frames per robot step,
  position and heading interpolated from one recorded pose to the next (a 30-degree turn is
  ``substeps`` smaller turns), at ``fps * substeps`` frames per second. A step's recorded pose
  is frame ``step * substeps``, so ``videos ingest --fps`` with the same ``fps`` samples
  exactly the steps' frames back.
- **Detections.** Every frame's ground-truth instance masks as COCO results (score 1, the mask
  as RLE, its box, COCO's category id): what an ideal detector would write. The embedded
  simulator's renderer is deterministic, so a step's frame is the frame the tours recorded.

**Codec.** By default lossless (crf 0, colour at full resolution, yuv444p): a frame comes back
within one grey level (the RGB to YUV rounding). ``crf`` 18 and ``yuv420p`` write what a phone
would; the pseudo-actions then differ more (the measured figures are in benchmarks/README.md).

Only tours rendered in the embedded simulator can be exported (the houses are regenerated from
their seeds); the manifest ``export.json`` lists each video with its tour, house and frames.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from service.vocabulary import CATEGORIES
from sim_runner.learning.tour_data import Tours, load_tours
from sim_runner.learning.video_detections import (
    COCO_CATEGORIES,
    DEFAULT_CLASS_MAP,
    encode_mask,
)
from sim_runner.learning.video_read import DEFAULT_FPS, require_av
from sim_runner.nav_env import Observation, SimCamera

EXPORT_FORMAT = "vlv-video-export"
EXPORT_VERSION = 1
#: Pixel formats: yuv420p (what phones and players use; colour at half resolution) or yuv444p
#: (colour at full resolution, High 4:4:4 profile: FFmpeg-based readers play it).
CHROMA = ("yuv420p", "yuv444p")
#: COCO's category id of each target class (the ideal detector writes COCO's label set).
COCO_ID: dict[str, int] = {
    DEFAULT_CLASS_MAP[name]: cid
    for cid, name in COCO_CATEGORIES.items()
    if name in DEFAULT_CLASS_MAP
}


def _poses(tours: Tours, steps: np.ndarray, substeps: int) -> Iterator[tuple[float, float, float]]:
    """(x, y, heading) of every frame of a tour's video: each step's pose, then substeps - 1
    poses toward the next step's (the last step alone)."""
    xy, heading = tours.xy[steps].astype(np.float64), tours.heading[steps].astype(np.float64)
    for k in range(len(steps)):
        yield float(xy[k, 0]), float(xy[k, 1]), float(heading[k])
        if k + 1 == len(steps):
            break
        turn = math.atan2(
            math.sin(heading[k + 1] - heading[k]), math.cos(heading[k + 1] - heading[k])
        )
        for j in range(1, substeps):
            f = j / substeps
            p = xy[k] + f * (xy[k + 1] - xy[k])
            yield float(p[0]), float(p[1]), float(heading[k] + f * turn)


def coco_results(obs: Observation, image_id: int) -> list[dict[str, Any]]:
    """The frame's ground-truth instances as COCO results: score 1, RLE mask, box."""
    out = []
    for instance in np.unique(obs.instance[obs.instance >= 0]).tolist():
        mask = obs.instance == instance
        category = CATEGORIES[int(obs.semantic[mask][0])]
        rows, cols = np.nonzero(mask)
        x0, y0 = int(cols.min()), int(rows.min())
        box = [x0, y0, int(cols.max()) + 1 - x0, int(rows.max()) + 1 - y0]
        out.append(
            {
                "image_id": image_id,
                "category_id": COCO_ID[category],
                "bbox": box,
                "score": 1.0,
                "segmentation": encode_mask(mask),
            }
        )
    return out


class VideoWriter:
    """One MP4 being written with PyAV from RGB frames: H.264 (MPEG-4 where FFmpeg lacks
    libx264), constant frame rate, frame k at time k / rate."""

    def __init__(
        self,
        path: Path,
        rate: int,
        width: int,
        height: int,
        crf: int = 18,
        chroma: str = "yuv420p",
        preset: str = "medium",
    ) -> None:
        av = require_av()
        self.path = path
        self.container = av.open(str(path), "w")
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        self.stream = self.container.add_stream(codec, rate=rate)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = chroma
        if codec == "libx264":
            self.stream.options = {"crf": str(crf), "preset": preset}
        self.frames = 0

    def add(self, rgb: np.ndarray) -> None:
        av = require_av()
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def export_tours(
    tours_dir: str | Path,
    out_dir: str | Path,
    fps: float = DEFAULT_FPS,
    substeps: int = 6,
    crf: int = 0,
    chroma: str = "yuv444p",
    tours: Sequence[int] | None = None,
    one_file: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the tours (ids, default all) of a tours dataset as MP4 + COCO JSON to out_dir.

    one_file: all of them into one video (tours.mp4, tours.json), joined end to end, as a
    walkthrough with cuts; else one pair per tour (tour-00012.mp4, tour-00012.json).
    Returns the manifest written to out_dir/export.json.
    """
    from sim_runner.embedded import EmbeddedEnv

    data = load_tours(tours_dir)
    simulator = data.manifest.get("config", {}).get("simulator", "embedded")
    if data.manifest.get("source") == "videos" or simulator != "embedded":
        raise ValueError(
            f"{tours_dir}: only tours rendered in the embedded simulator can be exported "
            f"(this dataset's source: {data.manifest.get('source') or simulator})"
        )
    rate = fps * substeps
    if substeps < 1 or not (math.isfinite(rate) and rate > 0 and float(rate).is_integer()):
        raise ValueError(
            f"fps * substeps must be a positive whole number of frames/s, got {fps} * {substeps}"
        )
    if not 0 <= crf <= 51:
        raise ValueError(f"crf must be in [0, 51], got {crf}")
    if chroma not in CHROMA:
        raise ValueError(f"chroma must be one of {', '.join(CHROMA)}, got {chroma!r}")
    ids = np.unique(data.tour).tolist()
    chosen = ids if tours is None else [int(t) for t in tours]
    missing = sorted(set(chosen) - set(ids))
    if missing:
        raise ValueError(f"{tours_dir} has no tour {missing[0]} (tours: {ids[0]}..{ids[-1]})")
    camera = SimCamera(**data.manifest["camera"])
    env = EmbeddedEnv(camera=camera, cache_houses=1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        codec = {"substeps": substeps, "crf": crf, "chroma": chroma}
        entries = _write_videos(data, env, out, chosen, rate, codec, one_file, progress)
    finally:
        env.close()
    manifest = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_VERSION,
        "tours": str(tours_dir),
        "fps": fps,
        "substeps": substeps,
        "frame_rate": rate,
        "crf": crf,
        "chroma": chroma,
        "camera": data.manifest["camera"],
        "videos": entries,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _write_videos(
    data: Tours,
    env: Any,
    out: Path,
    chosen: list[int],
    rate: float,
    codec: dict[str, Any],
    one_file: bool,
    progress: bool,
) -> list[dict[str, Any]]:
    """Render and encode the chosen tours (one file each, or one_file); their manifest entries.
    codec: substeps (frames per step), crf and chroma (the pixel format)."""
    substeps = codec["substeps"]
    camera = SimCamera(**data.manifest["camera"])
    entries: list[dict[str, Any]] = []
    writer: VideoWriter | None = None
    results: list[dict[str, Any]] = []
    for tour in tqdm(chosen, desc="export", unit="tour", disable=not progress):
        steps = np.flatnonzero(data.tour == tour)
        scene = data.manifest["scenes"][int(data.scene[steps[0]])]
        env.load(scene)
        if writer is None or not one_file:
            name = "tours" if one_file else f"tour-{tour:05d}"
            writer = VideoWriter(
                out / f"{name}.mp4",
                int(rate),
                camera.width,
                camera.height,
                codec["crf"],
                codec["chroma"],
            )
            results = []
        first = writer.frames
        for x, y, heading in _poses(data, steps, substeps):
            obs = env.view((x, y), heading)
            results.extend(coco_results(obs, writer.frames))
            writer.add(obs.rgb)
        entries.append(
            {
                "tour": tour,
                "scene": scene,
                "steps": len(steps),
                "video": writer.path.name,
                "detections": writer.path.with_suffix(".json").name,
                "first_frame": first,
                "frames": writer.frames - first,
                "step_frames": [first + k * substeps for k in range(len(steps))],
            }
        )
        if not one_file:
            _finish(writer, results)
    if one_file and writer is not None:
        _finish(writer, results)
    return entries


def _finish(writer: VideoWriter, results: list[dict[str, Any]]) -> None:
    writer.close()
    writer.path.with_suffix(".json").write_text(json.dumps(results) + "\n")
