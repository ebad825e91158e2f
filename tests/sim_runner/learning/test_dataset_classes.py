"""A six-class HM3D model from end to end: tours in Habitat scenes with the dataset's own classes
(the test double of habitat_sim, tests/fakes), a few training steps, then the checkpoint served
in-process and searched with.

The commands run as a user runs them (``python -m sim_runner tours`` / ``train``, each in a
process of its own); the server is the real app on the real checkpoint.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from client.vocabulary import CATEGORIES, DIRECTIONS
from client.wire import encode_image
from service.config import Settings
from service.model import load_checkpoint
from sim_runner.habitat_categories import (
    DEFAULT_CATEGORY_MAP,
    default_category_map,
    read_category_table,
)
from sim_runner.learning.tours.data import load_tours
from sim_runner.objectnav import read_objectnav
from tests.service.inprocess import ready_app as ready

TESTS = Path(__file__).resolve().parents[2]
ROOT = TESTS.parent
DATA = TESTS / "data"
SPLIT = DATA / "objectnav/val/val.json.gz"
TABLE = DATA / "category_tables/hm3dsem_category_mappings.tsv"
HM3D = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
POSE = {"x": 0.0, "y": 0.0, "heading_rad": 0.0}


def sim_runner(*args: str, fakes: bool = False) -> subprocess.CompletedProcess:
    paths = [str(TESTS / "fakes"), str(ROOT)] if fakes else [str(ROOT)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    return subprocess.run(
        [sys.executable, "-m", "sim_runner", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(tours folder, trained checkpoint) of a handful of tours and a few training steps."""
    work = tmp_path_factory.mktemp("hm3d-six")
    tours, out = work / "tours", work / "train"
    done = sim_runner(
        "tours", "--sim", "habitat", "--classes", "dataset", "--split", "train",
        "--episodes-file", str(SPLIT), "--scenes-dir", str(DATA / "objectnav/scenes"),
        "--category-table", str(TABLE), "--tours-per-house", "2", "--min-dist", "1",
        "--max-dist", "8", "--max-steps", "20", "--resolution", "32", "--out", str(tours),
        fakes=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    done = sim_runner(
        "train", "--tours", str(tours), "--true-actions", "--out", str(out),
        "--input-size", "32", "--bn-images", "32", "--steps", "20", "--batch-size", "8",
        "--target-sync", "10", "--log-every", "10", "--semantic-checks", "1",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "semantic checks skipped" in done.stdout  # the embedded houses hold the five
    return tours, out / "vlv-qnet.pt"


def test_the_dataset_names_its_classes_and_the_tables_map_to_them() -> None:
    split = read_objectnav(SPLIT, own_categories=True)
    assert split.categories == HM3D  # category_to_task_category_id, in id order
    assert {e.category for e in split.episodes} == {
        "chair",
        "sofa",
        "plant",
        "toilet",
        "bed",
        "tv_monitor",
    }
    assert read_objectnav(SPLIT).categories == CATEGORIES  # the default: mapped to the five
    assert "plant" in read_objectnav(SPLIT).skipped
    table = read_category_table(TABLE, HM3D)
    assert table["flowers"] == "plant" and table["tv"] == "tv_monitor"
    assert table["couch"] == "sofa" and table["armchair"] == "chair"
    assert read_category_table(TABLE)["couch"] == "couch"  # the five's table as it was
    assert "flowers" not in read_category_table(TABLE)
    assert default_category_map(CATEGORIES) == DEFAULT_CATEGORY_MAP
    assert default_category_map(HM3D)["tv monitor"] == "tv_monitor"


def test_tours_record_the_datasets_six_classes(chain: tuple[Path, Path]) -> None:
    tours = load_tours(chain[0])
    assert tours.classes == HM3D
    assert json.loads((chain[0] / "manifest.json").read_text())["classes"] == list(HM3D)
    assert tours.det_score.shape[1:] == (4, 6) and tours.geodesic.shape[1:] == (6,)
    # sceneB's tv and sceneA's flowers are seen, in their own columns.
    seen = tours.visible.max(axis=(0, 1))
    assert seen[HM3D.index("tv_monitor")] > 0 and seen[HM3D.index("plant")] > 0
    assert seen[HM3D.index("bed")] == 0  # sceneB's bed is upstairs: not on the walked floor


def test_training_makes_a_six_class_checkpoint(chain: tuple[Path, Path]) -> None:
    model, metadata = load_checkpoint(chain[1])
    assert metadata.classes == model.classes == HM3D
    assert model.fc3.out_features == 6 * 3
    thresholds = metadata.training["labels"]["thresholds"]
    assert set(thresholds) == set(HM3D)
    report = json.loads((chain[1].parent / "report.json").read_text())
    assert set(report["labels"]["report"]["reward_rate"]) == set(HM3D)
    assert report["labels"]["report"]["reward_rate"]["tv_monitor"] > 0


def images() -> dict:
    rng = np.random.default_rng(1)
    pano = [encode_image(rng.integers(0, 256, (32, 32, 3), np.uint8)) for _ in range(DIRECTIONS)]
    return {"pose": POSE, "panorama": {"images": pano}}


def search(c: TestClient, category: str) -> tuple[int, dict]:
    r = c.post("/v1/sessions", json={"category": category})
    if r.status_code != 201:
        return r.status_code, r.json()
    r = c.post(f"/v1/sessions/{r.json()['session_id']}/next_goal", json=images())
    return r.status_code, r.json()


def test_the_six_class_checkpoint_serves_and_searches(chain: tuple[Path, Path]) -> None:
    six = ready(Settings(checkpoint=chain[1], torch_threads=1, runtime="torch"))
    try:
        assert six.get("/v1/model").json()["classes"] == list(HM3D)
        for category in ("plant", "tv_monitor"):
            status, body = search(six, category)
            assert status == 200 and body["action"] == "goal" and body["nodes"] == 1, body
        status, body = search(six, "dining_table")
        assert status == 422 and body["error"]["code"] == "UNKNOWN_CATEGORY"
        assert "one of chair, bed, plant, toilet, tv_monitor, sofa" in body["error"]["message"]
    finally:
        six.__exit__(None, None, None)
    five = ready(Settings(untrained=True, untrained_input_size=32, torch_threads=1))
    try:
        status, body = search(five, "bed")
        assert status == 200 and body["action"] == "goal", body
        status, body = search(five, "plant")
        assert status == 422 and body["error"]["code"] == "UNKNOWN_CATEGORY"
    finally:
        five.__exit__(None, None, None)


def test_the_embedded_houses_have_no_dataset_classes(tmp_path: Path) -> None:
    done = sim_runner("tours", "--classes", "dataset", "--out", str(tmp_path / "t"))
    assert done.returncode != 0 and "--classes dataset" in done.stderr


def test_a_value_map_of_a_dataset_class(chain: tuple[Path, Path], tmp_path: Path) -> None:
    """`value-map --classes dataset` draws the six-class model's sofa (HM3D's, not the five's
    couch) in a Habitat scene; a class the model lacks is refused."""
    common = [
        "value-map", "--sim", "habitat", "--classes", "dataset",
        "--episodes-file", str(SPLIT), "--scenes-dir", str(DATA / "objectnav/scenes"),
        "--category-table", str(TABLE), "--checkpoint", str(chain[1]), "--resolution", "32",
        "--spacing", "1.0", "--directions", "4",
    ]  # fmt: skip
    done = sim_runner(*common, "--category", "sofa", "--out", str(tmp_path / "vm"), fakes=True)
    assert done.returncode == 0, done.stderr[-3000:]
    vm = json.loads((tmp_path / "vm" / "sofa.json").read_text())
    assert vm["category"] == "sofa" and len(vm["values"]) > 20
    done = sim_runner(*common, "--category", "couch", "--out", str(tmp_path / "no"), fakes=True)
    assert done.returncode == 2 and "unknown category 'couch'" in done.stderr
