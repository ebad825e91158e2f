"""A user's detections file, however wrong, is read or refused with DetectionsError naming it.

The cases a hostile tester tried (deep nesting, ids of the wrong type, numbers past Python's
digit limit, polygons far outside the frame), property tests over arbitrary JSON values and
over mutations of a valid file, and the C path (pycocotools) run in a child process under a
memory cap: it never crashes and never runs long.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from client.vocabulary import CATEGORIES
from sim_runner.learning.labels.rewards import RewardRule
from sim_runner.learning.videos.coco_check import clip_polygon, rle_counts
from sim_runner.learning.videos.detections import (
    DetectionsError,
    encode_mask,
    frame_arrays,
    load_coco,
)
from sim_runner.learning.videos.read import Crop
from tests.sim_runner.learning.videos.hostile_cases import GOOD, HOSTILE

pytest.importorskip("pycocotools", reason="COCO masks need pycocotools: pip install -e '.[dev]'")

ROOT = Path(__file__).resolve().parents[4]
BED = CATEGORIES.index("bed")
W = H = 40


def _use(found: Any) -> None:
    """What ingest does with detections: every frame's score and area on a W x H frame."""
    frames = np.array(sorted(f for f in found if f < 4) or [0])
    frame_arrays(found, frames, 2**31, W, H, Crop.centre(W, H), RewardRule(), "x")


def _write_text(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    return path


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_each_hostile_file_is_refused_naming_the_file_and_why(tmp_path: Path, case: str) -> None:
    text, says = HOSTILE[case]
    path = _write_text(tmp_path / "tour.json", text)
    with pytest.raises(DetectionsError) as refused:
        load_coco(path)
    message = str(refused.value)
    assert message.startswith(f"{path}: ") and says in message, message
    assert len(message) < 400  # a 5000-digit id is not echoed back


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    path.write_text(json.dumps([GOOD] * 20000))  # about 1.4 MB
    with pytest.raises(DetectionsError, match=r"big\.json: 1\.\d MB, over the 1 MB limit"):
        load_coco(path, max_mb=1.0)
    assert len(load_coco(path, max_mb=2.0)[0]) == 20000


def _frame_masks(tmp_path: Path, segmentation: Any) -> float:
    path = tmp_path / "d.json"
    path.write_text(json.dumps([{**GOOD, "segmentation": segmentation}]))
    found = load_coco(path)
    _, area = frame_arrays(found, np.array([0]), 1, W, H, Crop.centre(W, H), RewardRule(), "d")
    return float(area[0, BED])


@pytest.mark.parametrize("far", [1e30, 2e7, -1e30])
def test_polygons_far_outside_the_frame_are_clipped_to_it(tmp_path: Path, far: float) -> None:
    """[[0,0,far,far,5,5]] clipped to the 40x40 frame: the triangle's part inside it."""
    area = _frame_masks(tmp_path, [[0, 0, far, far, 5, 5]])
    inside = clip_polygon([0, 0, far, far, 5, 5], H, W)
    assert all(0 <= v <= W for v in inside)
    assert 0.0 <= area <= 1.0
    if far > 0:  # (0,0)-(40,40)-(5,5): a sliver along the diagonal; nothing when far < 0
        assert inside


def test_clipping_keeps_the_part_inside_exactly() -> None:
    assert clip_polygon([-10, -10, 20, -10, 20, 20, -10, 20], 40, 40) == [
        0.0,
        0.0,
        20.0,
        0.0,
        20.0,
        20.0,
        0.0,
        20.0,
    ]
    assert clip_polygon([50, 50, 60, 50, 60, 60], 40, 40) == []


def test_rle_masks_are_decoded_here_and_their_runs_checked(tmp_path: Path) -> None:
    mask = np.zeros((H, W), bool)
    mask[:, :20] = True  # the left half
    assert _frame_masks(tmp_path, encode_mask(mask)) == pytest.approx(0.5)
    assert rle_counts(encode_mask(mask)["counts"]) == [0, 800, 800]
    for bad, says in [
        ({"size": [H, W], "counts": [10, 10]}, "covering 20 pixels"),
        ({"size": [H, W], "counts": "\x7f\x7f"}, "outside COCO's alphabet"),
        ({"size": [H, W], "counts": "oo"}, "end inside a number"),
        ({"size": [H + 1, W], "counts": [0, (H + 1) * W]}, "mask on a 40x40 video frame"),
    ]:
        with pytest.raises(DetectionsError, match=says):
            _frame_masks(tmp_path, bad)


# ---- properties --------------------------------------------------------------------------------

JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)
KEYS = ["image_id", "category_id", "bbox", "score", "segmentation"]
VALID = {
    "images": [{"id": 7, "file_name": "f_000001.png"}, {"id": 8, "file_name": "f_000002.png"}],
    "categories": [{"id": 65, "name": "bed"}, {"id": 62, "name": "chair"}],
    "annotations": [
        {"image_id": 7, "category_id": 65, "bbox": [1, 2, 30, 30], "score": 0.8},
        {"image_id": 8, "category_id": 62, "bbox": [0, 0, 5, 5], "score": 0.7,
         "segmentation": [[0, 0, 30, 0, 30, 30]]},
        {"image_id": 8, "category_id": 65, "bbox": [0, 0, 5, 5],
         "segmentation": {"size": [H, W], "counts": [0, W * H]}},
    ],
}  # fmt: skip


def _outcome(path: Path, tally: dict[str, int]) -> None:
    """Read and use path's detections: accepted, or refused with DetectionsError only."""
    try:
        _use(load_coco(path))
    except DetectionsError as exc:
        assert str(exc).startswith(f"{path}: ") or str(exc).startswith("x: "), exc
        tally["refused"] += 1
        return
    tally["accepted"] += 1


#: Numbers as a file may hold them: small, huge, negative, fractional.
NUMBER = st.integers(-(2**40), 2**40) | st.floats(allow_nan=False, allow_infinity=False)
COORD = st.floats(0, 1e6) | st.integers(0, 10**9)


def _mutate(data: st.DataObject) -> Any:
    """VALID with one or two values replaced: by arbitrary JSON, or by numbers where numbers
    go (coordinates, scores, ids: these mostly stay readable and reach the masks)."""
    doc = json.loads(json.dumps(VALID))
    for _ in range(data.draw(st.integers(1, 2))):
        where = data.draw(st.sampled_from(["top", "image", "category", "det", *["numbers"] * 3]))
        value = data.draw(JSON)
        dets = doc.get("annotations")
        if where == "top":
            doc[data.draw(st.sampled_from(["images", "categories", "annotations"]))] = value
        elif where == "image" and isinstance(doc.get("images"), list) and doc["images"]:
            doc["images"][0] = {
                **VALID["images"][0],
                data.draw(st.sampled_from(["id", "file_name"])): value,
            }
        elif where == "category" and isinstance(doc.get("categories"), list):
            doc["categories"].append({"id": value, "name": "bed"})
        elif where == "det" and isinstance(dets, list) and dets and isinstance(dets[0], dict):
            dets[0][data.draw(st.sampled_from(KEYS))] = value
        elif isinstance(dets, list) and len(dets) == 3 and isinstance(dets[1], dict):
            xy = st.floats(-1e6, 1e6)
            dets[1]["bbox"] = [*data.draw(st.tuples(xy, xy)), *data.draw(st.tuples(COORD, COORD))]
            pairs = data.draw(st.lists(st.tuples(NUMBER, NUMBER), min_size=3, max_size=6))
            dets[1]["segmentation"] = [[v for pair in pairs for v in pair]]
            dets[1]["score"] = data.draw(st.floats(0, 1))
    return doc


def test_any_json_value_or_mutated_file_is_read_or_refused(tmp_path: Path) -> None:
    """Arbitrary JSON values, valid files with values swapped for arbitrary ones, and valid
    files with their text cut or a byte changed: DetectionsError or a result, nothing else;
    both branches reached (the counts are printed: pytest -s shows them)."""
    tally = {"accepted": 0, "refused": 0}
    path = tmp_path / "d.json"
    quick = settings(
        max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
    )

    @quick
    @given(JSON)
    def any_value(value: Any) -> None:
        path.write_text(json.dumps(value))
        _outcome(path, tally)

    @quick
    @given(st.data())
    def mutated(data: st.DataObject) -> None:
        path.write_text(json.dumps(_mutate(data)))
        _outcome(path, tally)

    @quick
    @given(st.integers(0, 10**6), st.integers(0, 255), st.booleans())
    def damaged_text(at: int, byte: int, cut: bool) -> None:
        blob = bytearray(json.dumps(VALID).encode())
        at %= len(blob)
        path.write_bytes(
            bytes(blob[:at]) if cut else bytes(blob[:at] + bytes([byte]) + blob[at + 1 :])
        )
        _outcome(path, tally)

    for prop in (any_value, mutated, damaged_text):
        before = dict(tally)
        prop()
        print(prop.__name__, {k: tally[k] - before[k] for k in tally})
    print("all", tally)
    assert tally["accepted"] > 50 and tally["refused"] > 50, tally


# ---- the C path, in a child process under a memory cap -----------------------------------------

CHILD = textwrap.dedent(
    """
    import json, resource, sys
    import numpy as np
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
    from sim_runner.learning.labels.rewards import RewardRule
    from sim_runner.learning.videos.detections import DetectionsError, frame_arrays, load_coco
    from sim_runner.learning.videos.read import Crop
    for path in sys.argv[1:]:
        try:
            found = load_coco(path)
            frame_arrays(found, np.array([0]), 1, 64, 48, Crop.centre(64, 48), RewardRule(), "x")
            print("read", path, flush=True)
        except DetectionsError as exc:
            print("refused", path, flush=True)
    """
)


def test_the_c_path_never_crashes_on_hostile_masks(tmp_path: Path) -> None:
    """Polygons far outside the frame (pycocotools died with SIGSEGV at 1e30 under a 3 GB cap
    and took 1.8 GB at 2e7), RLE whose runs overflow the frame, under a 2 GB cap, 120 s."""
    det = {"image_id": 0, "category_id": 65, "bbox": [0, 0, 5, 5], "score": 0.9}
    cases = {
        "poly-1e30": [[0, 0, 1e30, 1e30, 5, 5]],
        "poly-2e7": [[0, 0, 2e7, 2e7, 5, 5]],
        "poly-neg": [[-1e30, -1e30, 1e30, -1e30, 0, 1e30]],
        "poly-many": [[float(v % 64) for v in range(200000)]],
        "rle-overflow": {"size": [48, 64], "counts": [0, 2**31, 2**31]},
        "rle-string-overflow": {"size": [48, 64], "counts": "0" + "o" * 6 + "1"},
        "rle-other-size": {"size": [100000, 100000], "counts": [0, 10**10]},
    }
    paths = []
    for name, seg in cases.items():
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps([{**det, "segmentation": seg}]))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    said = dict(line.split(" ", 1)[::-1] for line in done.stdout.splitlines())
    assert set(said) == set(map(str, paths)), done.stdout
    assert said[str(tmp_path / "poly-1e30.json")] == "read"  # clipped, then rasterised
    assert said[str(tmp_path / "rle-overflow.json")] == "refused"
