"""Learning from videos: export rendered tours as MP4 + COCO JSON, ingest them back, train.

Real files throughout: H.264 written and read with PyAV, COCO masks with pycocotools.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from client.vocabulary import CATEGORIES
from service.model import load_checkpoint
from sim_runner.commands import build_parser, main
from sim_runner.commands.train import train_options
from sim_runner.embedded import EmbeddedEnv
from sim_runner.learning.labels.inverse_model import InverseConfig, predict_actions, train_inverse
from sim_runner.learning.labels.pseudo_labels import LabelConfig, build_transitions, frame_rewards
from sim_runner.learning.tours.data import UNKNOWN_ACTION, load_tours
from sim_runner.learning.tours.walker import generate_tours
from sim_runner.learning.training.features import TrunkSpec, extract_features, make_network
from sim_runner.learning.videos.export import VideoWriter, export_tours
from sim_runner.learning.videos.ingest import DetectionSource, ingest_videos
from sim_runner.learning.videos.read import ReadConfig, read_video
from sim_runner.nav_env import SimCamera

pytest.importorskip("av", reason="the video tests need PyAV: pip install -e '.[dev]'")
pytest.importorskip("pycocotools", reason="the video tests need pycocotools")


def train_args(argv: list[str]) -> Any:
    """The TrainOptions of a `python -m sim_runner train` command line."""
    return train_options(build_parser().parse_args(argv))


CAMERA = SimCamera(width=48, height=48)


@pytest.fixture(scope="module")
def tours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tours")
    generate_tours(
        out, houses=3, tours_per_house=2, max_steps=20, camera=CAMERA, seed=5, progress=False
    )
    return out


@pytest.fixture(scope="module")
def exported(tours: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mp4")
    export_tours(tours, out, progress=False)
    return out


@pytest.fixture(scope="module")
def ingested(exported: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("videos")
    source = DetectionSource(path=exported)
    manifest, skipped = ingest_videos(
        [exported], out, ReadConfig(size=48), None, source, progress=False
    )
    assert manifest is not None and skipped == []
    return out


@pytest.fixture(scope="module")
def active(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("active")
    generate_tours(
        out,
        split="train",
        houses=2,
        tours_per_house=3,
        max_steps=30,
        random_action_prob=0.5,
        camera=CAMERA,
        progress=False,
    )
    return out


def test_exported_step_frames_are_the_recorded_views(tours: Path, exported: Path) -> None:
    """The ideal detector's masks belong to the frames the tours recorded: the renderer is
    deterministic, and a step's video frame is rendered at the step's recorded pose."""
    data = load_tours(tours)
    listing = json.loads((exported / "export.json").read_text())
    assert len(listing["videos"]) == len(np.unique(data.tour))
    entry = listing["videos"][1]
    steps = np.flatnonzero(data.tour == entry["tour"])
    assert entry["frames"] == 6 * (len(steps) - 1) + 1 and entry["step_frames"][1] == 6
    env = EmbeddedEnv(camera=CAMERA, cache_houses=1)
    env.load(entry["scene"])
    for k in (0, len(steps) - 1):
        n = steps[k]
        view = env.view(tuple(data.xy[n].astype(float)), float(data.heading[n]))
        assert np.array_equal(view.rgb, data.rgb([n])[0, 0])
    coco = json.loads((exported / entry["detections"]).read_text())
    assert coco and {d["score"] for d in coco} == {1.0}
    assert {d["category_id"] for d in coco} <= {62, 63, 65, 67, 70}


def test_tours_in_noisy_looking_houses_export_in_the_same_houses(tmp_path: Path) -> None:
    """look_noise is recorded in the tours' manifest and the export renders those houses."""
    out = tmp_path / "tours"
    generate_tours(
        out, houses=1, tours_per_house=1, max_steps=6, camera=CAMERA, look_noise=1.0,
        progress=False,
    )  # fmt: skip
    data = load_tours(out)
    assert data.manifest["config"]["look_noise"] == 1.0
    manifest = export_tours(out, tmp_path / "mp4", substeps=1, progress=False)
    assert manifest["look_noise"] == 1.0
    import av

    with av.open(str(tmp_path / "mp4" / manifest["videos"][0]["video"])) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    recorded = data.rgb(np.arange(len(data)))[:, 0]
    assert len(frames) == len(recorded)
    assert max(np.abs(a.astype(int) - b).max() for a, b in zip(frames, recorded, strict=True)) <= 2


def test_round_trip_gives_the_steps_the_rewards_and_the_pseudo_actions(
    tours: Path, ingested: Path, active: Path, tmp_path: Path
) -> None:
    data, videos = load_tours(tours), load_tours(ingested)
    assert videos.is_video and videos.manifest["views"] == 1
    # One segment per tour, one frame per step, in order.
    assert len(videos) == len(data) and videos.manifest["tours"] == len(np.unique(data.tour))
    assert np.array_equal(videos.t, data.t)
    assert np.array_equal(videos.action == -1, data.action == -1)
    assert set(np.unique(videos.action)) == {-1, UNKNOWN_ACTION}
    # The frames survive the codec (lossless H.264 but for the RGB to YUV rounding).
    error = np.abs(videos.rgb(range(len(videos))).astype(int) - data.rgb(range(len(data)))[:, :1])
    assert error.max() <= 2 and error.mean() < 0.5
    # Identical rewards: the ideal detector's masks against the tours' noise-free rewards.
    direct = frame_rewards(data, LabelConfig(true_detections=True))[:, 0]
    assert direct.sum() > 0
    assert np.array_equal(frame_rewards(videos, LabelConfig(views=(0,))), direct[:, None])
    # Pseudo-actions from one inverse model, on the tours' frames and on the decoded ones.
    active_data = load_tours(active)
    net = make_network(
        TrunkSpec(input_size=(48, 48), bn_images=64), active_data.rgb(range(64))[:, 0]
    )
    feats = extract_features(net, data, tmp_path / "t.npy", views=(0,), progress=False)
    vfeats = extract_features(net, videos, tmp_path / "v.npy", progress=False)
    afeats = extract_features(net, active_data, tmp_path / "a.npy", views=(0,), progress=False)
    inverse, _ = train_inverse(afeats, active_data, InverseConfig(epochs=3, lr=1e-3), False)
    a = predict_actions(inverse, feats, data, views=(0,))[:, 0]
    b = predict_actions(inverse, vfeats, videos, views=(0,))[:, 0]
    moved = data.action >= 0
    assert (a[moved] == b[moved]).mean() >= 0.95
    transitions = build_transitions(videos, b[:, None], LabelConfig(views=(0,)))
    assert len(transitions) == int(moved.sum())


@pytest.mark.parametrize("chroma", ["yuv444p", "yuv420p"])  # 4:2:0: the cut copy from planes
def test_three_tours_joined_give_three_segments_and_no_transition_spans_two(
    tours: Path, tmp_path: Path, chroma: str
) -> None:
    data = load_tours(tours)
    firsts = [int(data.tour[data.scene == s][0]) for s in range(3)]  # one tour per house
    listing = export_tours(
        tours, tmp_path / "joined", tours=firsts, one_file=True, chroma=chroma, progress=False
    )
    read = read_video(tmp_path / "joined" / "tours.mp4", progress=False)
    assert read.segments == 3 and read.counts["cuts"] == 2
    starts = [v["first_frame"] for v in listing["videos"]]
    for s in range(3):
        frames = read.source_index[read.segment == s]
        assert frames[0] == starts[s]
        assert s == 2 or frames[-1] < starts[s + 1]
        assert len(frames) == listing["videos"][s]["steps"]


@pytest.mark.parametrize("size", [(1280, 720), (640, 480), (129, 97), (128, 72)])
def test_the_cut_copy_read_from_4_2_0_planes_is_ffmpegs_nearest_pixels(
    tours: Path, size: tuple[int, int]
) -> None:
    import av
    import cv2

    from sim_runner.learning.videos.read import Crop, _Sampler

    width, height = size
    sampler = _Sampler(ReadConfig(), Crop.centre(width, height), width, height, 30.0, None)
    for rgb in load_tours(tours).rgb(range(0, 40, 8))[:, 0]:
        big = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
        frame = av.VideoFrame.from_ndarray(big, format="rgb24").reformat(format="yuv420p")
        ours = sampler._cut_sample(frame)
        w, h = sampler.cut_sample
        ffmpeg = frame.to_ndarray(width=w, height=h, format="rgb24", interpolation="POINT")
        assert ours.shape == ffmpeg.shape == (h, w, 3)
        # The same colours up to the choice of pixel centres and rounding (OpenCV's BT.601 comes
        # out up to 2 levels brighter than FFmpeg's); U and V swapped, or rows read at the wrong
        # stride, are tens of levels off.
        assert np.abs(ours.astype(int) - ffmpeg).mean() < 4.0
        assert np.abs(ours.mean(axis=(0, 1)) - ffmpeg.mean(axis=(0, 1))).max() < 3.0


def _frames_video(path: Path, frames: np.ndarray, rate: int = 4) -> None:
    writer = VideoWriter(path, rate, frames.shape[2], frames.shape[1])
    for rgb in frames:
        writer.add(rgb)
    writer.close()


def test_dark_and_blurred_frames_are_dropped_and_split_the_segment(
    tours: Path, tmp_path: Path
) -> None:
    import cv2

    data = load_tours(tours)
    frames = data.rgb(range(12))[:, 0].copy()
    frames[4] = (frames[4] * 0.05).astype(np.uint8)  # a light switched off
    frames[8] = cv2.GaussianBlur(frames[8], (0, 0), 2.5)  # a shaken camera
    _frames_video(tmp_path / "v.mp4", frames)
    read = read_video(tmp_path / "v.mp4", ReadConfig(cut_threshold=1.0), progress=False)
    assert read.counts["dark"] == 1 and read.counts["blurred"] == 1
    assert read.source_index.tolist() == [0, 1, 2, 3, 5, 6, 7, 9, 10, 11]
    assert read.segment.tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]


def test_resampling_keeps_one_frame_per_tick_of_the_chosen_rate(
    tours: Path, tmp_path: Path
) -> None:
    frames = load_tours(tours).rgb(range(24))[:, 0]
    _frames_video(tmp_path / "v.mp4", frames, rate=12)  # 2 s at 12 frames/s
    read = read_video(tmp_path / "v.mp4", ReadConfig(fps=4, cut_threshold=1.0), progress=False)
    assert read.source_index.tolist() == list(range(0, 24, 3))
    assert np.allclose(read.time_s, np.arange(8) * 0.25)


def test_a_bad_batch_reports_each_bad_file_and_ingests_the_rest(
    exported: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "batch"
    folder.mkdir()
    for name in ("tour-00000", "tour-00001", "tour-00002", "tour-00003"):
        shutil.copy(exported / f"{name}.mp4", folder / f"{name}.mp4")
        shutil.copy(exported / f"{name}.json", folder / f"{name}.json")
    # A truncated download, a file that is not a video, and two bad detection files.
    blob = (folder / "tour-00000.mp4").read_bytes()
    (folder / "tour-00000.mp4").write_bytes(blob[: len(blob) // 2])
    (folder / "notes.mp4").write_text("not a video\n")
    (folder / "notes.json").write_text("[]\n")
    unknown_frame = json.loads((folder / "tour-00002.json").read_text())
    unknown_frame.append({**unknown_frame[0], "image_id": 100000})
    (folder / "tour-00002.json").write_text(json.dumps(unknown_frame))
    unknown_category = json.loads((folder / "tour-00003.json").read_text())
    unknown_category[0]["category_id"] = 999
    (folder / "tour-00003.json").write_text(json.dumps(unknown_category))
    out = tmp_path / "out"
    argv = ["videos", "ingest", str(folder), "--detections", str(folder), "--out", str(out)]
    argv += ["--size", "48"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    assert [Path(s).name for s in manifest["scenes"]] == ["tour-00001.mp4"]
    assert len(list(out.glob("shard-*.npz"))) == 1
    skipped = {Path(s["file"]).name: s["error"] for s in manifest["skipped"]}
    assert set(skipped) == {"tour-00000.mp4", "notes.mp4", "tour-00002.mp4", "tour-00003.mp4"}
    assert "truncated" in skipped["tour-00000.mp4"] or "not a readable" in skipped["tour-00000.mp4"]
    assert "not a readable video" in skipped["notes.mp4"]
    assert (
        "tour-00002.json" in skipped["tour-00002.mp4"]
        and "frame 100000" in skipped["tour-00002.mp4"]
    )
    assert "tour-00003.json" in skipped["tour-00003.mp4"] and "999" in skipped["tour-00003.mp4"]
    for name in skipped:
        assert name in err
    assert len(load_tours(out)) == manifest["steps"] > 0


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--fps", "0"], "frame rate"),
        (["--fps", "nan"], "frame rate"),
        (["--min-score", "bed=2"], "min_score"),
        (["--min-area", "sofa=0.1"], "unknown class"),
        (["--detector", "no_such_module:run"], "cannot be imported"),
    ],
)
def test_bad_options_are_refused_before_anything_is_written(
    exported: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list, says: str
) -> None:
    out = tmp_path / "out"
    argv = ["videos", "ingest", str(exported / "tour-00001.mp4"), "--out", str(out), *extra]
    assert main(argv) == 2
    assert says in capsys.readouterr().err
    assert not (out / "manifest.json").exists()


def test_a_detector_function_runs_on_the_full_frames(
    exported: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--detector module:function: a user's detector, in-process (here one that sees a chair
    filling the left half of every frame, and a person it must ignore)."""
    (tmp_path / "my_detector.py").write_text(
        "def run(frames):\n"
        "    out = []\n"
        "    for f in frames:\n"
        "        h, w = f.shape[:2]\n"
        "        out.append([{'category': 'chair', 'score': 0.9, 'bbox': [0, 0, w / 2, h]},\n"
        "                    {'category': 1, 'score': 0.99, 'bbox': [0, 0, w, h]}])\n"
        "    return out\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    video = exported / "tour-00001.mp4"
    assert (
        main(["videos", "ingest", str(video), "--detector", "my_detector:run", "--out", str(out)])
        == 0
    )
    videos = load_tours(out)
    chair = CATEGORIES.index("chair")
    assert np.allclose(videos.det_area[:, 0, chair], 0.5)
    assert np.allclose(videos.det_score[:, 0, chair], 0.9)
    others = np.delete(videos.det_area[:, 0], chair, axis=1)
    assert not others.any()
    assert frame_rewards(videos, LabelConfig(views=(0,)))[:, 0, chair].all()


def test_train_from_videos_alone_and_mixed_records_the_sources(
    tours: Path, ingested: Path, active: Path, tmp_path: Path
) -> None:
    from sim_runner.learning.training.pipeline import train

    common = ["--active", str(active), "--work", str(tmp_path / "work"), "--input-size", "48"]
    # BatchNorm statistics kept as initialised: one trunk, so the second run reuses the cache.
    common += ["--bn-images", "0", "--inverse-epochs", "1", "--steps", "60", "--log-every", "20"]
    common += ["--target-sync", "20", "--threads", "1", "--semantic-checks", "0"]
    out = tmp_path / "videos"
    train(train_args(["train", "--videos", str(ingested), "--out", str(out), *common]))
    _, meta = load_checkpoint(out / "vlv-qnet.pt")
    sources = meta.training["videos"]
    assert [Path(f["file"]).name for f in sources["files"]][:2] == [
        "tour-00000.mp4",
        "tour-00001.mp4",
    ]
    assert sources["reward_rule"]["source"] == "coco" and meta.training["tours"] is None
    mixed = tmp_path / "mixed"
    argv = ["train", "--tours", str(tours), "--videos", str(ingested), "--video-share", "0.5"]
    report = train(train_args([*argv, "--out", str(mixed), *common]))
    assert report["labels"]["video_share"] == 0.5
    n_tours = report["labels"]["report"]["transitions"]
    assert (
        report["training"]["transitions"] == 2 * n_tours
    )  # tours 4 views > videos 1: videos cycled
    assert torch.load(mixed / "vlv-qnet.pt", weights_only=True)["state_dict"]


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--videos", "V", "--true-actions"], "videos carry no ground truth"),
        (["--videos", "V", "--supervision", "strong"], "videos have none"),
        (["--tours", "V"], "pass it as --videos"),
        (["--videos", "T"], "pass it as --tours"),
        (["--videos", "V", "--video-share", "0.5"], "give both"),
        ([], "give --tours, --videos or both"),
    ],
)
def test_train_refuses_sources_it_cannot_learn_from(
    tours: Path, ingested: Path, tmp_path: Path, extra: list, says: str
) -> None:
    from sim_runner.learning.training.pipeline import train

    extra = [{"V": str(ingested), "T": str(tours)}.get(a, a) for a in extra]
    args = train_args(["train", "--out", str(tmp_path / "o"), *extra])
    with pytest.raises(SystemExit, match=says):
        train(args)


def test_frames_through_a_codec_come_back_whole_tours_at_a_time(active: Path) -> None:
    from sim_runner.learning.videos.codec import CodecSetting, CodedTours, code_frames, parse_codec

    data = load_tours(active)
    clean = data.rgb(np.flatnonzero(data.tour == data.tour[0]))[:, 0]
    lossless = code_frames(clean, CodecSetting(0, "yuv444p"))
    assert np.abs(lossless.astype(int) - clean).max() <= 2
    lossy = code_frames(clean, CodecSetting(40, "yuv420p"))
    assert np.abs(lossy.astype(int) - clean).mean() > 1.0
    assert parse_codec("18,yuv420p") == CodecSetting(18, "yuv420p")
    for bad in ("18", "x,yuv420p", "60,yuv420p", "18,rgb24"):
        with pytest.raises(ValueError):
            parse_codec(bad)

    coded = CodedTours(data, CodecSetting(40, "yuv420p"))
    assert coded.manifest["codec"] == "crf40-yuv420p" and len(coded) == len(data)
    assert coded.action is data.action  # everything but the frames is the dataset's own
    seen = 0
    for (start, rgb), (start_clean, rgb_clean) in zip(
        coded.iter_rgb(7), _regroup(data, coded.iter_rgb(7)), strict=True
    ):
        assert start == start_clean == seen
        seen += len(rgb)
        # Whole tours per chunk: the next step (if any) starts another tour.
        if seen < len(data):
            assert data.tour[seen] != data.tour[seen - 1]
        assert np.array_equal(rgb[:, 1:], rgb_clean[:, 1:])  # side views untouched
        assert np.abs(rgb[:, 0].astype(int) - rgb_clean[:, 0]).mean() > 1.0
    assert seen == len(data)


def _regroup(data: Any, chunks: Any) -> Any:
    """The clean frames in the same chunks as another iterator's."""
    for start, rgb in chunks:
        yield start, data.rgb(np.arange(start, start + len(rgb)))


def test_train_learns_the_inverse_model_from_coded_active_frames(
    ingested: Path, active: Path, tmp_path: Path
) -> None:
    from sim_runner.learning.training.pipeline import train

    work = tmp_path / "work"
    common = ["--videos", str(ingested), "--active", str(active), "--work", str(work)]
    common += ["--input-size", "48", "--bn-images", "0", "--inverse-epochs", "1"]
    common += ["--steps", "20", "--log-every", "10", "--target-sync", "10", "--threads", "1"]
    common += ["--semantic-checks", "0"]
    coded = train(
        train_args(["train", *common, "--active-codec", "30,yuv420p", "--out", str(tmp_path / "a")])
    )
    assert coded["inverse"]["active_codec"] == {"crf": 30, "chroma": "yuv420p"}
    clean = train(train_args(["train", *common, "--out", str(tmp_path / "b")]))
    assert clean["inverse"]["active_codec"] is None
    # Two feature caches and two inverse models, never mixed.
    assert len(list(work.glob("features-active-*-crf30-yuv420p.npy"))) == 1
    assert len(list(work.glob("features-active-*.npy"))) == 2
    assert len(list(work.glob("inverse-*.pt"))) == 2
    refused = ["train", "--tours", str(active), "--true-actions", "--out", str(tmp_path / "c")]
    with pytest.raises(SystemExit, match="active-codec"):
        train(train_args([*refused, "--active-codec", "18,yuv420p"]))
