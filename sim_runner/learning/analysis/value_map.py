"""Value maps (the seed's Figure S7): the Q-network's value for a category at every free place.

Navigable points on a regular grid of a house are each seen in ``directions`` headings; every
view is scored by the Q-network, f(I, c) = max over actions, and the directions are reduced
(max: the best way to look from there; or mean) to one value per point. Beside it stands the
ground-truth value gamma^(d / 0.25) of the geodesic distance d to the nearest instance, and
the Spearman correlation between the two over the points.

The ``value-map`` command (sim_runner.commands.value_map) draws them for a house:

    python -m sim_runner value-map --scene embedded/test/0000 --category bed --spacing 0.5
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES, DIRECTIONS, FORWARD_STEP_M
from service.inference.runtimes.base import ModelRuntime
from service.model import preprocess, values
from sim_runner.embedded import HouseObject
from sim_runner.learning.tours.worlds import TourWorld, world_classes
from sim_runner.learning.training.qlearning import discount_value
from sim_runner.nav_env import ObjectInstance
from sim_runner.report_plots import map_image, save_figure

GAMMA = 0.99
REDUCTIONS = ("max", "mean")
FORMAT = "vlv-value-map"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class ValueMap:
    """One category's value map of one house; P points, D directions.

    points_xy (P, 2) world metres (cell centres of the house grid, spacing_m apart);
    values (P,) the predicted value reduced over directions; per_direction (P, D) the value of
    the view at heading 2*pi*k/D; geodesic_m (P,) metres to the nearest instance (inf when
    absent or unreachable); gt_values (P,) GAMMA^(geodesic_m / 0.25); spearman: rank
    correlation of values and gt_values (nan when either is constant or P < 2).
    """

    scene_id: str
    category: str
    spacing_m: float
    reduce: str
    points_xy: np.ndarray
    values: np.ndarray
    per_direction: np.ndarray
    geodesic_m: np.ndarray
    gt_values: np.ndarray
    spearman: float

    @property
    def directions(self) -> int:
        return int(self.per_direction.shape[1])

    def to_dict(self) -> dict[str, Any]:
        """A strict-JSON dict: inf distances and a nan correlation become null."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "scene_id": self.scene_id,
            "category": self.category,
            "spacing_m": self.spacing_m,
            "reduce": self.reduce,
            "directions": self.directions,
            "spearman": _finite_or_none(self.spearman),
            "points_xy": self.points_xy.tolist(),
            "values": self.values.tolist(),
            "per_direction": self.per_direction.tolist(),
            "geodesic_m": [_finite_or_none(d) for d in self.geodesic_m.tolist()],
            "gt_values": self.gt_values.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ValueMap:
        """Inverse of to_dict."""
        if data.get("format") != FORMAT or data.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"not a {FORMAT} v{FORMAT_VERSION} document")
        directions = int(data["directions"])
        geodesic = [math.inf if d is None else d for d in data["geodesic_m"]]
        return cls(
            scene_id=data["scene_id"],
            category=data["category"],
            spacing_m=float(data["spacing_m"]),
            reduce=data["reduce"],
            points_xy=np.asarray(data["points_xy"], np.float64).reshape(-1, 2),
            values=np.asarray(data["values"], np.float64),
            per_direction=np.asarray(data["per_direction"], np.float64).reshape(-1, directions),
            geodesic_m=np.asarray(geodesic, np.float64),
            gt_values=np.asarray(data["gt_values"], np.float64),
            spearman=math.nan if data["spearman"] is None else float(data["spearman"]),
        )


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of x (P,), ties sharing the average of the ranks they span."""
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    first = np.cumsum(counts) - counts  # 0-based rank of each distinct value's first copy
    return (first + (counts + 1) / 2.0)[inverse]


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two (P,) arrays (average ranks for ties).

    nan when P < 2 or either array is constant (its ranks have no variance).
    """
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"spearman needs arrays of one length, got {a.size} and {b.size}")
    if a.size < 2:
        return math.nan
    ra, rb = _ranks(a) - (a.size + 1) / 2.0, _ranks(b) - (b.size + 1) / 2.0
    denominator = math.sqrt(float(ra @ ra) * float(rb @ rb))
    if denominator == 0.0:
        return math.nan
    return float(np.clip((ra @ rb) / denominator, -1.0, 1.0))


def grid_points(env: TourWorld, spacing_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Navigable cell centres on a regular lattice of the current house.

    The lattice step is spacing_m rounded to whole cells (at least one). Returns points_xy
    (P, 2) metres, cells (P, 2) int (row, col) and the lattice's spacing in metres.
    """
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing must be > 0 metres, got {spacing_m}")
    navigable, res = env.navigable_mask(), env.resolution_m
    step = max(1, round(spacing_m / res))
    h, w = navigable.shape
    rows = np.arange(step // 2, h, step)
    cols = np.arange(step // 2, w, step)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    keep = navigable[rr, cc]
    cells = np.stack([rr[keep], cc[keep]], axis=1)
    ox, oy = env.mask_origin_xy()
    points = np.stack([ox + (cells[:, 1] + 0.5) * res, oy + (cells[:, 0] + 0.5) * res], axis=1)
    return points, cells, step * res


def _check_options(
    categories: Sequence[str],
    directions: int,
    reduce: str,
    batch_size: int,
    known: Sequence[str] = CATEGORIES,
) -> None:
    if not categories:
        raise ValueError("no category given")
    for c in categories:
        if c not in known:
            raise ValueError(f"unknown category {c!r}; expected one of {tuple(known)}")
    if directions < 1:
        raise ValueError(f"directions must be >= 1, got {directions}")
    if reduce not in REDUCTIONS:
        raise ValueError(f"unknown reduce {reduce!r}; expected one of {REDUCTIONS}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")


def view_values(
    env: TourWorld,
    runtime: ModelRuntime,
    points_xy: np.ndarray,
    directions: int,
    batch_size: int = 48,
    progress: bool = True,
) -> np.ndarray:
    """f(I, c) of the views at each point: (P, 2) metres -> (P, D, classes) float32.

    View k at a point looks along heading 2*pi*k/D (radians CCW from +x) with env.camera.
    """
    m = runtime.metadata
    headings = 2.0 * math.pi * np.arange(directions) / directions
    per_batch = max(1, batch_size // directions)  # whole points per forward pass
    out = np.empty((len(points_xy), directions, len(m.classes)), np.float32)
    with tqdm(total=len(points_xy), desc="value map", unit="pt", disable=not progress) as bar:
        for start in range(0, len(points_xy), per_batch):
            chunk = points_xy[start : start + per_batch]
            rgb = [env.view((x, y), h).rgb for x, y in chunk for h in headings]
            q = runtime.predict(preprocess(rgb, m.input_size, m.mean, m.std))  # (n * D, C, A)
            out[start : start + len(chunk)] = values(q).reshape(len(chunk), directions, -1)
            bar.update(len(chunk))
    return out


def value_maps(
    env: TourWorld,
    runtime: ModelRuntime,
    categories: Sequence[str],
    *,
    scene_id: str,
    spacing_m: float = 0.5,
    directions: int = DIRECTIONS,
    reduce: str = "max",
    batch_size: int = 48,
    progress: bool = True,
) -> dict[str, ValueMap]:
    """Value maps of several categories of scene_id (loaded into env), one set of views.

    The network scores all classes at once, so the views are rendered and scored once.
    """
    known = [c for c in runtime.metadata.classes if c in world_classes(env)]
    _check_options(categories, directions, reduce, batch_size, known)
    env.load(scene_id)
    points, cells, spacing = grid_points(env, spacing_m)
    if len(points) == 0:
        raise ValueError(f"{scene_id} has no navigable point on a {spacing:g} m grid")
    scores = view_values(env, runtime, points, directions, batch_size, progress)
    maps = {}
    for category in categories:
        per_direction = scores[:, :, runtime.metadata.classes.index(category)].astype(np.float64)
        reduced = per_direction.max(axis=1) if reduce == "max" else per_direction.mean(axis=1)
        geodesic = _geodesics(env, category, points, cells)
        gt = discount_value(geodesic, GAMMA, FORWARD_STEP_M, np.float64)
        maps[category] = ValueMap(
            scene_id=scene_id,
            category=category,
            spacing_m=spacing,
            reduce=reduce,
            points_xy=points,
            values=reduced,
            per_direction=per_direction,
            geodesic_m=geodesic,
            gt_values=gt,
            spearman=spearman(reduced, gt),
        )
    return maps


def _geodesics(env: TourWorld, category: str, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(P,) geodesic metres to category: one field over the grid where the simulator has it
    (the embedded one), else a navmesh query per point (habitat)."""
    field = getattr(env, "geodesic_field", None)
    if field is not None:
        return field(category)[cells[:, 0], cells[:, 1]].astype(np.float64)
    return np.array([env.geodesic_distance((float(x), float(y)), category) for x, y in points])


def value_map(env: TourWorld, runtime: ModelRuntime, category: str, **options: Any) -> ValueMap:
    """The value map of one category of scene_id (loaded into env): value_maps' options."""
    return value_maps(env, runtime, [category], **options)[category]


# -- output ---------------------------------------------------------------------------------


def _raster(vm: ValueMap, v: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Per-point values v (P,) on the point lattice: (rows, cols) with nan off the points, and
    its extent (x0, x1, y0, y1) metres, each point's square spacing_m wide."""
    lo = vm.points_xy.min(axis=0)
    ij = np.rint((vm.points_xy - lo) / vm.spacing_m).astype(int)  # (P, 2) as (col, row)
    image = np.full((ij[:, 1].max() + 1, ij[:, 0].max() + 1), np.nan)
    image[ij[:, 1], ij[:, 0]] = v
    half = vm.spacing_m / 2.0
    hi = lo + ij.max(axis=0) * vm.spacing_m
    return image, (lo[0] - half, hi[0] + half, lo[1] - half, hi[1] + half)


def render_value_map(
    vm: ValueMap,
    top_down: OccupancyGrid,
    objects: Sequence[HouseObject | ObjectInstance],
    path: str | Path,
    model_label: str | None = None,
) -> Path:
    """Save a PNG: the predicted values over the house's map beside the ground truth.

    Both panels share one viridis scale; walls are drawn dark over the values and the
    category's instances outlined in red (their footprints, bbox_xy, where the simulator has
    them; else a ring at their centres). model_label, if given, joins the title (e.g. the
    checkpoint, or a warning that it is untrained).
    """
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    (ox, oy), res = top_down.origin_xy, top_down.resolution_m
    h, w = top_down.shape
    map_extent = (ox, ox + w * res, oy, oy + h * res)
    walls = np.zeros((h, w, 4))
    walls[top_down.occupied()] = (0.15, 0.15, 0.15, 1.0)
    both = np.concatenate([vm.values, vm.gt_values])
    norm = Normalize(float(both.min()), float(both.max()))

    fig = Figure(figsize=(11.0, 4.6 * h / w + 1.2), layout="constrained")
    axes = fig.subplots(1, 2)
    panels = [
        (vm.values, f"predicted: {vm.reduce} over {vm.directions} directions"),
        (vm.gt_values, "ground truth: 0.99^(d / 0.25 m)"),
    ]
    grey = map_image(top_down)
    pixels = {"origin": "lower", "interpolation": "nearest"}  # cells stay crisp squares
    for ax, (v, subtitle) in zip(axes, panels):
        ax.imshow(grey, cmap="gray", vmin=0, vmax=1, extent=map_extent, **pixels)
        image, extent = _raster(vm, v)
        shown = ax.imshow(image, cmap="viridis", norm=norm, extent=extent, **pixels)
        ax.imshow(walls, extent=map_extent, **pixels)
        for o in objects:
            if o.category != vm.category:
                continue
            if isinstance(o, HouseObject):
                x0, y0, x1, y1 = o.bbox_xy
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="red", lw=1.8))
            else:
                ax.plot(*o.center_xy, "o", ms=9, mfc="none", mec="red", mew=1.8)
        ax.set_xlim(map_extent[:2])
        ax.set_ylim(map_extent[2:])
        ax.set_aspect("equal")
        ax.set_title(subtitle, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.colorbar(shown, ax=axes, shrink=0.85, label=f"value of {vm.category}")
    rho = "n/a" if math.isnan(vm.spearman) else f"{vm.spearman:+.3f}"
    title = f"{vm.scene_id} · {vm.category} · Spearman ρ = {rho} ({len(vm.values)} points)"
    fig.suptitle(title + (f"\n{model_label}" if model_label else ""), fontsize=11)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)


def write_value_map(vm: ValueMap, out: str | Path, config: dict[str, Any]) -> dict[str, Path]:
    """Write <category>.json (the map and config) and <category>.csv (one row per point) in
    out; returns their paths by suffix."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / f"{vm.category}.json", out / f"{vm.category}.csv"
    json_path.write_text(json.dumps({**vm.to_dict(), "config": config}, indent=1) + "\n")
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["x_m", "y_m", "value", "gt_value", "geodesic_m"]
            + [f"value_dir{k}" for k in range(vm.directions)]
        )
        for p in range(len(vm.values)):
            x, y = vm.points_xy[p]
            row = [x, y, vm.values[p], vm.gt_values[p], vm.geodesic_m[p], *vm.per_direction[p]]
            writer.writerow([f"{v:.6g}" for v in row])
    return {"json": json_path, "csv": csv_path}


def read_value_map(path: str | Path) -> ValueMap:
    """A ValueMap from a JSON file written by write_value_map."""
    return ValueMap.from_dict(json.loads(Path(path).read_text()))
