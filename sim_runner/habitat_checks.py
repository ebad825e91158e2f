"""Checks of a Habitat run's data before its first episode, each failing in one sentence that
names the file and the fix (habitat-sim itself goes on quietly: a missing scene dataset config
becomes an empty dataset, a scene without annotations renders a blank semantic camera, and a
category table that matches nothing leaves the agent with no goal it can see).

- :func:`resolve_scene_dataset`: the ``*.scene_dataset_config.json`` a run names, found as
  written (habitat-lab reads the episodes' own relative to its working folder) or, for the
  episodes' own, under the scenes folder as their scene ids are (after habitat-lab's
  ``data/scene_datasets/`` prefix);
- :func:`require_annotations`: a loaded scene has semantic annotations;
- :func:`check_scenes`: every scene of a run loads with annotations and has objects of our
  categories through the category table.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

#: habitat-lab's prefix of dataset paths (objectnav.SCENE_PATH_PREFIX), with or without "./".
_PREFIXES = ("./data/scene_datasets/", "data/scene_datasets/", "./")
_SHOWN_LABELS = 5


class SceneDataError(ValueError):
    """A scene or dataset file that cannot run ObjectNav; the message names it and the fix."""


def resolve_scene_dataset(
    config: str | None, scenes_dir: str | Path | None, *, explicit: bool
) -> str | None:
    """The scene dataset config to give habitat-sim (None and "default" as they are).

    explicit: named by the user (--scene-dataset), so only the path as written counts; else
    the episodes' own, also looked for under scenes_dir. SceneDataError when it is not there.
    """
    if config is None or config == "default":
        return config
    if Path(config).is_file():
        return config
    if explicit:
        raise SceneDataError(
            f"--scene-dataset {config}: no such file (the dataset's *.scene_dataset_config.json)"
        )
    tried = [config]
    if scenes_dir is not None:
        rel = next((config[len(p) :] for p in _PREFIXES if config.startswith(p)), config)
        under = Path(scenes_dir) / rel
        if under.is_file():
            return str(under)
        tried.append(str(under))
    raise SceneDataError(
        f"the episodes' scene dataset config {' or '.join(tried)} is not there: pass "
        "--scene-dataset PATH (the dataset's *.scene_dataset_config.json, e.g. "
        "hm3d_annotated_basis.scene_dataset_config.json) or --scenes-dir, the folder it is in"
    )


def scene_labels(semantic_scene: Any) -> list[str]:
    """The raw labels of a semantic scene's objects (all of them, ours or not)."""
    objects = [o for o in getattr(semantic_scene, "objects", None) or [] if o is not None]
    return [o.category.name() if o.category is not None else "" for o in objects]


def require_annotations(scene_id: str, semantic_scene: Any) -> None:
    """SceneDataError when a loaded scene has no annotated object."""
    if scene_labels(semantic_scene):
        return
    raise SceneDataError(
        f"{scene_id}: the scene has no semantic annotations (habitat-sim's semantic scene is "
        "empty), so no goal object can be seen. HM3D: put the scene's .semantic.glb and "
        ".semantic.txt beside it and use the annotated scene dataset config "
        "(hm3d_annotated_basis.scene_dataset_config.json); MP3D: its .house file"
    )


def check_scenes(make_env: Callable[[], Any], scenes: Iterable[str], table: str | None) -> None:
    """Load every scene once in one env (a HabitatEnv): SceneDataError for the first scene
    without annotations, or whose objects the category table (a file name, or None for the
    built-in names) maps none of to our categories."""
    env = make_env()
    try:
        for scene in scenes:
            env.load(scene)  # require_annotations runs here
            if env.objects():
                continue
            labels = sorted({n for n in env.labels() if n})
            shown = ", ".join(repr(n) for n in labels[:_SHOWN_LABELS])
            which = f"the category table {table}" if table else "the built-in label names"
            raise SceneDataError(
                f"{scene}: {which} matches none of its {len(env.labels())} objects (labels "
                f"such as {shown}): pass --category-table with the dataset's own table "
                "(HM3D: hm3dsem_category_mappings.tsv, MP3D: matterport_category_mappings.tsv)"
            )
    finally:
        env.close()
