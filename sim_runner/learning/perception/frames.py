"""Frames for perception pretraining: seeded views in a split's houses, labelled, cached.

Each frame is the view from a uniformly random navigable point of a house at a uniformly
random heading, rendered at the camera's resolution (as the robot sees it), resized to the
network's input size the way the Q-network's preprocessing resizes (INTER_AREA), and labelled
at full resolution: per cell of the trunk's output grid the share of each furniture kind
(labels.kind_shares) and the mean depth. Frames are spread evenly over the split's houses;
house h's views come from their own random stream (seed, h), so a set is the same whatever
else runs. A set is written once to an .npz file named by everything that makes it.

With ``repaint``, every frame is rendered a second time from the same pose in its house with
other walls and floors (world_controls.random_paint, a fresh paint per frame from the stream
(seed, h, PAINT_STREAM)): the pair differs by the paint alone, and its labels are the same.
The frames themselves are those of the same spec without ``repaint``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from sim_runner.embedded import EmbeddedEnv
from sim_runner.embedded.looks import KINDS
from sim_runner.embedded.render import DEFAULT_MAX_RANGE_M, render
from sim_runner.embedded.world_controls import random_paint
from sim_runner.learning.house_views import HouseViews
from sim_runner.learning.perception.labels import cell_depth, kind_house, kind_shares, trunk_grid
from sim_runner.learning.rows import ArrayRows
from sim_runner.nav_env import SimCamera

FRAMES_FORMAT = "vlv-perception-frames"
FRAMES_VERSION = 1
#: The random stream of a house's repainted frames: (seed, house, PAINT_STREAM).
PAINT_STREAM = 0x9A1


@dataclass(frozen=True)
class FrameSpec(HouseViews):
    """What a frame set is made of: the houses' views (HouseViews; split: only "train" for
    training, "val" for the probe) and frames: how many; resolution, hfov_deg: the camera;
    input_size: the network's input side (frames are stored at it); repaint: render each
    frame again with other walls and floors (FrameSet.rgb_paint).
    """

    split: str = "train"
    frames: int = 2000
    resolution: int = 128
    hfov_deg: float = 90.0
    input_size: int = 96
    repaint: bool = False

    def key(self) -> str:
        """12 hex naming the set: the spec, the kinds and the format version."""
        spec = asdict(self)
        if spec["world"] == "classic":  # keys of classic-world sets from before worlds existed
            del spec["world"]
        if not spec["repaint"]:  # keys of sets from before repainted pairs existed
            del spec["repaint"]
        text = json.dumps([FRAMES_VERSION, spec, list(KINDS)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def grid(self) -> tuple[int, int]:
        """The trunk's output grid at input_size."""
        return trunk_grid(self.input_size)


@dataclass
class FrameSet(ArrayRows):
    """Frames and their labels (len: the frames; subset(index): the frames at index, a copy).

    rgb (N, S, S, 3) uint8 at the input size; shares (N, K, gh, gw) float16 share of each
    cell's pixels showing each kind (kinds order); depth (N, gh, gw) float16 mean metres per
    cell; house (N,) int32 index of the house in the split; rgb_paint (N, S, S, 3) uint8 the
    same views with other walls and floors (None: a set without repaint).
    """

    spec: FrameSpec
    kinds: tuple[str, ...]
    rgb: np.ndarray
    shares: np.ndarray
    depth: np.ndarray
    house: np.ndarray
    rgb_paint: np.ndarray | None = None

    def labels(self, min_share: float) -> np.ndarray:
        """(N, K, gh, gw) float32 0/1: a kind is in a cell when it covers >= min_share of it."""
        return (self.shares.astype(np.float32) >= min_share).astype(np.float32)

    def summary(self, min_share: float) -> dict:
        """Counts for reports: frames, houses, and per kind the share of cells that show it."""
        labels = self.labels(min_share)
        per_kind = labels.mean(axis=(0, 2, 3))
        return {
            "frames": len(self),
            "houses": len(np.unique(self.house)),
            "grid": list(self.spec.grid),
            "cells_with_furniture": round(float(labels.max(axis=1).mean()), 4),
            "kind_cell_rate": {k: round(float(r), 4) for k, r in zip(self.kinds, per_kind)},
        }


def _per_house(frames: int, houses: int) -> list[int]:
    base, extra = divmod(frames, houses)
    return [base + (1 if h < extra else 0) for h in range(houses)]


def render_frames(spec: FrameSpec, progress: bool = True) -> FrameSet:
    """Render and label spec.frames views of spec.split's houses (tqdm progress)."""
    camera = SimCamera(width=spec.resolution, height=spec.resolution, hfov_deg=spec.hfov_deg)
    env = EmbeddedEnv(camera=camera, cache_houses=1, look_noise=spec.look_noise, world=spec.world)
    scenes = env.scenes(spec.split)
    if spec.houses is not None:
        scenes = scenes[: spec.houses]
    if not scenes or spec.frames < 1:
        raise ValueError(f"no frames to render: {spec.frames} frames over {len(scenes)} houses")
    s, grid, k = spec.input_size, spec.grid, len(KINDS)
    rgb = np.zeros((spec.frames, s, s, 3), np.uint8)
    shares = np.zeros((spec.frames, k, *grid), np.float16)
    depth = np.zeros((spec.frames, *grid), np.float16)
    house = np.zeros(spec.frames, np.int32)
    painted = np.zeros_like(rgb) if spec.repaint else None
    n = 0
    bar = tqdm(total=spec.frames, desc=f"frames {spec.split}", unit="frame", disable=not progress)
    try:
        for h, (scene, count) in enumerate(zip(scenes, _per_house(spec.frames, len(scenes)))):
            if count == 0:
                continue
            env.load(scene)
            labelled = kind_house(env.house)
            rng = np.random.default_rng([spec.seed, h])
            paint_rng = np.random.default_rng([spec.seed, h, PAINT_STREAM])
            for _ in range(count):
                x, y = env.sample_navigable(rng)
                heading = float(rng.uniform(-math.pi, math.pi))
                obs = render(labelled, x, y, heading, camera)
                rgb[n] = cv2.resize(obs.rgb, (s, s), interpolation=_interpolation(spec))
                if painted is not None:
                    other = render(random_paint(labelled, paint_rng), x, y, heading, camera)
                    painted[n] = cv2.resize(other.rgb, (s, s), interpolation=_interpolation(spec))
                shares[n] = kind_shares(obs.semantic, grid, k)
                depth[n] = cell_depth(obs.depth, grid, DEFAULT_MAX_RANGE_M)
                house[n] = h
                n += 1
                bar.update(1)
    finally:
        bar.close()
        env.close()
    return FrameSet(spec, KINDS, rgb, shares, depth, house, painted)


def _interpolation(spec: FrameSpec) -> int:
    # As service.model.preprocess resizes: averaging when shrinking, linear when enlarging.
    return cv2.INTER_AREA if spec.input_size <= spec.resolution else cv2.INTER_LINEAR


def frames_path(spec: FrameSpec, cache_dir: str | Path) -> Path:
    """Where a set is cached: cache_dir/frames-<split>-<frames>-<key>.npz."""
    return Path(cache_dir) / f"frames-{spec.split}-{spec.frames}-{spec.key()}.npz"


def save_frames(path: str | Path, frames: FrameSet) -> Path:
    """Write a set (uncompressed .npz, written to a temporary name then moved)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format": FRAMES_FORMAT,
        "format_version": FRAMES_VERSION,
        "spec": asdict(frames.spec),
        "kinds": list(frames.kinds),
    }
    tmp = path.with_name(path.name + ".tmp.npz")
    extra = {} if frames.rgb_paint is None else {"rgb_paint": frames.rgb_paint}
    np.savez(
        tmp,
        meta=np.array(json.dumps(meta)),
        rgb=frames.rgb,
        shares=frames.shares,
        depth=frames.depth,
        house=frames.house,
        **extra,
    )
    tmp.replace(path)
    return path


def load_frames(path: str | Path) -> FrameSet:
    """Read a set save_frames wrote; ValueError for another kind of file."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"])) if "meta" in data else {}
        if meta.get("format") != FRAMES_FORMAT or meta.get("format_version") != FRAMES_VERSION:
            raise ValueError(f"{path} is not a perception frame set of this version")
        spec = FrameSpec(**meta["spec"])
        return FrameSet(
            spec,
            tuple(meta["kinds"]),
            data["rgb"],
            data["shares"],
            data["depth"],
            data["house"],
            data.get("rgb_paint"),
        )


def cached_frames(spec: FrameSpec, cache_dir: str | Path, progress: bool = True) -> FrameSet:
    """The set of spec from cache_dir, rendered (and written there) when absent."""
    path = frames_path(spec, cache_dir)
    if path.is_file():
        return load_frames(path)
    t0 = time.perf_counter()
    frames = render_frames(spec, progress=progress)
    save_frames(path, frames)
    if progress:
        print(f"wrote {path} ({len(frames)} frames, {time.perf_counter() - t0:.0f} s)")
    return frames
