"""``videos export``: rendered tours or evaluation episodes as videos, with an ideal detector's
output.

Each tour of a tours dataset, or each episode of an ``eval`` run folder (its start and actions
replayed in the embedded simulator, checked against the path the run recorded), becomes an
H.264 MP4 and a COCO results JSON, so the video path (``videos ingest``, ``train --videos``)
can be exercised and compared here without downloads, and an episode can be watched:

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

Only tours and episodes of the embedded simulator can be exported (the houses are regenerated
from their seeds); the manifest ``export.json`` lists each video with its tour or episode,
house and frames.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.vocabulary import CATEGORIES
from sim_runner.learning.tours.data import load_tours
from sim_runner.learning.videos.detections import (
    COCO_CATEGORIES,
    DEFAULT_CLASS_MAP,
    encode_mask,
)
from sim_runner.learning.videos.read import DEFAULT_FPS, require_av
from sim_runner.nav_env import AgentState, Observation, SimCamera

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


@dataclass(frozen=True)
class Walk:
    """One video's camera path: the house, and each recorded pose (x, y metres, heading
    radians); about: what the manifest says it is ({"tour": 3}, {"episode": ..., ...})."""

    scene: str
    xy: np.ndarray
    heading: np.ndarray
    name: str
    about: dict[str, Any] = field(default_factory=dict)


def _poses(walk: Walk, substeps: int) -> Iterator[tuple[float, float, float]]:
    """(x, y, heading) of every frame of a walk's video: each recorded pose, then substeps - 1
    poses toward the next one (the last pose alone)."""
    xy, heading = walk.xy.astype(np.float64), walk.heading.astype(np.float64)
    for k in range(len(xy)):
        yield float(xy[k, 0]), float(xy[k, 1]), float(heading[k])
        if k + 1 == len(xy):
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


def _check_codec(fps: float, substeps: int, crf: int, chroma: str) -> float:
    """The video's frame rate (fps * substeps); ValueError for settings no MP4 can have."""
    rate = fps * substeps
    if substeps < 1 or not (math.isfinite(rate) and rate > 0 and float(rate).is_integer()):
        raise ValueError(
            f"fps * substeps must be a positive whole number of frames/s, got {fps} * {substeps}"
        )
    check_quality(crf, chroma)
    return rate


def check_quality(crf: int, chroma: str) -> None:
    """ValueError unless crf is an H.264 quality (0 lossless to 51) and chroma one of CHROMA."""
    if not 0 <= crf <= 51:
        raise ValueError(f"crf must be in [0, 51], got {crf}")
    if chroma not in CHROMA:
        raise ValueError(f"chroma must be one of {', '.join(CHROMA)}, got {chroma!r}")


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
    data = load_tours(tours_dir)
    simulator = data.manifest.get("config", {}).get("simulator", "embedded")
    if data.manifest.get("source") == "videos" or simulator != "embedded":
        raise ValueError(
            f"{tours_dir}: only tours rendered in the embedded simulator can be exported "
            f"(this dataset's source: {data.manifest.get('source') or simulator})"
        )
    rate = _check_codec(fps, substeps, crf, chroma)
    ids = np.unique(data.tour).tolist()
    chosen = ids if tours is None else [int(t) for t in tours]
    missing = sorted(set(chosen) - set(ids))
    if missing:
        raise ValueError(f"{tours_dir} has no tour {missing[0]} (tours: {ids[0]}..{ids[-1]})")
    walks = []
    for tour in chosen:
        steps = np.flatnonzero(data.tour == tour)
        walks.append(
            Walk(
                scene=data.manifest["scenes"][int(data.scene[steps[0]])],
                xy=data.xy[steps],
                heading=data.heading[steps],
                name=f"tour-{tour:05d}",
                about={"tour": tour},
            )
        )
    from sim_runner.embedded import EmbeddedEnv

    camera = SimCamera(**data.manifest["camera"])
    codec = {"substeps": substeps, "crf": crf, "chroma": chroma}
    noise = float(data.manifest.get("config", {}).get("look_noise", 0.0))
    world = str(data.manifest.get("config", {}).get("world") or "classic")
    source = {"tours": str(tours_dir), "look_noise": noise, "world": world}
    env = EmbeddedEnv(camera=camera, cache_houses=1, look_noise=noise, world=world)
    try:
        return _export(walks, env, Path(out_dir), fps, rate, codec, one_file, progress, source)
    finally:
        env.close()


def replay_episode(env: Any, record: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N + 1, 2) positions and (N + 1,) headings of an eval episode (an EpisodeRecord of
    episodes.jsonl), its actions replayed in env from its start; ValueError when the replay
    leaves the path the run recorded (another simulator or agent size made the run)."""
    env.load(record.scene_id)
    x, y, h = record.start
    env.reset(AgentState(float(x), float(y), float(h)))
    xy, heading = [env.state.xy], [env.state.heading_rad]
    for action in record.actions:
        state = env.step(action).state
        xy.append(state.xy)
        heading.append(state.heading_rad)
    path, replayed = np.asarray(record.path_xy, np.float64), np.asarray(xy)
    if path.shape != replayed.shape or not np.allclose(path, replayed, atol=1e-6):
        raise ValueError(
            f"episode {record.episode_id}: replaying its actions does not follow the path "
            "its run recorded (was the run made with another simulator or agent radius?)"
        )
    return replayed, np.asarray(heading)


def export_episodes(
    run_dir: str | Path,
    out_dir: str | Path,
    episodes: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    fps: float = DEFAULT_FPS,
    substeps: int = 6,
    crf: int = 0,
    chroma: str = "yuv444p",
    one_file: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write episodes of an ``eval`` run folder (ids and methods, default all) as MP4 + COCO
    JSON to out_dir, one pair per episode and method (vlv-test-00012.mp4), or one_file
    (episodes.mp4). Returns the manifest written to out_dir/export.json."""
    from sim_runner.embedded import EmbeddedEnv
    from sim_runner.report import read_jsonl

    run = Path(run_dir)
    summary_path, records_path = run / "summary.json", run / "episodes.jsonl"
    if not records_path.is_file() or not summary_path.is_file():
        raise ValueError(f"{run}: not an eval run folder (no episodes.jsonl and summary.json)")
    try:
        config = json.loads(summary_path.read_text()).get("config", {})
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"{summary_path}: not a run summary ({exc})") from None
    if config.get("simulator", "embedded") != "embedded":
        raise ValueError(
            f"{run}: only episodes run in the embedded simulator can be exported "
            f"(this run's: {config.get('simulator')})"
        )
    rate = _check_codec(fps, substeps, crf, chroma)
    try:
        records = read_jsonl(records_path)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{records_path}: not a readable episodes file ({exc})") from None
    chosen = [
        r
        for r in records
        if (episodes is None or r.episode_id in episodes)
        and (methods is None or r.method in methods)
    ]
    for label, wanted, have in (
        ("episode", episodes, {r.episode_id for r in records}),
        ("method", methods, {r.method for r in records}),
    ):
        missing = sorted(set(wanted or ()) - have)
        if missing:
            raise ValueError(f"{run} has no {label} {missing[0]!r} ({len(have)} in the run)")
    if not chosen:
        raise ValueError(f"{run}: no episode of the methods asked for")
    try:
        camera = SimCamera(**config["camera"]) if "camera" in config else SimCamera()
        noise = float(config.get("look_noise") or 0.0)
        world = str(config.get("world") or "classic")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{summary_path}: a camera or look_noise it cannot be ({exc})") from None
    codec = {"substeps": substeps, "crf": crf, "chroma": chroma}
    source = {"run": str(run), "look_noise": noise, "world": world}
    # One env replays the episodes and films them: each house is generated once.
    env = EmbeddedEnv(camera=camera, cache_houses=1, look_noise=noise, world=world)
    try:
        walks = []
        for r in chosen:
            xy, heading = replay_episode(env, r)
            about = {k: getattr(r, k) for k in ("episode_id", "method", "category", "success")}
            about["spl"] = r.spl
            name = f"{r.method}-{r.episode_id}".replace("/", "_").replace(":", "_")
            walks.append(Walk(r.scene_id, xy, heading, name, about))
        return _export(walks, env, Path(out_dir), fps, rate, codec, one_file, progress, source)
    finally:
        env.close()


def _export(
    walks: list[Walk],
    env: Any,
    out: Path,
    fps: float,
    rate: float,
    codec: dict[str, Any],
    one_file: bool,
    progress: bool,
    source: dict[str, Any],
) -> dict[str, Any]:
    """Render the walks in env (an EmbeddedEnv of the right camera and look_noise) and encode
    them into out; write and return the manifest export.json."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    entries = _write_videos(walks, env, out, rate, codec, one_file, progress)
    manifest = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_VERSION,
        **source,
        "fps": fps,
        "substeps": codec["substeps"],
        "frame_rate": rate,
        "crf": codec["crf"],
        "chroma": codec["chroma"],
        "camera": asdict(env.camera),
        "videos": entries,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _write_videos(
    walks: list[Walk],
    env: Any,
    out: Path,
    rate: float,
    codec: dict[str, Any],
    one_file: bool,
    progress: bool,
) -> list[dict[str, Any]]:
    """Render and encode the walks (one file each, or one_file); their manifest entries.
    codec: substeps (frames per recorded pose), crf and chroma (the pixel format)."""
    substeps, camera = codec["substeps"], env.camera
    entries: list[dict[str, Any]] = []
    writer: VideoWriter | None = None
    results: list[dict[str, Any]] = []
    stem = "tours" if walks and "tour" in walks[0].about else "episodes"
    for walk in tqdm(walks, desc="export", unit="video", disable=not progress):
        env.load(walk.scene)
        if writer is None or not one_file:
            name = stem if one_file else walk.name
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
        for x, y, heading in _poses(walk, substeps):
            obs = env.view((x, y), heading)
            results.extend(coco_results(obs, writer.frames))
            writer.add(obs.rgb)
        entries.append(
            {
                **walk.about,
                "scene": walk.scene,
                "steps": len(walk.xy),
                "video": writer.path.name,
                "detections": writer.path.with_suffix(".json").name,
                "first_frame": first,
                "frames": writer.frames - first,
                "step_frames": [first + k * substeps for k in range(len(walk.xy))],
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
