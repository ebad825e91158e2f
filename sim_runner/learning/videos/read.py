"""Reading a walkthrough video: decode, resample to a step rate, crop, drop frames, split at cuts.

The decoder is PyAV (FFmpeg's libraries): it gives every frame's presentation time exactly and
decodes on several threads; benchmarks/bench_videos.py measures it against OpenCV's FFmpeg
backend. Every frame of the file is decoded once, in order:

- **Cuts.** Each decoded frame's colour histogram (HSV, 12 x 4 x 4 bins, on a 64-pixel-wide
  copy: the nearest source pixels of a grid 128 pixels wide, read from the decoded 4:2:0
  planes, or from FFmpeg's nearest-pixel scaler for other pixel formats, then 2 x 2 averaging,
  which reads a fraction of the pixels an area filter reads and is less noisy than nearest
  pixels alone) is
  compared with the previous frame's (Bhattacharyya distance); above
  ``cut_threshold`` a new shot starts. Camera motion at video rates moves the histogram
  little, a cut to another room or house moves it a lot (the distributions are in
  benchmarks/README.md, against PySceneDetect's content detector).
- **Resampling.** A shot is sampled at ``fps`` from its first frame: the first frame whose
  time reaches each tick (within half a source frame) is kept. The default, 4 frames/s, puts
  consecutive frames about one 0.25 m robot step apart for a camera walking 1 m/s (a
  real-estate walkthrough's pace); a faster walk wants a higher rate.
- **Crop and size.** The centre square of the frame (its shorter side), resized (area
  interpolation, by FFmpeg's scaler) to ``size`` pixels: the robot's square camera.
- **Frames no robot would see.** A kept frame darker than ``min_brightness`` (mean luma, 0-1)
  or blurrier than ``max_blur`` (the no-reference blur of Crete et al. 2007 on the sized frame,
  0 sharp to 1 flat; a blank wall counts as sharp) is dropped, and the shot is split there, so
  no transition spans the gap. Rendered views score 0.05-0.19; a Gaussian blur of 1.5 pixels
  or a 9-pixel motion streak scores above 0.5 on 95% of them.
- Shots with fewer than ``min_segment_frames`` kept frames are dropped, and a shot is split
  every MAX_SEGMENT_FRAMES kept frames (a frame's step within its segment is an int16).

**Streaming.** Kept frames are handed on as soon as their shot has ``min_segment_frames`` of
them (stream_video's ``on_kept``), so a caller that writes them out holds none: memory does not
grow with the video's length. read_video collects them, for short videos and tests.

**Limits.** A stream whose frames have more than ``max_frame_pixels`` pixels (default 8K UHD,
7680 x 4320) is refused before any frame is decoded; one with more than ``max_frames`` frames
(default ten million, 93 hours at 30 frames/s) is refused as soon as its container lists them
or the decoder passes them.

A file that cannot be opened or decoded, or that ends before the frames its container lists
(a truncated download), raises :class:`VideoError` naming it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from sim_runner.learning.videos.measures import (
    blur_score,
    brightness,
    cut_distance,
    cut_histogram,
)
from sim_runner.learning.videos.y4m import y4m_claim

#: The walking speed and step length the default rate assumes: 1 m/s / 0.25 m = 4 frames/s.
WALKING_SPEED_M_S = 1.0
STEP_M = 0.25
DEFAULT_FPS = WALKING_SPEED_M_S / STEP_M
_CUT_WIDTH = 64  # px: the copy the cut histogram is computed on (sampled at twice this)
#: The most kept frames in one segment (its frames' step numbers are int16).
MAX_SEGMENT_FRAMES = 2**15 - 1


class VideoError(ValueError):
    """A video file that cannot be used; the message names the file."""


@dataclass(frozen=True)
class ReadConfig:
    """How a video becomes frames (recorded in the dataset's manifest)."""

    fps: float = DEFAULT_FPS
    size: int = 128
    min_brightness: float = 0.10
    max_blur: float = 0.45
    cut_threshold: float = 0.40
    min_segment_frames: int = 2
    max_frame_pixels: int = 7680 * 4320
    max_frames: int = 10_000_000

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"the frame rate must be a positive number, got {self.fps}")
        if not 16 <= self.size <= 1024:
            raise ValueError(f"the frame size must be in [16, 1024] pixels, got {self.size}")
        if not 0.0 <= self.min_brightness < 1.0:
            raise ValueError(f"min_brightness must be in [0, 1), got {self.min_brightness}")
        if not 0.0 < self.max_blur <= 1.0:
            raise ValueError(f"max_blur must be in (0, 1], got {self.max_blur}")
        if not self.cut_threshold > 0:
            raise ValueError(f"cut_threshold must be > 0, got {self.cut_threshold}")
        if self.min_segment_frames < 2:
            raise ValueError("min_segment_frames must be >= 2 (a transition needs two frames)")
        if self.max_frame_pixels < 4 or self.max_frames < self.min_segment_frames:
            raise ValueError(
                f"max_frame_pixels ({self.max_frame_pixels}) must be >= 4 and max_frames "
                f"({self.max_frames}) >= min_segment_frames"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- the file ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Crop:
    """The centre square of a source frame, in source pixels."""

    x0: int
    y0: int
    side: int

    @classmethod
    def centre(cls, width: int, height: int) -> Crop:
        side = min(width, height)
        return cls((width - side) // 2, (height - side) // 2, side)


@dataclass
class VideoFrames:
    """What read_video keeps of one file: T frames in S segments, time order.

    frames (T, size, size, 3) uint8 RGB; source_index (T,) int64, each frame's index in the
    file's decode order (what a detector's image ids count); time_s (T,) float64, its
    presentation time; segment (T,) int64 in [0, S), segments numbered in time order.
    info: the file's codec, width, height, frame rate, listed and decoded frames, duration;
    counts: decoded, sampled, kept, dark, blurred, cuts, short segments dropped.
    """

    path: Path
    info: dict[str, Any]
    crop: Crop
    frames: np.ndarray
    source_index: np.ndarray
    time_s: np.ndarray
    segment: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def segments(self) -> int:
        return int(self.segment.max()) + 1 if len(self.segment) else 0


#: Called with (source_index, full-resolution RGB frame) for each kept frame, in order.
FrameHook = Callable[[int, np.ndarray], None]


def require_av() -> Any:
    """The av module (PyAV); ImportError naming the extra that installs it."""
    try:
        import av
    except ImportError as exc:
        raise ImportError(
            "reading and writing videos needs PyAV: pip install -e '.[videos]' from the "
            "repository root"
        ) from exc
    return av


def _open(path: Path) -> Any:
    av = require_av()
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        why = y4m_claim(path) or exc  # FFmpeg refuses huge Y4M frames with EBUSY, no size named
        raise VideoError(f"{path}: not a readable video ({why})") from exc
    if not container.streams.video:
        container.close()
        raise VideoError(f"{path}: has no video stream")
    return container


def probe(path: str | Path) -> dict[str, Any]:
    """The file's video stream: codec, width, height, fps, listed frames, duration_s."""
    path = Path(path)
    container = _open(path)
    try:
        return _stream_info(container.streams.video[0], container)
    finally:
        container.close()


def _stream_info(stream: Any, container: Any) -> dict[str, Any]:
    rate = stream.average_rate or stream.guessed_rate
    duration = None
    if stream.duration is not None and stream.time_base is not None:
        duration = float(stream.duration * stream.time_base)
    elif container.duration is not None:
        duration = container.duration / 1e6
    return {
        "codec": stream.codec_context.name,
        "width": int(stream.codec_context.width),
        "height": int(stream.codec_context.height),
        "fps": float(rate) if rate else None,
        "frames_listed": int(stream.frames or 0),
        "duration_s": duration,
    }


#: Called with (source_index, time_s, segment, sized RGB frame) for each frame that is kept,
#: once its segment is long enough, in order; segments numbered from 0 in time order.
KeptHook = Callable[[int, float, int, np.ndarray], None]


@dataclass
class StreamedVideo:
    """What stream_video learnt of a file: info (codec, width, height, fps, listed and decoded
    frames, duration), crop, counts (decoded, sampled, kept, dark, blurred, cuts, short
    segments dropped) and the number of segments handed on."""

    path: Path
    info: dict[str, Any]
    crop: Crop
    counts: dict[str, int]
    segments: int


def stream_video(
    path: str | Path,
    on_kept: KeptHook,
    config: ReadConfig | None = None,
    on_frame: FrameHook | None = None,
    progress: bool = True,
) -> StreamedVideo:
    """Decode path, handing each frame the config keeps to on_kept (see the module docstring);
    holds no kept frame itself. on_frame: called with each kept frame's source index and
    full-resolution RGB (for a detector run in-process, before the crop), as it is kept.
    VideoError when the file cannot be used."""
    av = require_av()
    config = config or ReadConfig()
    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        info = _stream_info(stream, container)
        crop = _check_limits(path, info, config)
        segments = _Segments(config.min_segment_frames, on_kept)
        reader = _Sampler(config, crop, info["width"], info["height"], info["fps"], on_frame)
        reader.segments = segments
        total = info["frames_listed"] or None
        bar = tqdm(total=total, desc=path.name, unit="frame", disable=not progress, leave=False)
        try:
            for frame in container.decode(stream):
                if reader.decoded >= config.max_frames:
                    raise VideoError(
                        f"{path}: more than {config.max_frames} frames (the most a video may "
                        "have: --max-frames)"
                    )
                reader.add(frame)
                bar.update(1)
        except av.error.FFmpegError as exc:
            raise VideoError(
                f"{path}: damaged after {reader.decoded} decoded frames ({exc})"
            ) from exc
        finally:
            bar.close()
    finally:
        container.close()
    listed = info["frames_listed"]
    if reader.decoded == 0:
        raise VideoError(f"{path}: no frame could be decoded")
    if listed and reader.decoded < listed:
        raise VideoError(
            f"{path}: truncated: {reader.decoded} of the {listed} frames its container "
            "lists could be decoded"
        )
    segments.end()
    info["frames_decoded"] = reader.decoded
    counts = {
        "decoded": reader.decoded,
        **reader.counts,
        "kept": segments.kept,
        "short_segments_dropped": segments.dropped,
    }
    return StreamedVideo(path, info, crop, counts, segments.confirmed)


def _check_limits(path: Path, info: dict[str, Any], config: ReadConfig) -> Crop:
    """The stream's crop; VideoError when its frames are too small or too large, or its
    container lists more frames than config allows."""
    width, height = info["width"], info["height"]
    if width < 2 or height < 2:
        raise VideoError(f"{path}: a video stream of {width}x{height} pixels")
    if width * height > config.max_frame_pixels:
        raise VideoError(
            f"{path}: {width}x{height} frames, over the limit of {config.max_frame_pixels} "
            "pixels a frame (--max-frame-pixels)"
        )
    if info["frames_listed"] > config.max_frames:
        raise VideoError(
            f"{path}: {info['frames_listed']} frames, more than the {config.max_frames} a video "
            "may have (--max-frames)"
        )
    return Crop.centre(width, height)


def read_video(
    path: str | Path,
    config: ReadConfig | None = None,
    on_frame: FrameHook | None = None,
    progress: bool = True,
) -> VideoFrames:
    """stream_video's kept frames collected in memory (for short videos and tests)."""
    config = config or ReadConfig()
    rows: list[tuple[int, float, int, np.ndarray]] = []
    done = stream_video(path, lambda *row: rows.append(row), config, on_frame, progress)
    s = config.size
    return VideoFrames(
        path=done.path,
        info=done.info,
        crop=done.crop,
        frames=np.stack([r[3] for r in rows]) if rows else np.zeros((0, s, s, 3), np.uint8),
        source_index=np.asarray([r[0] for r in rows], np.int64),
        time_s=np.asarray([r[1] for r in rows], np.float64),
        segment=np.asarray([r[2] for r in rows], np.int64),
        counts=done.counts,
    )


class _Segments:
    """Kept frames passed on to on_kept once their segment has min_frames of them; a segment
    that ends shorter is dropped, one that reaches MAX_SEGMENT_FRAMES is split."""

    def __init__(
        self, min_frames: int, on_kept: KeptHook, longest: int = MAX_SEGMENT_FRAMES
    ) -> None:
        self.min_frames, self.on_kept, self.longest = min_frames, on_kept, longest
        self.pending: list[tuple[int, float, np.ndarray]] = []
        self.run = 0  # frames handed on of the current segment (0: not confirmed)
        self.confirmed = self.kept = self.dropped = 0

    def end(self) -> None:
        """The current segment ends."""
        if self.pending:
            self.dropped += 1
        self.pending, self.run = [], 0

    def add(self, j: int, t: float, new_segment: bool, rgb: np.ndarray) -> None:
        if new_segment or self.run >= self.longest:
            self.end()
        if self.run:
            self.on_kept(j, t, self.confirmed - 1, rgb)
            self.run += 1
            self.kept += 1
            return
        self.pending.append((j, t, rgb))
        if len(self.pending) < self.min_frames:
            return
        self.confirmed += 1
        for row in self.pending:
            self.on_kept(row[0], row[1], self.confirmed - 1, row[2])
        self.run = len(self.pending)
        self.kept += self.run
        self.pending = []


_PLANAR_420 = ("yuv420p", "yuvj420p")


def _plane(plane: Any) -> np.ndarray:
    """A decoded frame's plane as an (height, width) uint8 view (no copy)."""
    rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
    return rows[:, : plane.width]


def _nearest_grid(
    width: int, height: int, grid_w: int, grid_h: int
) -> tuple[np.ndarray, ...] | None:
    """Row and column indices of a grid_w x grid_h nearest-pixel grid over a width x height
    4:2:0 frame, for its luma and its chroma planes (the chroma at half the grid: grid_w and
    grid_h are even); None when the frame is smaller than the grid."""
    if width < grid_w or height < grid_h:
        return None

    def centres(n_out: int, n_in: int) -> np.ndarray:
        return np.minimum(((np.arange(n_out) + 0.5) * n_in / n_out).astype(np.intp), n_in - 1)

    half_w, half_h = (width + 1) // 2, (height + 1) // 2
    rows, cols = centres(grid_h, height), centres(grid_w, width)
    return rows, cols, centres(grid_h // 2, half_h), centres(grid_w // 2, half_w)


class _Sampler:
    """read_video's state over the decoded frames of one file."""

    def __init__(
        self,
        config: ReadConfig,
        crop: Crop,
        width: int,
        height: int,
        rate: float | None,
        on_frame: FrameHook | None,
    ) -> None:
        self.config, self.crop, self.on_frame = config, crop, on_frame
        self.rate = rate or 30.0
        scale = config.size / crop.side
        # Resize the whole frame so its shorter side is `size`, then take the centre square.
        self.scaled = (
            max(config.size, round(width * scale)),
            max(config.size, round(height * scale)),
        )
        cut_h = max(2, round(_CUT_WIDTH * height / width))
        self.cut_size = (_CUT_WIDTH, cut_h)
        self.cut_sample = (2 * _CUT_WIDTH, 2 * cut_h)
        # Nearest source pixels of that grid, for luma and (at half the grid) for chroma.
        self.grid = _nearest_grid(width, height, *self.cut_sample)
        self.decoded = 0
        self.prev_hist: np.ndarray | None = None
        self.next_tick = -math.inf
        self.half_frame_s = 0.0
        self.last_time: float | None = None
        self.broken = True  # the next kept frame starts a new segment
        self.segments: _Segments | None = None
        self.counts = {"cuts": 0, "sampled": 0, "dark": 0, "blurred": 0}

    def _time(self, frame: Any) -> float:
        t = frame.time
        if t is None:  # no timestamp: count frames at the stream's nominal rate
            return self.decoded / self.rate
        return float(t)

    def add(self, frame: Any) -> None:
        j, t = self.decoded, self._time(frame)
        self.decoded += 1
        if self.last_time is not None and t > self.last_time:
            self.half_frame_s = 0.5 * (t - self.last_time)
        self.last_time = t
        hist = cut_histogram(cv2.resize(self._cut_sample(frame), self.cut_size, cv2.INTER_AREA))
        if (
            self.prev_hist is not None
            and cut_distance(self.prev_hist, hist) > self.config.cut_threshold
        ):
            self.counts["cuts"] += 1
            self.broken = True
            self.next_tick = -math.inf
        self.prev_hist = hist
        if self.next_tick == -math.inf:
            self.next_tick = t
        if t < self.next_tick - max(self.half_frame_s, 1e-6):
            return
        while self.next_tick <= t + max(self.half_frame_s, 1e-6):
            self.next_tick += 1.0 / self.config.fps
        self.counts["sampled"] += 1
        self._keep(j, t, frame)

    def _cut_sample(self, frame: Any) -> np.ndarray:
        """The frame's nearest pixels on a grid twice the cut copy's size, as RGB.

        An area filter over the whole frame costs a fifth of a 720p frame's decoding. From a
        4:2:0 frame (what cameras and phones record) the grid's pixels are read straight from
        the decoded planes and only they are converted (BT.601, OpenCV's I420); any other pixel
        format goes through FFmpeg's scaler with nearest pixels."""
        w, h = self.cut_sample
        if frame.format.name in _PLANAR_420 and self.grid is not None:
            rows, cols, rows_c, cols_c = self.grid
            luma, u, v = (_plane(p) for p in frame.planes[:3])
            # Rows first, then columns: 3x faster than one 2-D fancy index over the plane.
            i420 = np.concatenate(
                [
                    luma[rows][:, cols].ravel(),
                    u[rows_c][:, cols_c].ravel(),
                    v[rows_c][:, cols_c].ravel(),
                ]
            )
            return cv2.cvtColor(i420.reshape(h * 3 // 2, w), cv2.COLOR_YUV2RGB_I420)
        return frame.to_ndarray(width=w, height=h, format="rgb24", interpolation="POINT")

    def _keep(self, j: int, t: float, frame: Any) -> None:
        c, s = self.config, self.config.size
        scaled = frame.to_ndarray(
            width=self.scaled[0], height=self.scaled[1], format="rgb24", interpolation="AREA"
        )
        x0 = (scaled.shape[1] - s) // 2
        y0 = (scaled.shape[0] - s) // 2
        rgb = np.ascontiguousarray(scaled[y0 : y0 + s, x0 : x0 + s])
        if brightness(rgb) < c.min_brightness:
            self.counts["dark"] += 1
            self.broken = True
            return
        if blur_score(rgb) > c.max_blur:
            self.counts["blurred"] += 1
            self.broken = True
            return
        new_segment, self.broken = self.broken, False
        if self.on_frame is not None:
            self.on_frame(j, frame.to_ndarray(format="rgb24"))
        assert self.segments is not None
        self.segments.add(j, t, new_segment, rgb)
