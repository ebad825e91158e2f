"""``videos ingest`` against hostile and oversized input: a bad detections file costs its own
video only, frames stream to shards under a memory budget, frames too large or too many are
skipped with the reason, and --out is replaced only by a run that ingested something.

The videos are made here, small and cheap (64x48, blocks of bright colour, H.264).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from sim_runner.commands import main
from sim_runner.learning.tours.data import load_tours
from sim_runner.learning.videos.export import VideoWriter
from sim_runner.learning.videos.ingest import DetectionSource, ingest_videos
from sim_runner.learning.videos.read import ReadConfig, _Segments
from tests.sim_runner.learning.videos.hostile_cases import HOSTILE

pytest.importorskip("av", reason="the video tests need PyAV: pip install -e '.[dev]'")
pytest.importorskip("pycocotools", reason="the video tests need pycocotools")

W, H, RATE = 64, 48, 8
CONFIG = ReadConfig(fps=RATE, size=32)
BED = CATEGORIES.index("bed")


def _video(path: Path, frames: int, shot: int = 12, seed: int = 0) -> Path:
    """A walkthrough of frames frames at RATE/s: 8-pixel blocks of one hue per shot, panned a
    pixel a frame, a cut every shot frames."""
    import cv2

    rng = np.random.default_rng(seed)
    writer = VideoWriter(path, RATE, W, H, crf=18, preset="ultrafast")
    for k in range(frames):
        if k % shot == 0:
            hsv = np.stack(
                [
                    np.full((H // 8, W // 8 + shot), (k // shot) * 67 % 180),
                    rng.integers(120, 256, (H // 8, W // 8 + shot)),
                    rng.integers(140, 256, (H // 8, W // 8 + shot)),
                ],
                axis=-1,
            ).astype(np.uint8)
            texture = np.repeat(np.repeat(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), 8, 0), 8, 1)
        x = k % shot
        writer.add(texture[:, x : x + W])
    writer.close()
    return path


def _beds(frames: int) -> list[dict[str, Any]]:
    """A bed over the left half of every other frame (a box), the rest of the frame empty."""
    return [
        {"image_id": k, "category_id": 65, "bbox": [0, 0, W / 2, H], "score": 0.9}
        for k in range(0, frames, 2)
    ]


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three videos (a, b, c: 36, 24 and 30 frames) and their good detections."""
    folder = tmp_path_factory.mktemp("batch")
    for seed, (name, frames) in enumerate((("a", 36), ("b", 24), ("c", 30))):
        _video(folder / f"{name}.mp4", frames, seed=seed)
        (folder / f"{name}.json").write_text(json.dumps(_beds(frames)))
    return folder


def _ingest(folder: Path, out: Path, *extra: str) -> int:
    argv = ["videos", "ingest", str(folder), "--detections", str(folder), "--out", str(out)]
    return main([*argv, "--fps", str(RATE), "--size", "32", *extra])


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_hostile_detections_file_skips_its_video_and_the_rest_are_ingested(
    batch: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    folder = tmp_path / "videos"
    folder.mkdir()
    for name in "abc":
        (folder / f"{name}.mp4").symlink_to(batch / f"{name}.mp4")
        (folder / f"{name}.json").write_bytes((batch / f"{name}.json").read_bytes())
    text, says = HOSTILE[case]
    (folder / "a.json").write_bytes(text.encode("utf-8", "surrogateescape"))
    out = tmp_path / "out"
    assert _ingest(folder, out) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert f"skipped {folder / 'a.mp4'}: {folder / 'a.json'}: " in err and says in err
    manifest = json.loads((out / "manifest.json").read_text())
    assert [Path(s).name for s in manifest["scenes"]] == ["b.mp4", "c.mp4"]
    assert [Path(s["file"]).name for s in manifest["skipped"]] == ["a.mp4"]
    assert len(load_tours(out)) == manifest["steps"] == 24 + 30


def test_a_polygon_far_outside_the_frame_is_clipped_and_its_video_ingested(
    batch: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "videos"
    folder.mkdir()
    (folder / "a.mp4").symlink_to(batch / "a.mp4")
    far = {**_beds(1)[0], "bbox": [0, 0, W, H], "segmentation": [[0, 0, 1e30, 0, 1e30, 1e30]]}
    (folder / "a.json").write_text(json.dumps([far]))
    out = tmp_path / "out"
    assert _ingest(folder, out) == 0
    videos = load_tours(out)
    # The triangle (0,0)-(1e30,0)-(1e30,1e30) inside the frame: the pixels with y <= x; of
    # the 48x48 centre square (x from 8 to 56) ((48**2 - 8**2) / 2 + 8 * 48) / 48**2 = 0.653.
    assert videos.det_area[0, 0, BED] == pytest.approx(0.653, abs=0.02)


def _arrays(root: Path) -> dict[str, np.ndarray]:
    tours = load_tours(root)
    fields = ("tour", "t", "action", "det_score", "det_area", "source_frame", "time_s")
    out = {k: getattr(tours, k) for k in fields}
    out["rgb"] = np.concatenate([rgb for _, rgb in tours.iter_rgb()])
    return out


def test_frames_stream_to_shards_under_the_memory_budget_and_give_the_same_dataset(
    batch: Path, tmp_path: Path
) -> None:
    """A budget of 7 frames of 32 px: a's 36 frames go to 6 shards; every array is what one
    shard of them holds, and so are the segments the manifest lists."""
    source = DetectionSource(path=batch)
    small = 7 * 3 * 32 * 32 / 0.75 / 1e6
    one, _ = ingest_videos(
        [batch / "a.mp4"], tmp_path / "one", CONFIG, None, source, progress=False
    )
    many, _ = ingest_videos(
        [batch / "a.mp4"], tmp_path / "many", CONFIG, None, source, progress=False, memory_mb=small
    )
    assert one is not None and many is not None
    assert len(one["shards"]) == 1 and [s["steps"] for s in many["shards"]] == [7] * 5 + [1]
    assert many["videos"][0]["shards"] == [s["file"] for s in many["shards"]]
    assert many["videos"][0]["segments"] == one["videos"][0]["segments"]
    assert len(one["videos"][0]["segments"]) == 3  # cuts every 12 frames
    a, b = _arrays(tmp_path / "one"), _arrays(tmp_path / "many")
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert a["det_area"][::2, 0, BED].min() > 0.4 and not a["det_area"][1::2].any()


def test_out_is_replaced_only_by_a_run_that_ingests_something(
    batch: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert _ingest(batch, out) == 0
    before = (out / "manifest.json").read_text()
    (out / "notes.txt").write_text("mine\n")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.mp4").write_text("not a video\n")
    (bad / "x.json").write_text("[]\n")
    assert _ingest(bad, out) == 1
    assert "none of the 1 videos" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == before and len(load_tours(out)) == 90
    single = tmp_path / "single"
    single.mkdir()
    (single / "b.mp4").symlink_to(batch / "b.mp4")
    (single / "b.json").write_bytes((batch / "b.json").read_bytes())
    assert _ingest(single, out) == 0
    assert len(load_tours(out)) == 24 and sorted(p.name for p in out.iterdir()) == [
        "manifest.json",
        "notes.txt",
        "shard-00000.npz",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "out", "single"]  # no leftovers


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--max-frame-pixels", "3000"], "64x48 frames, over the limit of 3000 pixels a frame"),
        (["--max-frames", "30"], "36 frames, more than the 30 a video may have"),
    ],
)
def test_frames_too_large_or_too_many_skip_their_video_with_the_reason(
    batch: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list, says: str
) -> None:
    out = tmp_path / "out"
    status = _ingest(batch, out, *extra)
    err = capsys.readouterr().err
    assert f"skipped {batch / 'a.mp4'}: {batch / 'a.mp4'}: {says}" in err and "Traceback" not in err
    if "--max-frames" in extra:
        assert status == 1 and len(load_tours(out)) == 24 + 30
    else:
        assert status == 1 and not out.exists()


def test_an_in_process_detector_gets_batches_the_budget_allows(
    batch: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two full-size 64x48 frames a batch (a quarter of the budget holds two)."""
    (tmp_path / "sizes_detector.py").write_text(
        "CALLS = []\n"
        "def run(frames):\n"
        "    CALLS.append(len(frames))\n"
        "    return [[{'category': 'bed', 'score': 0.9, 'bbox': [0, 0, 32, 48]}] for _ in frames]\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    budget = 2 * 3 * W * H / 0.25 / 1e6
    source = DetectionSource(detector="sizes_detector:run")
    manifest, _ = ingest_videos(
        [batch / "b.mp4"], tmp_path / "out", CONFIG, None, source, progress=False, memory_mb=budget
    )
    import sizes_detector

    assert manifest is not None and max(sizes_detector.CALLS) == 2
    assert sum(sizes_detector.CALLS) == 24
    assert load_tours(tmp_path / "out").det_area[:, 0, BED].min() > 0.4


def test_a_segment_is_split_at_its_longest_and_a_short_one_dropped() -> None:
    got: list[tuple[int, int]] = []
    segments = _Segments(2, lambda j, t, seg, rgb: got.append((j, seg)), longest=3)
    for j, new in enumerate([True, False, False, False, False, False, False, True, True, False]):
        segments.add(j, j / 8, new, np.zeros((1, 1, 3), np.uint8))
    segments.end()
    # 0-2 and 3-5 (split at 3 frames), 6 alone (short), 7 alone (short), 8-9.
    assert got == [(0, 0), (1, 0), (2, 0), (3, 1), (4, 1), (5, 1), (8, 2), (9, 2)]
    assert (segments.confirmed, segments.kept, segments.dropped) == (3, 8, 2)


def test_a_y4m_claiming_huge_frames_is_skipped_naming_its_claim(tmp_path: Path) -> None:
    """FFmpeg refuses a Y4M header of 100000x100000 with EBUSY ('Device or resource busy');
    the skip names what the header claims instead."""
    from sim_runner.learning.videos.read import VideoError, probe

    path = tmp_path / "huge.y4m"
    path.write_bytes(b"YUV4MPEG2 W100000 H100000 F25:1 Ip A1:1 C420jpeg\nFRAME\n" + bytes(64))
    with pytest.raises(VideoError, match="its Y4M header claims 100000x100000 frames") as err:
        probe(path)
    assert "busy" not in str(err.value)
    other = tmp_path / "noise.mp4"
    other.write_bytes(bytes(64))
    with pytest.raises(VideoError, match="not a readable video") as err:
        probe(other)
    assert "Y4M" not in str(err.value)
