"""COCO detections as the pseudo-rewards read them: which frame, which class, how much view."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from sim_runner.learning.labels.rewards import DEFAULT_MIN_AREA, RewardRule, area_rewards
from sim_runner.learning.videos.detections import (
    COCO_CATEGORIES,
    DetectionsError,
    encode_mask,
    frame_arrays,
    load_coco,
    parse_per_class,
)
from sim_runner.learning.videos.read import Crop

pytest.importorskip("pycocotools", reason="COCO masks need pycocotools: pip install -e '.[dev]'")

BED, CHAIR = CATEGORIES.index("bed"), CATEGORIES.index("chair")


def _write(path: Path, value: object) -> Path:
    path.write_text(json.dumps(value))
    return path


def test_coco_label_set_is_coco_2017s_80_classes() -> None:
    assert len(COCO_CATEGORIES) == 80 and max(COCO_CATEGORIES) == 90
    assert [COCO_CATEGORIES[i] for i in (62, 63, 65, 67, 70)] == [
        "chair",
        "couch",
        "bed",
        "dining table",
        "toilet",
    ]


def test_results_by_frame_index_keep_the_target_classes_only(tmp_path: Path) -> None:
    dets = [
        {"image_id": 3, "category_id": 65, "bbox": [0, 0, 10, 10], "score": 0.9},
        {"image_id": 3, "category_id": 1, "bbox": [0, 0, 99, 99], "score": 0.99},  # a person
        {"image_id": 7, "category_id": 62, "bbox": [1, 2, 3, 4], "score": 0.4},
    ]
    found = load_coco(_write(tmp_path / "d.json", dets))
    assert sorted(found) == [3, 7]
    assert [d.category for d in found[3]] == ["bed"] and found[7][0].bbox == (1, 2, 3, 4)


def test_frames_by_file_name_count_from_ffmpegs_first_number(tmp_path: Path) -> None:
    coco = {
        "images": [
            {"id": 11, "file_name": "frames/000001.png"},
            {"id": 12, "file_name": "x_42.jpg"},
        ],
        "categories": [{"id": 5, "name": "sofa"}],
        "annotations": [
            {"image_id": 11, "category_id": 5, "bbox": [0, 0, 1, 1], "score": 1.0},
            {"image_id": 12, "category_id": 5, "bbox": [0, 0, 1, 1], "score": 1.0},
        ],
    }
    found = load_coco(_write(tmp_path / "d.json", coco), class_map={"sofa": "couch"})
    assert sorted(found) == [0, 41] and found[0][0].category == "couch"
    # The bare list has no categories of its own: in COCO's label set 5 is an airplane, and
    # its image ids are then frame indices.
    assert load_coco(_write(tmp_path / "d.json", coco["annotations"])) == {}
    # The images from a file of their own, numbered from 0.
    images = _write(tmp_path / "images.json", {"images": coco["images"]})
    found = load_coco(tmp_path / "d.json", {5: "couch"}, images=images, first_frame_number=0)
    assert sorted(found) == [1, 42]


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        ({"category_id": 999}, "category_id 999"),
        ({"image_id": -1}, "image_id -1"),
        ({"image_id": "frame-3"}, "image_id 'frame-3'"),
        ({"bbox": [0, 0, -1, 4]}, "bbox"),
        ({"bbox": "box"}, "bbox"),
        ({"score": 7}, "score 7"),
    ],
)
def test_malformed_detections_name_the_file_and_the_detection(
    tmp_path: Path, bad: dict, says: str
) -> None:
    good = {"image_id": 0, "category_id": 65, "bbox": [0, 0, 1, 1], "score": 0.9}
    path = _write(tmp_path / "tour.json", [good, {**good, **bad}])
    with pytest.raises(DetectionsError, match=rf"tour\.json: detection 1 has {re.escape(says)}"):
        load_coco(path)


def test_not_detections_at_all(tmp_path: Path) -> None:
    (tmp_path / "a.json").write_text("{not json")
    with pytest.raises(DetectionsError, match=r"a\.json: not valid JSON"):
        load_coco(tmp_path / "a.json")
    with pytest.raises(DetectionsError, match="not COCO detections"):
        load_coco(_write(tmp_path / "b.json", {"results": []}))


def test_area_is_the_union_within_the_centre_square_masks_over_boxes(tmp_path: Path) -> None:
    """A 160x100 frame: the model sees its centre 100x100 square (columns 30-129)."""
    crop = Crop.centre(160, 100)
    assert (crop.x0, crop.y0, crop.side) == (30, 0, 100)
    mask = np.zeros((100, 160), bool)
    mask[:, 0:80] = True  # half inside the crop: columns 30-79, 50 of 100
    dets = [
        # Two overlapping beds: the mask's 50 columns, and a box over columns 70-89 (+10 new).
        {"image_id": 0, "category_id": 65, "bbox": [0, 0, 80, 100], "score": 0.9,
         "segmentation": encode_mask(mask)},
        {"image_id": 0, "category_id": 65, "bbox": [70, 0, 20, 100], "score": 0.8},
        {"image_id": 0, "category_id": 62, "bbox": [0, 0, 30, 100], "score": 0.9},  # outside
        {"image_id": 1, "category_id": 62, "bbox": [30, 0, 100, 100], "score": 0.3},  # unsure
    ]  # fmt: skip
    found = load_coco(_write(tmp_path / "d.json", dets))
    score, area = frame_arrays(found, np.array([0, 1]), 2, 160, 100, crop, RewardRule(), "d")
    assert area[0, BED] == pytest.approx(0.6) and score[0, BED] == pytest.approx(0.9)
    assert area[0, CHAIR] == 0.0 and score[0, CHAIR] == pytest.approx(0.9)
    assert area[1, CHAIR] == 0.0 and score[1, CHAIR] == pytest.approx(0.3)
    lenient = RewardRule(min_score=parse_per_class("chair=0.2", RewardRule().min_score, "x"))
    _, area = frame_arrays(found, np.array([1]), 2, 160, 100, crop, lenient, "d")
    assert area[0, CHAIR] == 1.0
    with pytest.raises(DetectionsError, match="d: names frame 1, but the video has 1 frames"):
        frame_arrays(found, np.array([0]), 1, 160, 100, crop, RewardRule(), "d")


def test_polygons_decode_to_their_area(tmp_path: Path) -> None:
    square = [[10, 10, 30, 10, 30, 30, 10, 30]]  # 20 x 20 of a 40 x 40 frame
    dets = [{"image_id": 0, "category_id": 70, "bbox": [10, 10, 20, 20], "segmentation": square}]
    found = load_coco(_write(tmp_path / "d.json", dets))
    _, area = frame_arrays(found, np.array([0]), 1, 40, 40, Crop.centre(40, 40), RewardRule(), "d")
    assert area[0, CATEGORIES.index("toilet")] == pytest.approx(0.25, abs=0.03)


def test_the_reward_rule_is_the_tours_thresholds_as_areas() -> None:
    area = np.zeros((3, 5))
    area[0, BED] = DEFAULT_MIN_AREA["bed"] * 1.01
    area[1, BED] = DEFAULT_MIN_AREA["bed"] * 0.99
    rewards = area_rewards(area, DEFAULT_MIN_AREA)
    assert rewards[:, BED].tolist() == [1.0, 0.0, 0.0]
    # The tours' noise-free score 1 - exp(-f / 0.02) crosses bed's 0.95 where the area does.
    assert 1 - np.exp(-DEFAULT_MIN_AREA["bed"] / 0.02) == pytest.approx(0.95)


def test_per_class_values_parse_and_refuse_what_is_not_a_class() -> None:
    base = dict.fromkeys(CATEGORIES, 0.5)
    assert parse_per_class("0.3", base, "x") == dict.fromkeys(CATEGORIES, 0.3)
    assert parse_per_class("bed=0.6, toilet=0.2", base, "x")["bed"] == 0.6
    with pytest.raises(ValueError, match="--min-area: unknown class 'sofa'"):
        parse_per_class("sofa=0.1", base, "--min-area")
    with pytest.raises(ValueError, match="min_score must lie in"):
        RewardRule(min_score={**base, "bed": 1.5})
