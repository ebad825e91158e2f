"""The tours dataset on disk (format v1): the files generate_tours writes and load_tours reads.

A dataset folder holds manifest.json and one np.savez_compressed shard per house
(shard-00000.npz, ...) with the arrays shard_layout lists, one row per step of the house's
tours. The manifest records the format and its version, the split, the scenes, the camera, the
classes, the generation config, the counts, and one entry per shard (file, scene, tours, steps,
reached). The classes name the per-class arrays' last axis, in order: the world's (the embedded
houses' five CATEGORIES; a habitat dataset's own with ``tours --classes dataset``); a manifest
without them holds the five.
Tours is a loaded dataset: every array but the frames in memory, the frames read from the
shards on demand.

A dataset ingested from videos (``videos ingest``; manifest "source": "videos") has the same
files with one view (the camera's) and what a video carries: no true actions (UNKNOWN_ACTION
where a step follows, -1 where a segment ends), no poses and no ground truth (NaN), and beside
the detector's best score per class (det_score) the fraction of the view its confident
detections cover (det_area), each frame's index in its source file and its time.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.learning.formats import check_format
from sim_runner.nav_env import SimCamera

FORMAT = "vlv-tours"
FORMAT_VERSION = 1
VIEWS = 4  # front, left, back, right: headings h + k * 90 degrees, CCW
MANIFEST = "manifest.json"
#: A video dataset's action of a step that is followed by another (the action is not known).
UNKNOWN_ACTION = -2
VIDEO_SOURCE = "videos"


def shard_name(position: int) -> str:
    """The file name of the shard of the house at position in the run's scene list."""
    return f"shard-{position:05d}.npz"


def manifest_classes(manifest: dict[str, Any]) -> tuple[str, ...]:
    """The classes of a dataset's per-class arrays (the five CATEGORIES where none are named)."""
    return tuple(manifest.get("classes") or CATEGORIES)


def shard_layout(
    camera: SimCamera, classes: Sequence[str] = CATEGORIES
) -> dict[str, tuple[tuple[int, ...], type]]:
    """Each shard array's shape after the step axis, and its dtype."""
    v, c = VIEWS, len(classes)
    return {
        "rgb": ((v, camera.height, camera.width, 3), np.uint8),
        "tour": ((), np.int32),
        "t": ((), np.int16),
        "xy": ((2,), np.float32),
        "heading": ((), np.float32),
        "action": ((), np.int8),
        "random_action": ((), np.bool_),
        "det_score": ((v, c), np.float32),
        "visible": ((v, c), np.float32),
        "geodesic": ((c,), np.float32),
        "geodesic_view": ((v, c), np.float32),
    }


def video_layout(
    camera: SimCamera, classes: Sequence[str] = CATEGORIES
) -> dict[str, tuple[tuple[int, ...], type]]:
    """The arrays of a video dataset's shard (one view), as shard_layout."""
    c = len(classes)
    return {
        "rgb": ((1, camera.height, camera.width, 3), np.uint8),
        "tour": ((), np.int32),
        "t": ((), np.int16),
        "action": ((), np.int8),
        "det_score": ((1, c), np.float32),
        "det_area": ((1, c), np.float32),
        "source_frame": ((), np.int32),
        "time_s": ((), np.float32),
    }


def concat_steps(arrays: list[np.ndarray], shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """The arrays joined along the step axis as dtype; (0, *shape) when there are none."""
    return (
        np.concatenate(arrays).astype(dtype, copy=False) if arrays else np.zeros((0, *shape), dtype)
    )


def clear_dataset(out: Path) -> None:
    """Delete the dataset files in out, so a rerun replaces the dataset: the manifest first."""
    for old in [out / MANIFEST, *out.glob("shard-*.npz")]:
        old.unlink(missing_ok=True)


def write_shard(
    path: str, scene_id: str, arrays: dict[str, np.ndarray], reached: int
) -> dict[str, Any]:
    """Write one house's arrays to path (a temporary file, then renamed); its manifest entry."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, path)
    return {
        "file": os.path.basename(path),
        "scene": scene_id,
        "tours": len(np.unique(arrays["tour"])),
        "steps": len(arrays["action"]),
        "reached": reached,
    }


def write_manifest(
    out: Path,
    split: str,
    scenes: list[str],
    camera: SimCamera,
    config: dict[str, Any],
    seed: int,
    shards: list[dict[str, Any]],
    wall_s: float,
    classes: Sequence[str] = CATEGORIES,
) -> dict[str, Any]:
    """Write out/manifest.json for the shards (write_shard's entries, in scene order); returns
    the manifest. config: every option of the run, recorded as given; classes: the per-class
    arrays' names."""
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "split": split,
        "scenes": scenes,
        "camera": asdict(camera),
        "classes": list(classes),
        "views": VIEWS,
        "config": config,
        "seed": seed,
        "tours": sum(s["tours"] for s in shards),
        "steps": sum(s["steps"] for s in shards),
        "reached": sum(s["reached"] for s in shards),
        "shards": shards,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": wall_s,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


@dataclass
class Tours:
    """A tours dataset, all arrays but rgb in memory, concatenated over shards (N steps).

    tour (N,) int32, t (N,) int16, xy (N, 2) float32 m, heading (N,) float32 rad, action (N,)
    int8 (-1 ends a tour), random_action (N,) bool, det_score and visible (N, V, C) float32,
    geodesic (N, C) float32 m, geodesic_view (N, V, C) float32 m, scene (N,) int32 index into
    manifest["scenes"]; C counts ``classes``. Frames stay on disk: iter_rgb streams them, rgb
    reads a few.
    A video dataset (is_video) also has det_area (N, 1, C) float32, source_frame (N,) int32 and
    time_s (N,) float32; its poses and ground truth are NaN, its random_action False.
    """

    root: Path
    manifest: dict[str, Any]
    offsets: np.ndarray  # (shards + 1,) first global step of each shard, then N
    tour: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    action: np.ndarray
    random_action: np.ndarray
    det_score: np.ndarray
    visible: np.ndarray
    geodesic: np.ndarray
    geodesic_view: np.ndarray
    scene: np.ndarray
    det_area: np.ndarray | None = None
    source_frame: np.ndarray | None = None
    time_s: np.ndarray | None = None

    @property
    def classes(self) -> tuple[str, ...]:
        """The names of the per-class arrays' last axis, in order."""
        return manifest_classes(self.manifest)

    @property
    def is_video(self) -> bool:
        """Ingested from videos: one view, no true actions, no ground truth."""
        return self.manifest.get("source") == VIDEO_SOURCE

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def _shard_rgb(self, k: int) -> np.ndarray:
        with np.load(self.root / self.manifest["shards"][k]["file"]) as z:
            return z["rgb"]

    def iter_rgb(self, chunk_steps: int = 256) -> Iterator[tuple[int, np.ndarray]]:
        """(start_step, rgb (n, V, H, W, 3) uint8) in global step order, n = chunk_steps but
        for the last chunk; holds at most one shard's frames and one chunk."""
        if chunk_steps < 1:
            raise ValueError(f"chunk_steps must be >= 1, got {chunk_steps}")
        pending: list[np.ndarray] = []
        have, start = 0, 0
        for k in range(len(self.manifest["shards"])):
            rgb = self._shard_rgb(k)
            pos = 0
            while pos < len(rgb):
                take = min(chunk_steps - have, len(rgb) - pos)
                pending.append(rgb[pos : pos + take])
                pos += take
                have += take
                if have == chunk_steps:
                    yield start, pending[0] if len(pending) == 1 else np.concatenate(pending)
                    start += have
                    pending, have = [], 0
        if pending:
            yield start, np.concatenate(pending)

    def rgb(self, indices: Sequence[int] | np.ndarray) -> np.ndarray:
        """(k, V, H, W, 3) uint8 frames of the global steps indices, in that order (each shard
        holding one is decompressed whole: meant for small index sets)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"step indices must be in [0, {len(self)}), got {idx.tolist()}")
        cam = self.manifest["camera"]
        out = np.empty((idx.size, self.manifest["views"], cam["height"], cam["width"], 3), np.uint8)
        shard = np.searchsorted(self.offsets, idx, side="right") - 1
        for k in np.unique(shard):
            rows = shard == k
            out[rows] = self._shard_rgb(int(k))[idx[rows] - self.offsets[k]]
        return out


def load_tours(root: str | Path) -> Tours:
    """Open a tours dataset written by generate_tours; ValueError if root is not one (v1)."""
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        raise ValueError(f"{root} is not a tours dataset: no manifest.json")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from exc
    check_format(manifest, str(root), "tours dataset", FORMAT, FORMAT_VERSION)
    scenes = manifest["scenes"]
    video = manifest.get("source") == VIDEO_SOURCE
    camera = SimCamera(**manifest["camera"])
    classes = manifest_classes(manifest)
    layout = video_layout(camera, classes) if video else shard_layout(camera, classes)
    layout["scene"] = ((), np.int32)
    names = [k for k in layout if k not in ("rgb", "scene")]
    parts: dict[str, list[np.ndarray]] = {k: [] for k in [*names, "scene"]}
    offsets = [0]
    for entry in manifest["shards"]:
        shard_path = root / entry["file"]
        if not shard_path.is_file():
            raise ValueError(f"{root}: shard {entry['file']} is missing")
        with np.load(shard_path) as z:
            for k in names:
                parts[k].append(z[k])
        n = len(parts["action"][-1])
        parts["scene"].append(np.full(n, scenes.index(entry["scene"]), np.int32))
        offsets.append(offsets[-1] + n)
    if offsets[-1] != manifest["steps"]:
        raise ValueError(
            f"{root}: the shards hold {offsets[-1]} steps, the manifest {manifest['steps']}"
        )
    arrays = {k: concat_steps(v, *layout[k]) for k, v in parts.items()}
    if video:
        arrays.update(_no_ground_truth(offsets[-1], len(classes)))
    return Tours(root=root, manifest=manifest, offsets=np.asarray(offsets), **arrays)


def _no_ground_truth(n: int, c: int) -> dict[str, np.ndarray]:
    """A video dataset's stand-ins for what only a simulator knows: NaN, and no random actions."""
    return {
        "xy": np.full((n, 2), np.nan, np.float32),
        "heading": np.full(n, np.nan, np.float32),
        "random_action": np.zeros(n, bool),
        "visible": np.full((n, 1, c), np.nan, np.float32),
        "geodesic": np.full((n, c), np.nan, np.float32),
        "geodesic_view": np.full((n, 1, c), np.nan, np.float32),
    }
