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
- Shots with fewer than ``min_segment_frames`` kept frames are dropped.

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

#: The walking speed and step length the default rate assumes: 1 m/s / 0.25 m = 4 frames/s.
WALKING_SPEED_M_S = 1.0
STEP_M = 0.25
DEFAULT_FPS = WALKING_SPEED_M_S / STEP_M
_CUT_WIDTH = 64  # px: the copy the cut histogram is computed on (sampled at twice this)
_HIST_BINS = (12, 4, 4)
_BLUR_TAPS = 9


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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- per-frame measures -----------------------------------------------------------------------


def brightness(rgb: np.ndarray) -> float:
    """Mean luma of an (H, W, 3) uint8 RGB frame, in [0, 1]."""
    return float(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).mean() / 255.0)


def blur_score(rgb: np.ndarray) -> float:
    """No-reference blur (Crete et al. 2007) of an RGB frame: 0 sharp, 1 blurred; 0 when flat.

    Per axis, how much of the frame's neighbour-to-neighbour variation survives a further
    9-tap box blur: a sharp frame loses most of it, an already blurred one little. The larger
    of the two axes' values; an axis with (almost) no variation at all counts as sharp.
    """
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    kernel = np.full(_BLUR_TAPS, 1.0 / _BLUR_TAPS, np.float32)
    worst = 0.0
    for axis, k in ((0, kernel.reshape(-1, 1)), (1, kernel.reshape(1, -1))):
        smooth = cv2.filter2D(grey, -1, k, borderType=cv2.BORDER_REFLECT)
        d_frame = np.abs(np.diff(grey, axis=axis))
        d_smooth = np.abs(np.diff(smooth, axis=axis))
        total = float(d_frame.sum())
        if total < 1e-3 * grey.size:
            continue
        kept = float(np.maximum(d_frame - d_smooth, 0.0).sum())
        worst = max(worst, (total - kept) / total)
    return worst


def cut_histogram(rgb: np.ndarray) -> np.ndarray:
    """The normalised HSV histogram (12 x 4 x 4 bins) the cut test compares, float32."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hist = cv2.calcHist([hsv], [0, 1, 2], None, list(_HIST_BINS), [0, 180, 0, 256, 0, 256])
    hist = hist.ravel()
    return (hist / max(float(hist.sum()), 1.0)).astype(np.float32)


def cut_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Bhattacharyya distance of two cut histograms: 0 same colours, 1 disjoint."""
    return float(cv2.compareHist(a, b, cv2.HISTCMP_BHATTACHARYYA))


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
        raise VideoError(f"{path}: not a readable video ({exc})") from exc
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


def read_video(
    path: str | Path,
    config: ReadConfig | None = None,
    on_frame: FrameHook | None = None,
    progress: bool = True,
) -> VideoFrames:
    """Decode path into the frames the config keeps (see the module docstring).

    on_frame: called with each kept frame's source index and full-resolution RGB (for a
    detector run in-process, before the crop). VideoError when the file cannot be used.
    """
    av = require_av()
    config = config or ReadConfig()
    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        info = _stream_info(stream, container)
        width, height = info["width"], info["height"]
        if width < 2 or height < 2:
            raise VideoError(f"{path}: a video stream of {width}x{height} pixels")
        crop = Crop.centre(width, height)
        reader = _Sampler(config, crop, width, height, info["fps"], on_frame)
        total = info["frames_listed"] or None
        bar = tqdm(total=total, desc=path.name, unit="frame", disable=not progress, leave=False)
        try:
            for frame in container.decode(stream):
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
    info["frames_decoded"] = reader.decoded
    return reader.result(path, info)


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
        self.segment = -1
        self.broken = True  # the next kept frame starts a new segment
        self.frames: list[np.ndarray] = []
        self.index: list[int] = []
        self.times: list[float] = []
        self.segments: list[int] = []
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
        if self.broken:
            self.segment += 1
            self.broken = False
        if self.on_frame is not None:
            self.on_frame(j, frame.to_ndarray(format="rgb24"))
        self.frames.append(rgb)
        self.index.append(j)
        self.times.append(t)
        self.segments.append(self.segment)

    def result(self, path: Path, info: dict[str, Any]) -> VideoFrames:
        s = self.config.size
        segment = np.asarray(self.segments, np.int64)
        sizes = np.bincount(segment, minlength=self.segment + 1) if len(segment) else np.zeros(0)
        keep_seg = sizes >= self.config.min_segment_frames
        keep = keep_seg[segment] if len(segment) else np.zeros(0, bool)
        renumber = np.cumsum(keep_seg) - 1
        frames = np.stack(self.frames) if self.frames else np.zeros((0, s, s, 3), np.uint8)
        counts = {
            "decoded": self.decoded,
            **self.counts,
            "kept": int(keep.sum()),
            "short_segments_dropped": int((~keep_seg).sum()),
        }
        return VideoFrames(
            path=path,
            info=info,
            crop=self.crop,
            frames=frames[keep],
            source_index=np.asarray(self.index, np.int64)[keep],
            time_s=np.asarray(self.times, np.float64)[keep],
            segment=renumber[segment[keep]].astype(np.int64) if keep.any() else segment[keep],
            counts=counts,
        )
