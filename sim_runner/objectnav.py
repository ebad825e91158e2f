"""habitat-lab's ObjectNav episode datasets, read directly (no habitat-lab import).

A dataset split is a gzipped JSON file (``objectnav/hm3d/v1/val/val.json.gz``) and, beside it, a
``content/`` folder with one ``<scene>.json.gz`` per scene. habitat-lab reads the split file,
then every content file when the folder exists; the split file then usually holds no episodes,
only the category tables. Each content file holds its scene's ``episodes`` and the goals they
share, ``goals_by_category``, keyed ``"<basename of scene_id>_<object_category>"``.

An episode gives ``scene_id`` (relative to the scenes folder; habitat-lab strips a leading
``data/scene_datasets/`` and joins its ``scenes_dir``), ``start_position`` (Habitat x, y up, z),
``start_rotation`` (a quaternion, [x, y, z, w]), ``object_category`` and
``info.geodesic_distance``. Each goal has ``view_points``: agent states around the object
whose positions the success measure's distance is taken to. Older files (no
``goals_by_category``; each episode carries its own ``goals``) may leave ``object_category``
out: habitat-lab then takes it from the first goal's, and so does this reader.

The categories are the dataset's own: HM3D ObjectNav has chair, bed, plant, toilet,
tv_monitor and sofa; MP3D's 21 include table, which covers desks, coffee and side tables.
:data:`DATASET_CATEGORIES` maps the ones the shipped value model has a head for; episodes of the
others are not run, never relabelled: they are counted (:attr:`ObjectNavSplit.skipped`) and kept
with their start's distance to the goal (:attr:`ObjectNavSplit.unknown`), so that a benchmark
run can score them as failures. Read with ``own_categories``, a split keeps the dataset's own
classes instead (its split file's ``category_to_task_category_id``, in id order), for a model
of those classes; read with ``classes`` (a served model's), each category is mapped onto them
(:func:`category_mapping`): its own name where the model has that class, else its
DATASET_CATEGORIES name where the model has that (the five's couch for sofa).
"""

from __future__ import annotations

import gzip
import json
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.episodes import Episode
from sim_runner.habitat_geometry import habitat_to_world, quaternion_to_heading
from sim_runner.metrics import difficulty

#: ObjectNav dataset categories -> the value model's. Not here, so skipped: plant, tv_monitor,
#: MP3D's table (desks, coffee and side tables) and its other non-target classes.
DATASET_CATEGORIES: dict[str, str] = {
    "bed": "bed",
    "chair": "chair",
    "couch": "couch",
    "sofa": "couch",
    "dining_table": "dining_table",
    "dining table": "dining_table",
    "toilet": "toilet",
}

#: habitat-lab's default prefix of scene ids, stripped before its scenes folder is joined.
SCENE_PATH_PREFIX = "data/scene_datasets/"


@dataclass(frozen=True)
class UnknownEpisode:
    """An episode of a category the value model has no head for: its id (as Episode's), the
    dataset's category and the start's geodesic distance to the goal (info.geodesic_distance,
    what habitat-lab's distance_to_goal reads for an agent that stops where it starts)."""

    episode_id: str
    category: str
    distance_m: float


@dataclass
class ObjectNavSplit:
    """The episodes of a dataset split, in file order, with their goals' view points.

    view_points: (scene_id, our category) -> (N, 3) float32 Habitat positions, every view point
    of every goal object of that category in the scene. skipped: the dataset's category ->
    episodes left out because the value model has no head for it; unknown: those episodes
    (after the scene filter; with ``limit``, those met before it was reached), each as
    :class:`UnknownEpisode`. scene_dataset_config: the episodes' ``scene_dataset_config``
    (habitat-lab takes the first episode's), or None. categories: the classes its episodes'
    categories are of, in order (the five CATEGORIES, or the dataset's own).
    """

    categories: tuple[str, ...] = CATEGORIES
    episodes: list[Episode] = field(default_factory=list)
    view_points: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    unknown: list[UnknownEpisode] = field(default_factory=list)
    scene_dataset_config: str | None = None

    @property
    def scenes(self) -> list[str]:
        """The scene ids of the episodes, in first-seen order."""
        return list(dict.fromkeys(e.scene_id for e in self.episodes))


def is_objectnav_file(path: str | Path) -> bool:
    """Whether path is a habitat-lab episode file (gzipped JSON with an ``episodes`` list and
    no ``format`` of ours)."""
    try:
        body = _read(Path(path))
    except (OSError, ValueError):
        return False
    return isinstance(body, dict) and "format" not in body and "episodes" in body


def read_objectnav(
    path: str | Path,
    *,
    scenes_dir: str | Path | None = None,
    scenes: Iterable[str] | None = None,
    limit: int | None = None,
    own_categories: bool = False,
    classes: Sequence[str] | None = None,
) -> ObjectNavSplit:
    """Read a split file and its content files.

    scenes_dir: joined before each scene id, as habitat-lab's ``dataset.scenes_dir`` (default:
    the ids as written). scenes: keep only episodes whose scene id, or its file name without
    extensions, or its folder name, is one of these. limit: the first ``limit`` episodes in file
    order (content files sorted by name, as habitat-lab lists them), after the scene filter and
    after skipped categories. own_categories: keep the dataset's classes (HM3D's six) rather
    than map them to the five CATEGORIES; classes: map them onto these (a model's classes, in
    its order; the split's categories are then these) rather than the five. Raises ValueError
    for a file that is not an ObjectNav split (or, with own_categories, one that names no
    classes).
    """
    path = Path(path)
    top = _read(path)
    if not isinstance(top, dict) or not isinstance(top.get("episodes"), list):
        raise ValueError(f"{path} is not a habitat-lab episode dataset (no 'episodes' list)")
    files = [(path, top)]
    content = path.parent / "content"
    if content.is_dir():
        files += [(p, _read(p)) for p in sorted(content.glob("*.json.gz"))]
    wanted = set(scenes) if scenes is not None else None
    names = dataset_categories(top, path) if own_categories else classes
    mapping = category_mapping(names) if names else DATASET_CATEGORIES
    split = ObjectNavSplit(categories=tuple(names) if names else CATEGORIES)
    skipped: Counter[str] = Counter()
    for file, body in files:
        goals = body.get("goals_by_category")
        for index, raw in enumerate(body.get("episodes", [])):
            if limit is not None and len(split.episodes) >= limit:
                break
            scene_id = _scene_path(str(raw["scene_id"]), scenes_dir)
            if wanted is not None and not wanted & _scene_names(scene_id):
                continue
            named = _dataset_category(raw, goals is None, file, index)
            category = mapping.get(named)
            if category is None:
                skipped[named] += 1
                split.unknown.append(_unknown(raw, named, scene_id, index, file))
                continue
            episode = _episode(raw, scene_id, category, index, file)
            split.episodes.append(episode)
            key = (scene_id, category)
            if key not in split.view_points:
                goals_key = f"{os.path.basename(str(raw['scene_id']))}_{named}"
                split.view_points[key] = _view_points(
                    (goals or {}).get(goals_key) or raw.get("goals")
                )
            if split.scene_dataset_config is None and raw.get("scene_dataset_config"):
                split.scene_dataset_config = str(raw["scene_dataset_config"])
    split.skipped = dict(sorted(skipped.items()))
    return split


def category_mapping(classes: Sequence[str]) -> dict[str, str]:
    """The dataset's category names -> classes: each class is itself, and a DATASET_CATEGORIES
    name maps to its class where classes hold that (sofa -> couch for the five; sofa -> sofa for
    HM3D's six)."""
    return {
        **{k: v for k, v in DATASET_CATEGORIES.items() if v in classes},
        **{c: c for c in classes},
    }


def _dataset_category(raw: Mapping[str, Any], inline_goals: bool, file: Path, index: int) -> str:
    """The episode's category as habitat-lab reads it: a file without goals_by_category (the
    older layout, each episode with its own goals) takes it from the first goal's
    object_category (ObjectNavDatasetV1.dedup_goals), else the episode's object_category."""
    goals = raw.get("goals") or []
    if inline_goals and goals and goals[0].get("object_category") is not None:
        return str(goals[0]["object_category"])
    if raw.get("object_category") is not None:
        return str(raw["object_category"])
    if inline_goals:
        raise ValueError(
            f"{file}: episode {index} has no object_category and no goals to take it from"
        )
    raise ValueError(
        f"{file}: episode {index} has no object_category (habitat-lab needs it to find the "
        "episode's goals in the file's goals_by_category)"
    )


def dataset_categories(top: Mapping[str, Any], path: Path) -> tuple[str, ...]:
    """A split file's classes in task id order (its ``category_to_task_category_id``)."""
    table = top.get("category_to_task_category_id")
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{path} names no classes (no category_to_task_category_id)")
    return tuple(sorted(table, key=lambda c: table[c]))


def _read(path: Path) -> Any:
    with gzip.open(path, "rt", encoding="utf-8") as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not valid JSON: {exc}") from exc


def _scene_path(scene_id: str, scenes_dir: str | Path | None) -> str:
    if scenes_dir is None:
        return scene_id
    if scene_id.startswith(SCENE_PATH_PREFIX):
        scene_id = scene_id[len(SCENE_PATH_PREFIX) :]
    return str(Path(scenes_dir) / scene_id)


def _scene_names(scene_id: str) -> set[str]:
    """The names a scene goes by: its id, its file name without extensions, its folder."""
    p = Path(scene_id)
    return {scene_id, p.name.split(".")[0], p.parent.name}


def _geodesic(raw: Mapping[str, Any], index: int, file: Path) -> float:
    shortest = (raw.get("info") or {}).get("geodesic_distance")
    if not isinstance(shortest, (int, float)) or not np.isfinite(shortest) or shortest < 0:
        raise ValueError(
            f"{file}: episode {index} has no usable info.geodesic_distance ({shortest!r})"
        )
    return float(shortest)


def _episode_id(raw: Mapping[str, Any], scene_id: str, index: int, file: Path) -> str:
    # habitat-lab numbers episodes per content file, so the scene keeps ids unique.
    scene = Path(scene_id).name.split(".")[0]
    episode_id = f"{scene}-{raw.get('episode_id', index)}"
    if "\x00" in episode_id:
        raise ValueError(f"{file}: episode {index}'s id {episode_id!r} holds a NUL character")
    return episode_id


def _unknown(
    raw: Mapping[str, Any], category: str, scene_id: str, index: int, file: Path
) -> UnknownEpisode:
    distance = _geodesic(raw, index, file)
    return UnknownEpisode(_episode_id(raw, scene_id, index, file), category, distance)


def _episode(raw: Mapping[str, Any], scene_id: str, category: str, index: int, file: Path):
    position = np.asarray(raw["start_position"], dtype=np.float64).reshape(3)
    x, y = habitat_to_world(position)
    heading = quaternion_to_heading(np.asarray(raw["start_rotation"], dtype=np.float64))
    shortest = _geodesic(raw, index, file)
    return Episode(
        episode_id=_episode_id(raw, scene_id, index, file),
        scene_id=scene_id,
        category=category,
        start=(x, y, heading),
        shortest_m=float(shortest),
        difficulty=difficulty(float(shortest)),
        start_floor_height_m=float(position[1]),
    )


def _view_points(goals: Any) -> np.ndarray:
    points = [
        vp["agent_state"]["position"]
        for goal in goals or []
        for vp in goal.get("view_points") or []
    ]
    return np.asarray(points, dtype=np.float32).reshape(-1, 3)
