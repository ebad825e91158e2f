"""``python -m sim_runner videos``: learn from walkthrough videos.

    python -m sim_runner videos ingest walkthroughs/ --detections detections/ --out data/videos
    python -m sim_runner videos ingest tour.mp4 --detector mypkg.detect:run --out data/videos
    python -m sim_runner videos export data/tours --out data/tour-videos
    python -m sim_runner videos export runs/eval-quick --episodes test-00003 --out clips
    python -m sim_runner train --videos data/videos --active data/active --out data/train-videos

``ingest`` (sim_runner.learning.videos.ingest) turns video files and a detector's output into a
dataset ``train --videos`` reads; ``export`` (sim_runner.learning.videos.export) writes rendered
tours, or an eval run's episodes, as MP4 files with an ideal detector's COCO JSON, to try the
video path without downloads or to watch an episode.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.learning.labels.rewards import DEFAULT_MIN_AREA, DEFAULT_MIN_SCORE, RewardRule
from sim_runner.learning.videos.coco_check import DEFAULT_MAX_FILE_MB, read_json
from sim_runner.learning.videos.detections import (
    DEFAULT_CLASS_MAP,
    DetectionsError,
    labels_from,
    parse_per_class,
)
from sim_runner.learning.videos.ingest import DEFAULT_MEMORY_MB
from sim_runner.learning.videos.read import DEFAULT_FPS, ReadConfig
from sim_runner.options import options_from

NAME = "videos"
HELP = "ingest walkthrough videos, or export tours as videos"
DESCRIPTION = (
    "Learn from walkthrough videos: ingest video files and a detector's output, or export "
    "rendered tours (or an eval run's episodes) as videos. Each subcommand has its own --help."
)
EXAMPLES = (
    "python -m sim_runner videos ingest walkthroughs/ --detections detections/ --out data/videos",
    "python -m sim_runner videos export data/tours --out data/tour-videos",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``videos`` command's subcommands, ``ingest`` and ``export``, and their options."""
    sub = p.add_subparsers(
        dest="videos_command",
        metavar="{ingest,export}",
        required=True,
        help="ingest: video files to a dataset; export: rendered tours to video files",
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=p.formatter_class),
    )
    _ingest_parser(sub)
    _export_parser(sub)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: ``ingest`` or ``export``."""
    return {"ingest": ingest, "export": export}[args.videos_command](args)


def _ingest_parser(sub: Any) -> None:
    q = sub.add_parser(
        "ingest",
        help="decode videos into a dataset `train --videos` reads",
        description="Decode walkthrough videos (any format FFmpeg reads) into a dataset: frames "
        "resampled to a robot's step rate, centre-cropped and resized, split at shot cuts and "
        "where a frame is too dark or blurred; per frame, the detector's verdict per class. A "
        "file that cannot be used is reported and skipped; the exit status is 1 when any was.",
    )
    q.add_argument("videos", nargs="+", type=Path, help="video files, or folders of them")
    q.add_argument("--out", type=Path, required=True, help="dataset folder (replaced)")
    q.add_argument(
        "--fps",
        type=float,
        default=DEFAULT_FPS,
        help="frames kept per second of video (default %(default)g: one 0.25 m step apart for a "
        "camera walking 1 m/s)",
    )
    q.add_argument("--size", type=int, default=128, help="side of the kept square frames (px)")
    q.add_argument("--hfov", type=float, default=90.0, help="the crop's HFOV, recorded (degrees)")
    defaults = ReadConfig()
    _add_all(
        q,
        (
            ("--min-brightness", float, defaults.min_brightness,
             "drop frames whose mean luma is below this, 0-1 (default %(default)g)"),
            ("--max-blur", float, defaults.max_blur,
             "drop frames blurrier than this, 0 sharp to 1 (default %(default)g)"),
            ("--cut-threshold", float, defaults.cut_threshold,
             "colour-histogram distance between frames that starts a new shot (default "
             "%(default)g)"),
        ),
    )  # fmt: skip
    _limit_options(
        q.add_argument_group(
            "memory and limits (a video or detections file past a limit is skipped)"
        )
    )
    _detection_options(q.add_argument_group("detections (one of --detections or --detector)"))


def _add_all(g: Any, options: tuple[tuple[str, type, Any, str], ...]) -> None:
    """Add each (flag, type, default, help) option to the parser or group g."""
    for flag, kind, default, text in options:
        g.add_argument(flag, type=kind, default=default, help=text)


def _limit_options(g: Any) -> None:
    defaults = ReadConfig()
    _add_all(
        g,
        (
            ("--memory-mb", float, DEFAULT_MEMORY_MB,
             "frames held at once, MB: frames go to the dataset's shards as they are kept "
             "(default %(default)g)"),
            ("--max-frame-pixels", int, defaults.max_frame_pixels,
             "most pixels a video frame may have (default %(default)d: 8K UHD, 7680x4320)"),
            ("--max-frames", int, defaults.max_frames,
             "most frames a video may have (default %(default)d)"),
            ("--max-detections-mb", float, DEFAULT_MAX_FILE_MB,
             "largest detections file read, MB (default %(default)g)"),
        ),
    )  # fmt: skip


def _detection_options(d: Any) -> None:
    d.add_argument(
        "--detections",
        type=Path,
        help="COCO results JSON of the video, or a folder of <video name>.json, one per video",
    )
    d.add_argument(
        "--images",
        type=Path,
        help="a COCO file whose 'images' name each image id's frame by file name (default: "
        "image ids are 0-based frame indices, unless the detections file lists its images)",
    )
    d.add_argument(
        "--first-frame-number",
        type=int,
        default=1,
        help="the number in the first frame's file name (ffmpeg's %%06d.png: 1)",
    )
    d.add_argument("--detector", help="module:function run on the kept frames (see docs/videos.md)")
    d.add_argument(
        "--labels",
        type=Path,
        help="the detector's label set: COCO 'categories' [{id, name}] (default COCO 2017's)",
    )
    d.add_argument(
        "--class-map",
        help="detector names of the five classes, e.g. 'sofa=couch,table=dining_table' "
        f"(default COCO's: {', '.join(f'{k}={v}' for k, v in DEFAULT_CLASS_MAP.items())})",
    )
    d.add_argument(
        "--min-score",
        default=str(DEFAULT_MIN_SCORE),
        help="least score of a detection that counts: one value or per class, 'bed=0.6,...' "
        "(default %(default)s)",
    )
    d.add_argument(
        "--min-area",
        help="fraction of the view a class's detections must cover to reward it: one value or "
        "per class (default "
        + ", ".join(f"{c} {DEFAULT_MIN_AREA[c]:.3f}" for c in CATEGORIES)
        + ")",
    )


def _export_parser(sub: Any) -> None:
    q = sub.add_parser(
        "export",
        help="write rendered tours or an eval run's episodes as MP4 videos with an ideal "
        "detector's COCO JSON",
    )
    q.add_argument(
        "source",
        type=Path,
        help="a tours dataset, or an eval run folder (its episodes replayed), of the embedded "
        "simulator",
    )
    q.add_argument("--out", type=Path, required=True, help="output folder")
    q.add_argument("--fps", type=float, default=DEFAULT_FPS, help="robot steps per second of video")
    q.add_argument("--substeps", type=int, default=6, help="video frames per step")
    q.add_argument(
        "--crf", type=int, default=0, help="H.264 quality, 0 lossless (default) to 51; a phone: 18"
    )
    q.add_argument(
        "--chroma",
        choices=["yuv444p", "yuv420p"],
        default="yuv444p",
        help="pixel format: colour at full resolution, or at half (what phones and players use)",
    )
    q.add_argument("--tours-ids", help="tours dataset: which tours, e.g. '0,3,7' (default all)")
    q.add_argument(
        "--episodes", help="eval run: which episodes, e.g. 'test-00003,test-00007' (default all)"
    )
    q.add_argument("--methods", help="eval run: which methods, e.g. 'vlv' (default all)")
    q.add_argument(
        "--one-file", action="store_true", help="all of them in one video, joined end to end"
    )


def _class_map(text: str | None) -> dict[str, str] | None:
    if text is None:
        return None
    out = {}
    for part in text.split(","):
        name, _, target = part.partition("=")
        if target.strip() not in CATEGORIES:
            raise ValueError(
                f"--class-map: {part!r} must map a detector name to one of {', '.join(CATEGORIES)}"
            )
        out[name.strip()] = target.strip()
    return out


def _labels(path: Path | None) -> dict[int, str] | None:
    """--labels: a COCO file's "categories", or a bare categories list."""
    if path is None:
        return None
    try:
        found = read_json(path)
    except DetectionsError as exc:
        raise ValueError(f"--labels {exc}") from exc
    return labels_from(found.get("categories") if isinstance(found, dict) else found, path)


def ingest(args: argparse.Namespace) -> int:
    """Ingest args.videos; print a summary; 1 when any file was skipped, 2 on bad options."""
    from sim_runner.learning.videos.ingest import DetectionSource, ingest_videos

    try:
        if args.detections is not None and args.detector is not None:
            raise ValueError("give --detections or --detector, not both")
        if args.detections is not None and not args.detections.exists():
            raise ValueError(f"--detections {args.detections}: no such file or folder")
        config = options_from(ReadConfig, args)  # min_segment_frames: its default
        rule = RewardRule(
            min_score=parse_per_class(
                args.min_score, dict.fromkeys(CATEGORIES, DEFAULT_MIN_SCORE), "--min-score"
            ),
            min_area=parse_per_class(args.min_area, DEFAULT_MIN_AREA, "--min-area")
            if args.min_area
            else dict(DEFAULT_MIN_AREA),
        )
        source = DetectionSource(
            path=args.detections,
            images=args.images,
            first_frame_number=args.first_frame_number,
            detector=args.detector,
            labels=_labels(args.labels),
            class_map=_class_map(args.class_map),
            max_mb=args.max_detections_mb,
        )
        if not args.max_detections_mb > 0:
            raise ValueError(f"--max-detections-mb must be > 0, got {args.max_detections_mb}")
        if args.detector is not None:
            from sim_runner.learning.videos.detections import load_detector

            load_detector(args.detector)  # fail before decoding anything
    except (ValueError, DetectionsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        manifest, skipped = ingest_videos(
            args.videos, args.out, config, rule, source, args.hfov, memory_mb=args.memory_mb
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: --out {args.out}: cannot write the dataset there ({exc})", file=sys.stderr)
        return 2
    if manifest is None:
        print(f"error: none of the {len(skipped)} videos could be ingested", file=sys.stderr)
        return 1
    from sim_runner.learning.tours.data import load_tours

    wall = time.perf_counter() - t0
    videos = load_tours(args.out)
    rewards = reward_counts(videos.det_area, manifest["detections"]["min_area"])
    print(ingest_summary(manifest, wall, rewards))
    if source.kind == "none":
        print(
            "warning: no detections (--detections or --detector): every reward is 0, and a "
            "value learned from this dataset learns nothing",
            file=sys.stderr,
        )
    return 1 if skipped else 0


def ingest_summary(manifest: dict[str, Any], wall_s: float, rewards: dict[str, int]) -> str:
    """One paragraph on an ingested dataset; rewards: frames rewarding each class."""
    shards = manifest["videos"]
    decoded = sum(s["counts"]["decoded"] for s in shards)
    dropped = {
        k: sum(s["counts"][k] for s in shards)
        for k in ("dark", "blurred", "short_segments_dropped")
    }
    duration = sum(s["source"].get("duration_s") or 0.0 for s in shards)
    cfg = manifest["config"]
    rewarded = ", ".join(f"{c} {n}" for c, n in rewards.items())
    return (
        f"ingested {len(shards)} videos ({duration / 60:.1f} min, {decoded} frames decoded) into "
        f"{manifest['tours']} segments and {manifest['steps']} frames at {cfg['fps']:g}/s, "
        f"{cfg['size']}x{cfg['size']}; dropped {dropped['dark']} dark and {dropped['blurred']} "
        f"blurred frames and {dropped['short_segments_dropped']} short segments; detections "
        f"({manifest['detections']['source']}) reward frames: {rewarded}; "
        f"{len(manifest['skipped'])} skipped; {wall_s:.1f} s wall, "
        f"{decoded / max(wall_s, 1e-9):.0f} frames/s."
    )


def _names(text: str | None) -> list[str] | None:
    return None if not text else [t.strip() for t in text.split(",") if t.strip()]


def export(args: argparse.Namespace) -> int:
    """Export the tours or episodes as videos; print where they went."""
    from sim_runner.learning.videos.export import export_episodes, export_tours

    codec = {"fps": args.fps, "substeps": args.substeps, "crf": args.crf, "chroma": args.chroma}
    try:
        if (args.source / "episodes.jsonl").is_file():
            if args.tours_ids:
                raise ValueError("--tours-ids is for a tours dataset; an eval run takes --episodes")
            what = "episodes"
            manifest = export_episodes(
                args.source,
                args.out,
                episodes=_names(args.episodes),
                methods=_names(args.methods),
                one_file=args.one_file,
                **codec,
            )
        else:
            if args.episodes or args.methods:
                raise ValueError(
                    f"--episodes and --methods are for an eval run folder; {args.source} has "
                    "no episodes.jsonl"
                )
            ids = None
            if args.tours_ids:
                try:
                    ids = [int(t) for t in args.tours_ids.split(",")]
                except ValueError:
                    raise ValueError(
                        "--tours-ids: expected tour numbers such as '0,3,7', got "
                        f"{args.tours_ids!r}"
                    ) from None
            what = "tours"
            manifest = export_tours(
                args.source, args.out, tours=ids, one_file=args.one_file, **codec
            )
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    frames = sum(v["frames"] for v in manifest["videos"])
    files = len({v["video"] for v in manifest["videos"]})
    print(
        f"wrote {files} videos ({len(manifest['videos'])} {what}, {frames} frames at "
        f"{manifest['frame_rate']:g} frames/s) and their COCO detections to {args.out} in "
        f"{manifest['wall_s']:.0f} s; list: {args.out / 'export.json'}"
    )
    return 0


def reward_counts(det_area: np.ndarray, min_area: dict[str, float]) -> dict[str, int]:
    """Frames rewarding each class under the reward rule (for summaries and tests)."""
    from sim_runner.learning.labels.rewards import area_rewards

    rewards = area_rewards(det_area, min_area).reshape(-1, len(CATEGORIES))
    return {c: int(rewards[:, k].sum()) for k, c in enumerate(CATEGORIES)}
