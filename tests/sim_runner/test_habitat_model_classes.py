"""`eval --sim habitat` runs the dataset's categories with the served model's own heads.

The eval asks its server for the model's classes (GET /v1/model) before it reads the episodes
and maps the dataset's categories onto them: a six-class HM3D model (chair, bed, plant, toilet,
tv_monitor, sofa) runs a tv_monitor episode with its tv_monitor head; the shipped five-class
model has no such head, so under the benchmark preset that episode is scored as a failure and
counted in the coverage line. The scenes run in the test double of habitat_sim (tests/fakes);
the server is the one the eval spawns, on a tiny untrained checkpoint of each class list.
"""

from __future__ import annotations

import json
from pathlib import Path

from client.vocabulary import CATEGORIES
from service.model.checkpoint import save_checkpoint, untrained_model
from sim_runner.metrics import EpisodeRecord
from sim_runner.objectnav import category_mapping, read_objectnav

DATA = Path(__file__).resolve().parents[1] / "data"
SPLIT = DATA / "objectnav/val/val.json.gz"
HM3D = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")


def checkpoint(folder: Path, classes: tuple[str, ...]) -> Path:
    model, metadata = untrained_model((32, 32), classes=classes)
    return save_checkpoint(folder / "vlv-qnet.pt", model, metadata)


def run_eval(habitat_sim, tmp_path: Path, classes: tuple[str, ...], capsys) -> Path:
    """`eval --benchmark hm3d-objectnav` on sceneB (a bed upstairs, a tv), 32 x 24 images and
    3 steps, its own server serving an untrained checkpoint of classes."""
    from sim_runner.commands import main

    out = tmp_path / "run"
    argv = [
        "eval", "--benchmark", "hm3d-objectnav", "--episodes-file", str(SPLIT),
        "--scenes-dir", str(DATA / "objectnav/scenes"), "--scenes", "sceneB",
        "--category-table", str(DATA / "category_tables/hm3dsem_category_mappings.tsv"),
        "--image-width", "32", "--image-height", "24", "--max-steps", "3",
        "--checkpoint", str(checkpoint(tmp_path, classes)), "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err[-3000:]
    return out


def records(out: Path) -> list[EpisodeRecord]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [EpisodeRecord.from_dict(json.loads(line)) for line in lines]


def test_a_six_class_model_runs_the_tv_with_its_own_head(habitat_sim, tmp_path, capsys) -> None:
    out = run_eval(habitat_sim, tmp_path, HM3D, capsys)
    assert [(r.episode_id, r.category) for r in records(out)] == [
        ("sceneB-0", "bed"),
        ("sceneB-1", "tv_monitor"),  # a session of the model's tv_monitor class
    ]
    summary = json.loads((out / "summary.json").read_text())
    config = summary["config"]
    assert config["classes"] == list(HM3D) and config["unknown_episodes"] == []
    assert config["skipped_categories"] == {}
    assert config["habitat_metrics"]["unknown_by_category"] == {}
    assert summary["categories"] == list(HM3D)
    assert summary["counts"]["by_class"]["tv_monitor"] == 1
    tables = " ".join((out / "tables.md").read_text().split())
    assert "Tv Monitor" in tables and "Couch" not in tables
    assert "coverage: 2 of 2 episodes run (every category is known)" in tables
    # `report` on the folder keeps the model's classes as the tables' columns.
    from sim_runner.commands import main

    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    merged = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert merged["categories"] == list(HM3D) and merged["config"]["classes"] == list(HM3D)
    assert "Tv Monitor" in (tmp_path / "report" / "tables.md").read_text()


def test_the_five_class_model_counts_the_tv_unknown(habitat_sim, tmp_path, capsys) -> None:
    out = run_eval(habitat_sim, tmp_path, CATEGORIES, capsys)
    assert [(r.episode_id, r.category) for r in records(out)] == [("sceneB-0", "bed")]
    summary = json.loads((out / "summary.json").read_text())
    config = summary["config"]
    assert config["unknown_episodes"] == [
        {"episode_id": "sceneB-1", "category": "tv_monitor", "distance_m": 2.0}
    ]
    (block,) = config["habitat_metrics"]["stops"]["policy"].values()
    assert block["n"] == 2 and block["run"] == 1  # the tv scored as a failure
    assert summary["categories"] == list(CATEGORIES)
    tables = " ".join((out / "tables.md").read_text().split())
    assert "1 of categories the model does not know (tv_monitor 1)" in tables


def test_the_datasets_categories_map_onto_the_models_classes() -> None:
    six = read_objectnav(SPLIT, classes=HM3D)
    assert six.categories == HM3D and six.skipped == {} and six.unknown == []
    assert [e.category for e in six.episodes] == [
        "chair", "sofa", "plant", "toilet", "bed", "tv_monitor",
    ]  # fmt: skip
    assert set(six.view_points) >= {(e.scene_id, e.category) for e in six.episodes}
    five = read_objectnav(SPLIT, classes=CATEGORIES)
    default = read_objectnav(SPLIT)
    assert [e.category for e in five.episodes] == [e.category for e in default.episodes]
    assert five.skipped == default.skipped == {"plant": 1, "tv_monitor": 1}
    # A model of its own mix: sofa finds its couch, plant its own head; the rest are unknown.
    mixed = read_objectnav(SPLIT, classes=("plant", "couch"))
    assert [e.category for e in mixed.episodes] == ["couch", "plant"]
    assert mixed.categories == ("plant", "couch")
    assert mixed.skipped == {"bed": 1, "chair": 1, "toilet": 1, "tv_monitor": 1}
    assert category_mapping(HM3D)["sofa"] == "sofa" and category_mapping(CATEGORIES)["sofa"] == (
        "couch"
    )


def test_a_run_that_fails_after_its_server_started_leaves_no_folder(
    habitat_sim, tmp_path: Path, capsys
) -> None:
    """The server starts (to say its classes) before the scenes are checked: a category table
    that matches nothing still ends the command in one line, and the folder it made is gone."""
    from sim_runner.commands import main

    table = tmp_path / "lamps.tsv"
    table.write_text("raw_category\tcategory\tmpcat40\nlamp\tlamp\tlighting\n")
    out = tmp_path / "run"
    argv = [
        "eval", "--sim", "habitat", "--episodes-file", str(SPLIT),
        "--scenes-dir", str(DATA / "objectnav/scenes"), "--scenes", "sceneB",
        "--category-table", str(table), "--resolution", "32",
        "--checkpoint", str(checkpoint(tmp_path, CATEGORIES)), "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith("error: ") and "matches none" in err
    assert "Traceback" not in err
    assert not out.exists()
