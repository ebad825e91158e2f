"""A Habitat run's data fails loudly before its first episode: a missing scene dataset config,
a scene without semantic annotations, a category table that matches no object, an episode
habitat-lab could not read. Each is one line naming the file and the fix (the harness's
``error: ...``, exit 2), never a traceback. Older episode files without object_category read as
habitat-lab reads them.

The scenes run in the test double of habitat_sim (tests/fakes); the checks are the harness's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim_runner.habitat_checks import SceneDataError
from sim_runner.objectnav import read_objectnav
from sim_runner.simulators import SimOptions, SimulatorUnavailable, env_factory
from tests.sim_runner.test_habitat_fake import HM3D_TABLE, SCENE_A, SCENES, make_env
from tests.sim_runner.test_objectnav_data import DATA, generator

SPLIT = DATA / "val" / "val.json.gz"
INLINE = DATA / "inline" / "val" / "val.json.gz"


def options(**kw) -> SimOptions:
    base = dict(
        sim="habitat", episodes_file=SPLIT, scenes_dir=SCENES, category_table=HM3D_TABLE,
        resolution=32,
    )  # fmt: skip
    return SimOptions(**{**base, **kw})


def one_episode_split(tmp_path: Path, scene: str, **fields) -> Path:
    """A split file of one chair episode in scene (absolute), fields added to the episode."""
    gen = generator()
    ep = gen.episode(0, scene, [1.0, 0.1, -2.0], gen.IDENTITY, "chair", 2.5)
    body = {
        "episodes": [{**ep, **fields}],
        "goals_by_category": {f"{Path(scene).name}_chair": []},
        "category_to_task_category_id": gen.CATEGORY_IDS,
        "category_to_scene_annotation_category_id": gen.CATEGORY_IDS,
    }
    path = tmp_path / "split" / "val.json.gz"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gen.encode(body))
    return path


# ---- older episode files ----------------------------------------------------------------------


def test_an_older_file_takes_each_category_from_its_first_goal() -> None:
    split = read_objectnav(INLINE, scenes_dir=SCENES)
    assert [e.category for e in split.episodes] == ["chair", "toilet", "bed"]
    assert split.skipped == {}  # the third says "plant", but its first goal is a bed
    assert split.view_points[(SCENE_A, "chair")].shape == (3, 3)  # both chairs' view points
    assert np.allclose(split.view_points[(SCENE_A, "toilet")][:, 0], [6.0, 5.5])


def test_an_episode_without_any_category_is_named(habitat_sim, tmp_path: Path) -> None:
    gen = generator()
    ep = {k: v for k, v in gen.INLINE["episodes"][0].items() if k != "goals"}
    path = tmp_path / "val.json.gz"
    path.write_bytes(gen.encode({"episodes": [ep]}))
    with pytest.raises(ValueError, match=r"val.json.gz: episode 0 has no object_category and no"):
        read_objectnav(path)
    with pytest.raises(SimulatorUnavailable, match="episode 0 has no object_category"):
        env_factory(options(episodes_file=path))  # the harness's error, not a KeyError


# ---- the scene dataset config ----------------------------------------------------------------


def test_the_episodes_config_is_found_under_the_scenes_folder(habitat_sim) -> None:
    env_factory(options())()  # the test split's config is relative to --scenes-dir
    config = habitat_sim.LOG[-1].sim_cfg.scene_dataset_config_file
    assert config == str(SCENES / "hm3d/hm3d_annotated_basis.scene_dataset_config.json")


def test_a_missing_scene_dataset_config_fails_before_any_scene_loads(
    habitat_sim, tmp_path: Path
) -> None:
    habitat_sim.LOG.clear()
    with pytest.raises(SimulatorUnavailable, match=r"--scene-dataset .*nope.json: no such file"):
        env_factory(options(scene_dataset=tmp_path / "nope.json"))
    split = one_episode_split(tmp_path, SCENE_A, scene_dataset_config="hm3d/missing.json")
    with pytest.raises(SimulatorUnavailable) as exc:
        env_factory(options(episodes_file=split))
    message = str(exc.value)
    assert "hm3d/missing.json or " in message and str(SCENES / "hm3d/missing.json") in message
    assert "pass --scene-dataset PATH" in message
    assert habitat_sim.LOG == []  # no simulator was configured


# ---- scenes and category tables --------------------------------------------------------------


def unannotated_scene(tmp_path: Path) -> str:
    spec = json.loads(Path(SCENE_A).read_text())
    path = tmp_path / "bare.basis.glb"
    path.write_text(json.dumps({**spec, "semantic": False}))
    return str(path)


def test_a_scene_without_annotations_is_refused_by_name(habitat_sim, tmp_path: Path) -> None:
    bare = unannotated_scene(tmp_path)
    env = make_env(habitat_sim)
    with pytest.raises(SceneDataError, match=r"bare.basis.glb: the scene has no semantic anno"):
        env.load(bare)
    with pytest.raises(RuntimeError, match="no scene loaded"):
        env.objects()  # no half-loaded scene stays current
    env.load(SCENE_A)  # and the env is still usable
    assert env.objects()
    split = one_episode_split(tmp_path, bare)
    with pytest.raises(SimulatorUnavailable, match=r"hm3d_annotated_basis\.scene_dataset_config"):
        env_factory(options(episodes_file=split))


def test_a_category_table_that_matches_nothing_is_refused(habitat_sim, tmp_path: Path) -> None:
    table = tmp_path / "lamps.tsv"
    table.write_text("raw_category\tcategory\tmpcat40\nlamp\tlamp\tlighting\n")
    with pytest.raises(SimulatorUnavailable) as exc:
        env_factory(options(category_table=table))
    message = str(exc.value)
    assert f"the category table {table} matches none of its 5 objects" in message
    assert "'armchair'" in message and "hm3dsem_category_mappings.tsv" in message


def test_the_command_line_says_it_in_one_line(habitat_sim, tmp_path: Path, capsys) -> None:
    from sim_runner.commands import main

    argv = [
        "eval", "--sim", "habitat", "--episodes-file", str(SPLIT), "--scenes-dir", str(SCENES),
        "--scene-dataset", str(tmp_path / "nope.json"), "--out", str(tmp_path / "run"),
    ]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --scene-dataset ") and "Traceback" not in err
    assert not (tmp_path / "run").exists()  # before the run folder is made
