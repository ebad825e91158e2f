"""Frames passed through a video codec, for training on what compressed videos look like.

Every real walkthrough video is compressed, and compression noise of one or two grey levels
flips the inverse model's pseudo-actions when it learned only from clean rendered frames
(benchmarks/README.md measures it). ``train --active-codec CRF,CHROMA`` therefore lets it learn
from the active frames as a codec returns them: each tour's front views are encoded as one
H.264 stream (one frame per step, at the ingest's step rate) and decoded back, and the features
are taken from the decoded frames. The true actions are the tours' own.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_runner.learning.videos.export import VideoWriter, check_quality
from sim_runner.learning.videos.read import DEFAULT_FPS, require_av


@dataclass(frozen=True)
class CodecSetting:
    """H.264 quality (crf, 0 lossless to 51) and pixel format (chroma)."""

    crf: int = 18
    chroma: str = "yuv420p"

    def __post_init__(self) -> None:
        check_quality(self.crf, self.chroma)

    @property
    def tag(self) -> str:
        """A short name for file names: crf18-yuv420p."""
        return f"crf{self.crf}-{self.chroma}"


def parse_codec(text: str) -> CodecSetting:
    """ "CRF,CHROMA" (e.g. "18,yuv420p", what a phone writes) -> CodecSetting; ValueError."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not parts[0].isdigit():
        raise ValueError(f"expected CRF,CHROMA such as '18,yuv420p', got {text!r}")
    return CodecSetting(int(parts[0]), parts[1])


def code_frames(
    frames: np.ndarray, setting: CodecSetting, rate: int = int(DEFAULT_FPS)
) -> np.ndarray:
    """(n, H, W, 3) uint8 frames, one H.264 stream at rate frames/s, encoded and decoded back
    (H and W even)."""
    av = require_av()
    n, h, w, _ = frames.shape
    if n == 0:
        return frames.copy()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "frames.mp4"
        writer = VideoWriter(path, rate, w, h, setting.crf, setting.chroma)
        for frame in frames:
            writer.add(frame)
        writer.close()
        with av.open(str(path)) as container:
            out = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    if len(out) != n:
        raise RuntimeError(f"the codec returned {len(out)} of {n} frames")
    return np.stack(out)


class CodedTours:
    """A tours dataset whose front views (view 0) come back through a codec, tour by tour;
    every other array and view is the dataset's own. Its manifest names the codec, so feature
    caches of the clean and the coded frames never mix."""

    def __init__(self, tours: Any, setting: CodecSetting) -> None:
        self._tours = tours
        self.setting = setting
        self.manifest = {**tours.manifest, "codec": setting.tag}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._tours, name)

    def __len__(self) -> int:
        return len(self._tours)

    def _coded(self, start: int, rgb: np.ndarray) -> np.ndarray:
        rgb = rgb.copy()
        tour = self._tours.tour[start : start + len(rgb)]
        for t in np.unique(tour):
            rows = np.flatnonzero(tour == t)
            rgb[rows, 0] = code_frames(rgb[rows, 0], self.setting)
        return rgb

    def iter_rgb(self, chunk_steps: int = 256) -> Iterator[tuple[int, np.ndarray]]:
        """As Tours.iter_rgb, but each chunk holds whole tours (at least chunk_steps steps
        but for the last), each tour's front views coded as one stream."""
        pending: list[np.ndarray] = []
        first = 0
        for start, rgb in self._tours.iter_rgb(chunk_steps):
            pending.append(rgb)
            end = start + len(rgb)
            if end - first < chunk_steps or end == len(self._tours):
                continue
            # Emit up to the last tour that is complete within what is held.
            tour = self._tours.tour
            cut = end
            while cut > first and cut < len(tour) and tour[cut - 1] == tour[cut]:
                cut -= 1
            if cut == first:
                continue
            held = np.concatenate(pending)
            yield first, self._coded(first, held[: cut - first])
            pending, first = [held[cut - first :]], cut
        if pending and sum(len(p) for p in pending):
            yield first, self._coded(first, np.concatenate(pending))
