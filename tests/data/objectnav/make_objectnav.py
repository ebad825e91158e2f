"""Writes the hand-made habitat-lab ObjectNav split of tests/data/objectnav (the plain source of
its .json.gz files; tests/sim_runner/test_objectnav_data.py checks they match).

    python tests/data/objectnav/make_objectnav.py     # rewrites the files beside it

The split is in habitat-lab's layout (ObjectNavDatasetV1): ``val/val.json.gz`` holds the
category tables and no episodes, ``val/content/<scene>.json.gz`` each scene's episodes and the
goals they share, ``goals_by_category``, keyed ``"<basename of scene_id>_<object_category>"``.
``inline/val/val.json.gz`` is the older layout: one file whose episodes carry their goals and
no object_category. Positions are Habitat's (x, y up, z = -y_world); the scenes are
tests/data/objectnav/scenes.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
IDENTITY = [0.0, 0.0, 0.0, 1.0]
CATEGORY_IDS = {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5}
SCENE_A = "hm3d/val/00800-sceneA/sceneA.basis.glb"
SCENE_B = "data/scene_datasets/mp3d/sceneB/sceneB.glb"  # with habitat-lab's default prefix


def yaw(degrees: float) -> list[float]:
    """[x, y, z, w] of a rotation about +y (habitat's up) by degrees."""
    half = math.radians(degrees) / 2
    return [0.0, math.sin(half), 0.0, math.cos(half)]


def view(x: float, y: float, z: float) -> dict[str, Any]:
    return {"agent_state": {"position": [x, y, z], "rotation": IDENTITY}, "iou": 0.5}


def goal(object_id: int, category: str, position: list[float], *views: dict, **extra) -> dict:
    return {
        "object_id": object_id,
        "object_category": category,
        **extra,
        "position": position,
        "view_points": list(views),
    }


def episode(i: int, scene: str, start: list[float], rotation: list[float], category: str,
            geodesic: float, **extra) -> dict[str, Any]:  # fmt: skip
    return {
        "episode_id": str(i),
        "scene_id": scene,
        **extra.pop("before", {}),
        "start_position": start,
        "start_rotation": rotation,
        "object_category": category,
        "info": {"geodesic_distance": geodesic, **extra.pop("info", {})},
        "goals": [],
        **extra,
    }


SPLIT = {
    "episodes": [],
    "category_to_task_category_id": CATEGORY_IDS,
    "category_to_scene_annotation_category_id": CATEGORY_IDS,
}

CONTENT_A = {
    "episodes": [
        episode(
            0,
            SCENE_A,
            [1.0, 0.1, -2.0],
            IDENTITY,
            "chair",
            2.5,
            before={"scene_dataset_config": "hm3d/hm3d_annotated_basis.scene_dataset_config.json"},
            info={"euclidean_distance": 2.0, "closest_goal_object_id": 11},
            shortest_paths=None,
            start_room=None,
        ),
        episode(1, SCENE_A, [2.0, 0.1, -1.0], yaw(90), "sofa", 4.0),
        episode(2, SCENE_A, [2.0, 0.1, -1.0], IDENTITY, "plant", 3.0),
        episode(3, SCENE_A, [0.5, 0.1, -0.5], yaw(-90), "toilet", 7.5),
    ],
    "goals_by_category": {
        "sceneA.basis.glb_chair": [
            goal(
                11,
                "chair",
                [3.0, 0.5, -2.0],
                view(2.5, 0.1, -2.0),
                view(3.5, 0.1, -2.0),
                object_name="office chair_11",
            ),
            goal(12, "chair", [1.0, 0.5, -4.0], view(1.0, 0.1, -3.5)),
        ],
        "sceneA.basis.glb_sofa": [goal(21, "sofa", [4.0, 0.4, 0.0], view(4.0, 0.1, -0.6))],
        "sceneA.basis.glb_plant": [goal(31, "plant", [0.0, 0.4, 0.0], view(0.3, 0.1, 0.0))],
        "sceneA.basis.glb_toilet": [
            goal(41, "toilet", [6.0, 0.4, -5.0], view(6.0, 0.1, -4.5), view(5.5, 0.1, -5.0))
        ],
    },
}

CONTENT_B = {
    "episodes": [
        episode(0, SCENE_B, [1.0, 3.1, 1.0], yaw(180), "bed", 5.5),  # on the upper floor
        episode(1, SCENE_B, [1.0, 0.1, 1.0], IDENTITY, "tv_monitor", 2.0),
    ],
    "goals_by_category": {
        "sceneB.glb_bed": [goal(5, "bed", [3.0, 3.4, -1.0], view(2.5, 3.1, -1.0))],
        "sceneB.glb_tv_monitor": [goal(6, "tv_monitor", [0.0, 1.0, 0.0], view(0.5, 0.1, 0.0))],
    },
}


def inline(episode_: dict[str, Any], *goals: dict) -> dict[str, Any]:
    """An episode of the older layout: its goals inline and, as in those files, no
    object_category (habitat-lab takes it from the first goal's)."""
    out = {k: v for k, v in episode_.items() if k != "object_category"}
    return {**out, "goals": list(goals)}


#: The older layout: one file, no content folder, no goals_by_category.
INLINE = {
    "episodes": [
        inline(
            episode(0, SCENE_A, [1.0, 0.1, -2.0], IDENTITY, "chair", 2.5),
            *CONTENT_A["goals_by_category"]["sceneA.basis.glb_chair"],
        ),
        inline(
            episode(1, SCENE_A, [0.5, 0.1, -0.5], yaw(-90), "toilet", 7.5),
            *CONTENT_A["goals_by_category"]["sceneA.basis.glb_toilet"],
        ),
        {  # object_category given too: the first goal's still wins, as in habitat-lab
            **episode(2, SCENE_B, [1.0, 3.1, 1.0], yaw(180), "plant", 5.5),
            "goals": CONTENT_B["goals_by_category"]["sceneB.glb_bed"],
        },
    ],
    "category_to_task_category_id": CATEGORY_IDS,
    "category_to_scene_annotation_category_id": CATEGORY_IDS,
}

#: Relative path -> the decoded JSON of each file.
FILES: dict[str, Any] = {
    "val/val.json.gz": SPLIT,
    "val/content/sceneA.json.gz": CONTENT_A,
    "val/content/sceneB.json.gz": CONTENT_B,
    "inline/val/val.json.gz": INLINE,
}


def encode(body: Any) -> bytes:
    """A file's bytes: JSON as the files have it, gzipped without a name or time (reproducible)."""
    text = json.dumps(body, indent=1).encode("utf-8")
    return gzip.compress(text, mtime=0)


def write(root: Path = HERE) -> list[Path]:
    out = []
    for rel, body in FILES.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(encode(body))
        out.append(path)
    return out


if __name__ == "__main__":
    for p in write():
        print(p.relative_to(HERE))
