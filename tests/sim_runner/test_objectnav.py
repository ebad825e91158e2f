"""habitat-lab ObjectNav datasets read directly, on a small hand-made split in tests/data
(its plain source: tests/data/objectnav/make_objectnav.py).

The split (tests/data/objectnav/val) is in habitat-lab's real layout: val.json.gz with the
category tables and no episodes, and content/<scene>.json.gz per scene with its episodes and
goals_by_category. sceneA is HM3D-style (chair, sofa, plant, toilet; a scene dataset config),
sceneB MP3D-style (its scene id carries habitat-lab's data/scene_datasets/ prefix) with a bed
episode on an upper floor (start height 3.1 m) and a tv_monitor one.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim_runner.habitat_categories import read_category_table, target_category
from sim_runner.habitat_geometry import quaternion_to_heading
from sim_runner.objectnav import is_objectnav_file, read_objectnav
from sim_runner.simulators import (
    SimOptions,
    SimulatorUnavailable,
    env_factory,
    read_habitat_split,
)

HAS_HABITAT = importlib.util.find_spec("habitat_sim") is not None
SPLIT = Path(__file__).resolve().parents[1] / "data" / "objectnav" / "val" / "val.json.gz"


def test_the_split_reads_every_content_file_in_order() -> None:
    split = read_objectnav(SPLIT)
    ids = [e.episode_id for e in split.episodes]
    # plant and tv_monitor have no value head: skipped and counted, not relabelled.
    assert ids == ["sceneA-0", "sceneA-1", "sceneA-3", "sceneB-0"]
    assert split.skipped == {"plant": 1, "tv_monitor": 1}
    assert [e.category for e in split.episodes] == ["chair", "couch", "toilet", "bed"]
    assert split.scene_dataset_config == "hm3d/hm3d_annotated_basis.scene_dataset_config.json"


def test_starts_heights_and_distances_follow_the_habitat_frames() -> None:
    chair, sofa, toilet, bed = read_objectnav(SPLIT).episodes
    # Habitat (x, y up, z) -> world (x, -z); rotation theta about +y -> heading theta + pi/2.
    assert chair.start[:2] == pytest.approx((1.0, 2.0))
    assert chair.start[2] == pytest.approx(math.pi / 2)
    assert abs(math.remainder(sofa.start[2] - math.pi, 2 * math.pi)) < 1e-9
    assert toilet.start[2] == pytest.approx(0.0, abs=1e-9)
    assert (chair.shortest_m, chair.difficulty) == (2.5, "easy")
    assert (toilet.shortest_m, toilet.difficulty) == (7.5, "hard")
    assert chair.start_floor_height_m == pytest.approx(0.1)
    assert bed.start_floor_height_m == pytest.approx(3.1)  # the upper floor is kept
    assert bed.start[2] == pytest.approx(quaternion_to_heading([0, 1, 0, 0]))


def test_view_points_are_shared_per_scene_and_category() -> None:
    split = read_objectnav(SPLIT)
    a = "hm3d/val/00800-sceneA/sceneA.basis.glb"
    chair = split.view_points[(a, "chair")]
    assert chair.dtype == np.float32 and chair.shape == (3, 3)  # both chairs' view points
    assert np.allclose(chair[0], [2.5, 0.1, -2.0])
    assert split.view_points[(a, "toilet")].shape == (2, 3)
    assert ("data/scene_datasets/mp3d/sceneB/sceneB.glb", "bed") in split.view_points
    assert not any(c in ("plant", "tv_monitor") for _, c in split.view_points)


def test_scenes_dir_is_joined_as_habitat_lab_does(tmp_path: Path) -> None:
    split = read_objectnav(SPLIT, scenes_dir=tmp_path)
    assert split.scenes == [
        str(tmp_path / "hm3d/val/00800-sceneA/sceneA.basis.glb"),
        str(tmp_path / "mp3d/sceneB/sceneB.glb"),  # the data/scene_datasets/ prefix stripped
    ]


def test_scene_filter_and_limit() -> None:
    assert [e.episode_id for e in read_objectnav(SPLIT, scenes=["sceneB"]).episodes] == ["sceneB-0"]
    assert [e.episode_id for e in read_objectnav(SPLIT, limit=2).episodes] == [
        "sceneA-0",
        "sceneA-1",
    ]
    by_folder = read_objectnav(SPLIT, scenes=["00800-sceneA"])
    assert {e.scene_id for e in by_folder.episodes} == {"hm3d/val/00800-sceneA/sceneA.basis.glb"}


def test_other_files_are_refused(tmp_path: Path) -> None:
    ours = tmp_path / "ours.json.gz"
    with gzip.open(ours, "wt") as f:
        json.dump({"format": "vlv-episodes/1", "meta": {}, "episodes": []}, f)
    assert is_objectnav_file(SPLIT) and not is_objectnav_file(ours)
    assert not is_objectnav_file(tmp_path / "missing.json.gz")
    broken = tmp_path / "broken.json.gz"
    with gzip.open(broken, "wt") as f:
        json.dump(
            {
                "episodes": [
                    {
                        "scene_id": "s.glb",
                        "start_position": [0, 0, 0],
                        "start_rotation": [0, 0, 0, 1],
                        "object_category": "bed",
                        "info": {},
                    }
                ]
            },
            f,
        )
    with pytest.raises(ValueError, match="geodesic_distance"):
        read_objectnav(broken)
    body = json.loads(gzip.decompress(broken.read_bytes()))
    body["episodes"][0].update(episode_id="7\x00", info={"geodesic_distance": 2.0})
    nul = tmp_path / "nul.json.gz"
    nul.write_bytes(gzip.compress(json.dumps(body).encode()))
    with pytest.raises(ValueError, match="holds a NUL character"):
        read_objectnav(nul)


def habitat_options(**kw) -> SimOptions:
    base = dict(sim="habitat", episodes_file=SPLIT, resolution=64, hfov=79.0, split="test")
    return SimOptions(**{**base, **kw})


def test_habitat_options_say_what_is_missing(tmp_path: Path) -> None:
    with pytest.raises(SimulatorUnavailable, match="needs --episodes-file"):
        read_habitat_split(habitat_options(episodes_file=None))
    with pytest.raises(SimulatorUnavailable, match="no such file"):
        read_habitat_split(habitat_options(episodes_file=tmp_path / "none.json.gz"))
    assert len(read_habitat_split(habitat_options(episodes=3)).episodes) == 3


@pytest.mark.skipif(HAS_HABITAT, reason="checks the message given where habitat-sim is absent")
def test_without_habitat_sim_the_factory_says_how_to_get_it() -> None:
    with pytest.raises(SimulatorUnavailable, match="conda install habitat-sim"):
        env_factory(habitat_options())


TABLES = SPLIT.parents[2] / "category_tables"


def test_category_tables_map_raw_labels_through_mpcat40() -> None:
    hm3d = read_category_table(TABLES / "hm3dsem_category_mappings.tsv")
    mp3d = read_category_table(TABLES / "matterport_category_mappings.tsv")
    for table in (hm3d, mp3d):
        assert table["armchair"] == "chair" and table["couch"] == "couch"
        assert "table" not in table and "wall tv" not in table  # mpcat40 table is any table
    assert hm3d["sofa chair"] == "chair" and hm3d["toilet seat"] == "toilet"
    assert hm3d["bed frame"] == "bed" and "flowers" not in hm3d
    assert target_category("Toilet_Seat", hm3d) == "toilet"
    assert target_category("office desk", mp3d) is None


def test_a_file_in_neither_format_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "t.csv"
    bad.write_text("raw,category\nchair,chair\n")
    with pytest.raises(ValueError, match="neither"):
        read_category_table(bad)
