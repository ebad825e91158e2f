"""Semantic checks: does a value see the target object, or the paint of the room it is in?

A value meant as a semantic prior ("a bed is more likely through that door") should change when
the bed leaves the view, and should not care much about the wall colour. Two counterfactuals on
the same views measure both, where the answer is not given away by a detection:

- **Views.** At seeded random navigable points of validation houses (never test), each of the 12
  panorama headings; a view qualifies for class c when an object of c is visible, its largest
  instance covering at least ``min_share`` of the image, yet undetected: every instance of c
  covers less than ``max_share``, the share at which the harness detector's noise-free score
  (sim_runner.detector: 1 - exp(-share / scale)) stays 2 noise s.d. below the detection
  threshold the server's score uses (1[D >= 0.5]): about 1.0% of the image.
- **Object effect.** The same view rendered from a copy of the house whose c objects are all
  floor (world_controls.remove_objects: exact, the pixels behind them show, and no c object
  they hid takes their place). Per view: the target head's value with the object minus
  without, and the same for the mean of the other four heads; their difference is the
  class-specific part ("specific").
- **Paint effect.** The same view in the house with its walls and floors painted again
  (world_controls.repaint: in the classic world room looks swapped across room types, in the
  contents world new wall and floor pools): the absolute change of the target head's value.
- **Contents effect.** The same view in the house stripped of every object but the view's
  class (other targets and clutter become floor; the target stays): the target head's value
  with the room's contents minus without. A value that tells a bedroom by its wardrobe and
  nightstand drops; one that reads paint, or the target alone, does not.

The value of an image is the server's: max over the move actions of the class head's Q. Means
come with 95% percentile intervals that resample houses (sim_runner.paired.cluster_interval),
overall and per class. ``semantic_checks`` (a checkpoint in, the summary dict out) is what
training's report can call; ``python -m sim_runner semantic-checks`` writes the JSON, the
per-view CSV, a plot of the per-class effects and a contact sheet of views with and without
their target (sim_runner.learning.analysis.semantic_plots).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client.vocabulary import CATEGORIES, DIRECTION_STEP_RAD, DIRECTIONS
from sim_runner.detector import GroundTruthDetector
from sim_runner.embedded import EmbeddedEnv, House, generate_house
from sim_runner.embedded.house import NO_SPLIT_SEED
from sim_runner.embedded.render import render
from sim_runner.embedded.world_controls import remove_objects, repaint
from sim_runner.learning.house_views import HouseViews
from sim_runner.machine import cpu_model
from sim_runner.nav_env import Observation, SimCamera, seed_range
from sim_runner.paired import FEW_HOUSES, cluster_interval

#: Images -> (B, len(CATEGORIES)) values f(I, c), classes in CATEGORIES order.
ValueFn = Callable[[Sequence[np.ndarray]], np.ndarray]
#: The splits the checks may draw views from: never the test houses (besides these, houses of no
#: split: "seeds:START:COUNT" from NO_SPLIT_SEED on, which nobody has tuned on; check_split).
CHECK_SPLITS = ("val", "train")
#: The score at which the server's score counts a detection (1[D >= 0.5]; the harness does not
#: import the policy, a test holds the two equal).
DETECTION_THRESHOLD = 0.5
#: The smallest share of the image the target's largest instance must cover to count as seen.
MIN_SHARE = 0.003
#: The house grid's cell size, metres (the embedded simulator's default).
RESOLUTION_M = 0.05
#: The renders of each view, in order: as it is, without the target, with the paint swapped,
#: without anything but the target's class.
VARIANTS = ("with", "without", "paint", "bare")
#: The per-view effects, as summarised.
EFFECTS = (
    "object_target",
    "object_others",
    "object_specific",
    "paint_target",
    "paint_others",
    "contents_target",
    "object_specific_sd",
    "paint_target_sd",
)


def undetected_share(
    detector: GroundTruthDetector | None = None,
    threshold: float = DETECTION_THRESHOLD,
    margin_sd: float = 2.0,
) -> float:
    """The share of the image below which an instance stays undetected: its noise-free score
    1 - exp(-share / scale) is margin_sd noise s.d. below threshold (detector: the harness's)."""
    detector = detector or GroundTruthDetector()
    level = threshold - margin_sd * detector.noise
    return 0.0 if level <= 0.0 else -detector.scale * math.log(1.0 - level)


@dataclass(frozen=True)
class View:
    """A qualifying view: the pose, the target class, its instances in view, the largest's
    share of the image."""

    scene_id: str
    x: float
    y: float
    heading_rad: float
    category: str
    object_ids: tuple[int, ...]
    share: float


def qualifying(
    obs: Observation, house: House, min_share: float, max_share: float
) -> list[tuple[str, tuple[int, ...], float]]:
    """(class, its instance ids in view, the largest's share) of each class seen but not
    detected in obs: largest instance in [min_share, max_share)."""
    category = {o.id: o.category for o in house.objects}
    ids, counts = np.unique(obs.instance[obs.instance >= 0], return_counts=True)
    seen: dict[str, list[tuple[int, float]]] = {}
    for i, n in zip(ids.tolist(), counts.tolist()):
        c = category.get(i)
        if c is not None:
            seen.setdefault(c, []).append((i, n / obs.instance.size))
    out = []
    for c in CATEGORIES:
        if c in seen:
            top = max(s for _, s in seen[c])
            if min_share <= top < max_share:
                out.append((c, tuple(i for i, _ in seen[c]), top))
    return out


def find_views(
    env: EmbeddedEnv,
    scene_id: str,
    house: House,
    rng: np.random.Generator,
    points: int,
    max_views: int,
    min_share: float = MIN_SHARE,
    max_share: float | None = None,
) -> list[View]:
    """Up to max_views qualifying views (a seeded subset when more qualify) of the panoramas
    at `points` random navigable points of house (loaded into env as scene_id)."""
    max_share = undetected_share() if max_share is None else max_share
    env.load_house(house, scene_id)
    found = []
    for _ in range(points):
        x, y = env.sample_navigable(rng)
        for k in range(DIRECTIONS):
            heading = k * DIRECTION_STEP_RAD
            obs = render(house, x, y, heading, env.camera)
            for c, ids, share in qualifying(obs, house, min_share, max_share):
                found.append(View(scene_id, x, y, heading, c, ids, share))
    if len(found) > max_views:
        keep = np.sort(rng.choice(len(found), max_views, replace=False))
        found = [found[i] for i in keep]
    return found


def variant_houses(house: House, views: Sequence[View]) -> list[tuple[House, House, House, House]]:
    """Per view, the houses of VARIANTS: as it is, without any object of the view's class
    (not only those in view: one they hid would show instead), painted again (repaint), and
    without any object but those of the view's class."""
    paint = repaint(house)
    removed: dict[str, tuple[House, House]] = {}
    out = []
    for v in views:
        if v.category not in removed:
            ids = frozenset(o.id for o in house.objects if o.category == v.category)
            rest = frozenset(o.id for o in house.objects) - ids
            removed[v.category] = (remove_objects(house, ids), remove_objects(house, rest))
        without, bare = removed[v.category]
        out.append((house, without, paint, bare))
    return out


def measure(
    house: House, views: Sequence[View], value_fn: ValueFn, camera: SimCamera
) -> np.ndarray:
    """(V, len(VARIANTS), classes) values of each view under each variant."""
    if not views:
        return np.zeros((0, len(VARIANTS), len(CATEGORIES)), np.float32)
    images = [
        render(h, v.x, v.y, v.heading_rad, camera).rgb
        for v, houses in zip(views, variant_houses(house, views))
        for h in houses
    ]
    values = np.asarray(value_fn(images), np.float64)
    return values.reshape(len(views), len(VARIANTS), -1)


def view_effects(values: np.ndarray, categories: Sequence[str]) -> dict[str, np.ndarray]:
    """Per view (EFFECTS): the target head's change with minus without its object, the mean
    change of the other heads, their difference; the absolute change of the target head when
    the paint is swapped, and the other heads' mean absolute change; the target head's change
    with the room's contents minus without them. The two ``_sd`` effects are the class-specific
    and the paint effect with each head's changes in units of that head's standard deviation
    over these views as they are: comparable between models whose values have other scales."""
    n = len(categories)
    target = np.zeros((n, values.shape[2]), bool)
    target[np.arange(n), [CATEGORIES.index(c) for c in categories]] = True
    obj = values[:, 0] - values[:, 1]
    paint = np.abs(values[:, 2] - values[:, 0])
    others = values.shape[2] - 1
    t_obj, o_obj = obj[target], (obj * ~target).sum(axis=1) / others
    spread = values[:, 0].std(axis=0) if n else np.ones(values.shape[2])
    spread = np.where(spread > 0, spread, 1.0)  # a constant head: its changes as they are
    obj_sd = obj / spread
    specific_sd = obj_sd[target] - (obj_sd * ~target).sum(axis=1) / others
    return {
        "object_target": t_obj,
        "object_others": o_obj,
        "object_specific": t_obj - o_obj,
        "paint_target": paint[target],
        "paint_others": (paint * ~target).sum(axis=1) / others,
        "contents_target": (values[:, 0] - values[:, 3])[target],
        "object_specific_sd": specific_sd,
        "paint_target_sd": (paint / spread)[target],
    }


def summarise(
    views: Sequence[View], values: np.ndarray, resamples: int = 5000, seed: int = 0
) -> dict[str, Any]:
    """Means and house-resampled 95% intervals of the EFFECTS, overall and per class."""
    effects = view_effects(values, [v.category for v in views])
    houses = np.array([v.scene_id for v in views])
    cats = np.array([v.category for v in views])

    def block(keep: np.ndarray) -> dict[str, Any]:
        n_houses = len(set(houses[keep]))
        out: dict[str, Any] = {"views": int(keep.sum()), "houses": n_houses}
        if not keep.any():
            return out
        for name in EFFECTS:
            d = effects[name][keep]
            lo, hi = cluster_interval(d, houses[keep], resamples, seed=seed)
            out[name] = {"mean": float(d.mean()), "lo": lo, "hi": hi}
        out["few_houses"] = n_houses < FEW_HOUSES
        out["median_share"] = float(np.median([v.share for v, k in zip(views, keep) if k]))
        return out

    return {
        "overall": block(np.ones(len(views), bool)),
        "by_category": {c: block(cats == c) for c in CATEGORIES},
    }


def _fmt(e: dict[str, float], signed: bool = True) -> str:
    sign = "+" if signed else ""
    return f"{e['mean']:{sign}.3f} [{e['lo']:{sign}.3f}, {e['hi']:{sign}.3f}]"


def verdict(overall: dict[str, Any]) -> str:
    """One line with both figures, the class-specific part's size against the paint effect
    (a part above zero may still be a sliver of it), and what they say."""
    if "object_target" not in overall:
        return "no qualifying view: nothing measured"
    spec, paint = overall["object_specific"], overall["paint_target"]
    if spec["lo"] > 0 and spec["mean"] >= paint["mean"]:
        reads = "the value reads the object"
    elif spec["lo"] > 0:
        reads = "the value sees the object, but reads paint more"
    elif paint["lo"] > 0:
        reads = "the value reads paint"
    else:
        reads = "the value reads neither"
    share = ""
    if paint["mean"] > 0:
        share = f" (the class-specific part is {spec['mean'] / paint['mean']:.0%} of it)"
    contents = ""
    if "contents_target" in overall:
        contents = f"; contents effect {_fmt(overall['contents_target'])}"
    spread = ""
    if "object_specific_sd" in overall:
        spread = (
            f"; in each head's spread over these views: class-specific "
            f"{_fmt(overall['object_specific_sd'])}, paint "
            f"{_fmt(overall['paint_target_sd'], signed=False)}"
        )
    return (
        f"object effect {_fmt(overall['object_target'])} (target head minus the others "
        f"{_fmt(spec)}) vs paint effect {_fmt(paint, signed=False)}{share}{contents}{spread}: "
        f"{reads}"
    )


def model_value_fn(runtime: Any) -> ValueFn:
    """The server's value of images under a model runtime: max over move actions of each
    class head's Q, classes reordered to CATEGORIES."""
    from service.model.preprocess import preprocess
    from service.model.qnetwork import values

    m = runtime.metadata
    order = [list(m.classes).index(c) for c in CATEGORIES]

    def value_fn(images: Sequence[np.ndarray]) -> np.ndarray:
        q = runtime.predict(preprocess(list(images), m.input_size, m.mean, m.std))
        return values(q)[:, order]

    return value_fn


def perception_value_fn(state: Path, input_size: int = 96, threads: int = 1) -> ValueFn:
    """The value of images under a perception trunk's own kind head (train-trunk's state.pt):
    for class c, the largest probability over the image's cells that the cell shows c. What
    the checks give then is whether the trunk sees the target at all, before any value head."""
    import torch

    from service.model.preprocess import preprocess
    from sim_runner.embedded.looks import KINDS
    from sim_runner.learning.perception.model import PerceptionNet

    saved = torch.load(state, weights_only=True, map_location="cpu")
    if not isinstance(saved, dict) or "net" not in saved:
        raise ValueError(f"{state} is not a train-trunk state.pt (no 'net' weights)")
    net = PerceptionNet(len(KINDS), depth_head="depth.weight" in saved["net"])
    net.load_state_dict(saved["net"])
    net.eval()
    torch.set_num_threads(threads)
    order = [KINDS.index(c) for c in CATEGORIES]

    def value_fn(images: Sequence[np.ndarray]) -> np.ndarray:
        x = torch.from_numpy(preprocess(list(images), (input_size, input_size)))
        with torch.no_grad():
            logits, _ = net(x)  # (B, K, gh, gw)
        cells = torch.sigmoid(logits[:, order]).flatten(2)  # (B, classes, cells)
        return cells.max(dim=2).values.numpy().astype(np.float64)

    return value_fn


@dataclass(frozen=True)
class CheckSettings(HouseViews):
    """Where the views come from and how many: the houses (HouseViews; houses None or 0: all of
    the split), points per house, at most views_per_house views per house."""

    split: str = "val"
    points_per_house: int = 16
    views_per_house: int = 15
    resolution: int = 128
    min_share: float = MIN_SHARE
    max_share: float | None = None
    resamples: int = 5000


def check_split(split: str) -> str:
    """split if the checks may draw views from it: one of CHECK_SPLITS, or "seeds:START:COUNT"
    with every seed from NO_SPLIT_SEED on; ValueError otherwise (never the test houses)."""
    seeds = seed_range(split)
    if (seeds is None and split in CHECK_SPLITS) or (
        seeds is not None and seeds.start >= NO_SPLIT_SEED
    ):
        return split
    raise ValueError(
        f"the checks draw views from {', '.join(CHECK_SPLITS)} or seeds:START:COUNT with START "
        f"from {NO_SPLIT_SEED} on (houses of no split), never {split!r}"
    )


def run_checks(
    value_fn: ValueFn, settings: CheckSettings = CheckSettings(), progress: bool = False
) -> tuple[list[View], np.ndarray, dict[str, Any]]:
    """The views, their (V, len(VARIANTS), classes) values and the summary (its verdict)."""
    check_split(settings.split)
    camera = SimCamera(width=settings.resolution, height=settings.resolution)
    env = EmbeddedEnv(camera=camera, resolution_m=RESOLUTION_M)
    scenes = env.scenes(settings.split)
    scenes = scenes[: settings.houses] if settings.houses else scenes
    rng = np.random.default_rng(settings.seed)
    views: list[View] = []
    parts = []
    t0 = time.perf_counter()
    for scene in tqdm(scenes, desc="semantic checks", unit="house", disable=not progress):
        seed = env.scene_seed(scene)
        house = generate_house(seed, RESOLUTION_M, settings.look_noise, settings.world)
        found = find_views(
            env,
            scene,
            house,
            rng,
            settings.points_per_house,
            settings.views_per_house,
            settings.min_share,
            settings.max_share,
        )
        views += found
        parts.append(measure(house, found, value_fn, camera))
    env.close()
    values = np.concatenate(parts) if parts else np.zeros((0, len(VARIANTS), len(CATEGORIES)))
    summary = summarise(views, values, settings.resamples, settings.seed)
    summary["verdict"] = verdict(summary["overall"])
    max_share = undetected_share() if settings.max_share is None else settings.max_share
    summary["settings"] = {**asdict(settings), "max_share": max_share, "houses": len(scenes)}
    summary["wall_s"] = time.perf_counter() - t0
    return views, values, summary


def semantic_checks(
    checkpoint: Path | None = None,
    out: Path | None = None,
    settings: CheckSettings = CheckSettings(),
    *,
    progress: bool = False,
    command: str | None = None,
    perception: Path | None = None,
    input_size: int = 96,
) -> dict[str, Any]:
    """The checks of a checkpoint (None: the shipped default model): the summary dict; with
    out, also its files (write_outputs). What training's report calls. With perception (a
    train-trunk state.pt, at input_size px), the checks of that trunk's kind head instead."""
    from service.inference.loading import load_runtime

    if perception is not None:
        value_fn = perception_value_fn(perception, input_size)
        label, trained = f"{perception} (the perception trunk's kind head)", True
    else:
        loaded = load_runtime(checkpoint, runtime="torch", threads=1)
        value_fn, label = model_value_fn(loaded.runtime), loaded.label
        trained = loaded.runtime.metadata.trained
    views, values, summary = run_checks(value_fn, settings, progress)
    summary = {"checkpoint": label, "trained": trained, **summary}
    summary["command"] = command
    summary["machine"] = cpu_model()
    if out is not None:
        write_outputs(out, views, values, summary, settings)
    return summary


def write_outputs(
    out: Path,
    views: Sequence[View],
    values: np.ndarray,
    summary: dict[str, Any],
    settings: CheckSettings,
) -> list[Path]:
    """semantic-checks.json, views.csv (one row per view: pose, class, share, the values of
    every head under every variant), effects.png and contact-sheet.png (without matplotlib:
    the JSON and CSV only)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "semantic-checks.json", out / "views.csv"]
    paths[0].write_text(json.dumps(summary, indent=2) + "\n")
    with paths[1].open("w", newline="") as f:
        w = csv.writer(f)
        heads = [f"{var}_{c}" for var in VARIANTS for c in CATEGORIES]
        w.writerow(["scene_id", "x", "y", "heading_deg", "category", "objects", "share", *heads])
        for v, vals in zip(views, values):
            pose = [f"{v.x:.4f}", f"{v.y:.4f}", f"{math.degrees(v.heading_rad):.1f}"]
            ids = " ".join(map(str, v.object_ids))
            heads = [f"{x:.5f}" for x in vals.ravel()]
            w.writerow([v.scene_id, *pose, v.category, ids, f"{v.share:.5f}", *heads])
    if importlib.util.find_spec("matplotlib") is None:  # optional: no pictures without it
        return paths
    from sim_runner.learning.analysis.semantic_plots import contact_sheet, effects_plot

    paths.append(effects_plot(summary, out / "effects.png"))
    paths.append(contact_sheet(sheet_rows(views, values, settings), out / "contact-sheet.png"))
    return paths


def sheet_rows(
    views: Sequence[View], values: np.ndarray, settings: CheckSettings, count: int = 6
) -> list[list[tuple[np.ndarray, str]]]:
    """The contact sheet's rows: up to count views (pick_views), each as (image, title) per
    variant, the target head's value in the title; the houses are generated again."""
    camera = SimCamera(width=settings.resolution, height=settings.resolution)
    rows = []
    for i in pick_views(views, count):
        v = views[i]
        seed = EmbeddedEnv.scene_seed(v.scene_id)
        house = generate_house(seed, RESOLUTION_M, settings.look_noise, settings.world)
        head = CATEGORIES.index(v.category)
        row = []
        for k, h in enumerate(variant_houses(house, [v])[0]):
            title = f"{VARIANTS[k]}: {v.category} {values[i, k, head]:.3f}"
            if k == 0:
                title = f"{v.scene_id.split('/')[-1]} {100 * v.share:.2f}%\n{title}"
            row.append((render(h, v.x, v.y, v.heading_rad, camera).rgb, title))
        rows.append(row)
    return rows


def pick_views(views: Sequence[View], count: int) -> list[int]:
    """Indices of up to count views to show: the largest-share view of each class in turn,
    then the next largest, so that every class present appears."""
    order = sorted(range(len(views)), key=lambda i: -views[i].share)
    by_class = {c: [i for i in order if views[i].category == c] for c in CATEGORIES}
    picked: list[int] = []
    rank = 0
    while len(picked) < min(count, len(views)):
        for c in CATEGORIES:
            if rank < len(by_class[c]) and len(picked) < count:
                picked.append(by_class[c][rank])
        rank += 1
    return picked
