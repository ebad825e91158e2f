"""Perception pretraining: the simulator's labels, the augmentations, the loop, the probe."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from client.vocabulary import CATEGORIES
from service.model.resnet import ResNet18Trunk
from sim_runner.embedded import EmbeddedEnv
from sim_runner.embedded.house import House
from sim_runner.embedded.looks import KINDS
from sim_runner.embedded.render import render
from sim_runner.learning.perception.frames import (
    FrameSpec,
    cached_frames,
    frames_path,
    load_frames,
    render_frames,
)
from sim_runner.learning.perception.labels import kind_house, kind_shares, trunk_grid
from sim_runner.learning.perception.linear_probe import (
    average_precision,
    colour_features,
    colour_probe,
    fit_probe,
    hue_shifted,
    probe_trunk,
    roc_auc,
)
from sim_runner.learning.perception.model import Jitter, augment, seeded_net, to_input
from sim_runner.learning.perception.training import (
    MAX_KIND_WEIGHT,
    PerceptionTrainer,
    TrainConfig,
    kind_weights,
)
from sim_runner.nav_env import SimCamera

CAM = SimCamera(width=96, height=96, hfov_deg=90.0)
TINY = FrameSpec(split="train", frames=16, houses=4, resolution=64, input_size=64)


@pytest.fixture(scope="module")
def tiny() -> object:
    return render_frames(TINY, progress=False)


def _room() -> tuple[House, object]:
    """A 6 x 12 m room seen from (1, 6) facing +x: a wardrobe (not a target) straight ahead,
    a bed (a target) to the left."""
    house = House.empty_room(6.0, 12.0)
    house.add_object("wardrobe", (3.0, 5.7, 3.6, 6.3))
    house.add_object("bed", (3.0, 7.5, 5.0, 9.0))
    return house, render(kind_house(house), 1.0, 6.0, 0.0, CAM)


@pytest.mark.parametrize("side", [32, 64, 96, 100, 128])
def test_trunk_grid_is_the_trunks_output_size(side: int) -> None:
    assert trunk_grid(side) == ResNet18Trunk().output_size((side, side))


def test_kind_frames_are_the_houses_frames_with_every_kind_named() -> None:
    env = EmbeddedEnv(camera=SimCamera(width=64, height=64))
    rng = np.random.default_rng(3)
    clutter_pixels = 0
    for scene in env.scenes("train")[:3]:
        env.load(scene)
        labelled = kind_house(env.house)
        for _ in range(8):
            xy = env.sample_navigable(rng)
            heading = float(rng.uniform(-math.pi, math.pi))
            own, kinds = env.view(xy, heading), render(labelled, *xy, heading, env.camera)
            assert np.array_equal(own.rgb, kinds.rgb) and np.array_equal(own.depth, kinds.depth)
            target = own.semantic >= 0
            # Wherever the simulator names a target category, the kind image names that kind.
            named = np.array(KINDS)[kinds.semantic[target]]
            assert (named == np.array(CATEGORIES)[own.semantic[target]]).all()
            # Furniture the semantic image leaves out (clutter) has a kind too.
            clutter_pixels += int(((kinds.semantic >= 0) & ~target).sum())
            # No kind where nothing stands.
            assert (kinds.semantic[own.depth == 0] == -1).all()
    assert clutter_pixels > 0


def test_cell_shares_put_each_object_in_the_cells_it_covers() -> None:
    house, obs = _room()
    shares = kind_shares(obs.semantic, (3, 3), len(KINDS))
    wardrobe, bed = KINDS.index("wardrobe"), KINDS.index("bed")
    assert shares[wardrobe, 1, 1] > 0.3  # straight ahead, at eye height
    assert shares[wardrobe][:, [0, 2]].max() == 0.0  # not in the side columns
    assert shares[bed][:, 0].max() > 0.1 and shares[bed][:, 2].max() == 0.0  # left only
    others = [k for k in range(len(KINDS)) if k not in (wardrobe, bed)]
    assert shares[others].max() == 0.0
    assert (shares.sum(axis=0) <= 1.0 + 1e-6).all()
    # The simulator's target-only semantic image shows the bed but not the wardrobe.
    plain = render(house, 1.0, 6.0, 0.0, CAM).semantic
    assert set(np.unique(plain)) == {-1, CATEGORIES.index("bed")}


def test_a_flip_mirrors_the_labels_with_the_image() -> None:
    _, obs = _room()
    rgb = torch.from_numpy(obs.rgb[None].copy())
    labels = torch.from_numpy((kind_shares(obs.semantic, (3, 3), len(KINDS)) >= 0.1)[None])
    labels = labels.float()
    depth = torch.arange(9.0).view(1, 3, 3)
    flip = Jitter(hue_deg=0, saturation=0, brightness=0, contrast=0, flip=1.0)
    x, lab, dep = augment(rgb, labels, depth, flip, torch.Generator().manual_seed(0))
    torch.testing.assert_close(x, to_input(rgb).flip(-1))
    bed = KINDS.index("bed")
    assert lab[0, bed, :, 2].max() == 1 and lab[0, bed, :, 0].max() == 0  # now on the right
    assert torch.equal(dep[0, :, 0], depth[0, :, 2])
    assert labels[0, bed, :, 0].max() == 1  # the input is untouched


def test_colour_jitter_turns_hues_and_keeps_greys_and_luminance() -> None:
    red, grey = [150, 90, 90], [120, 120, 120]  # a muted red: every hue of it is in gamut
    rgb = torch.tensor([red, grey], dtype=torch.uint8).view(2, 1, 1, 3).repeat(32, 4, 4, 1)
    labels, depth = torch.zeros(64, 1, 1, 1), torch.ones(64, 1, 1)
    hue_only = Jitter(hue_deg=180, saturation=0, brightness=0, contrast=0, flip=0)
    x, _, _ = augment(rgb, labels, depth, hue_only, torch.Generator().manual_seed(1))
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    out = (x * std + mean)[:, :, 0, 0]  # (64, 3) RGB in [0, 1]
    reds, greys = out[0::2], out[1::2]
    torch.testing.assert_close(greys, torch.full_like(greys, 120 / 255), atol=1e-4, rtol=0)
    assert set(reds.argmax(dim=1).tolist()) == {0, 1, 2}  # the red turns every way
    assert reds.max() < 1.0 and reds.min() > 0.0  # nothing clipped, so luminance holds:
    y = torch.tensor([0.299, 0.587, 0.114])
    torch.testing.assert_close(reds @ y, torch.full((32,), float(torch.tensor(red) / 255 @ y)))


def test_frame_sets_are_seeded_labelled_and_cached(tiny: object, tmp_path: Path) -> None:
    assert tiny.rgb.shape == (16, 64, 64, 3) and tiny.shares.shape == (16, len(KINDS), 2, 2)
    assert sorted(set(tiny.house.tolist())) == [0, 1, 2, 3]
    assert (tiny.depth > 0).all() and tiny.shares.max() <= 1.0
    path = frames_path(TINY, tmp_path)
    again = cached_frames(TINY, tmp_path, progress=False)
    assert path.is_file() and np.array_equal(again.rgb, tiny.rgb)  # the same views again
    loaded = load_frames(path)
    assert np.array_equal(loaded.shares, tiny.shares) and loaded.spec == TINY
    other = FrameSpec(split="train", frames=16, houses=4, resolution=64, input_size=64, seed=1)
    assert frames_path(other, tmp_path) != path


def test_a_few_steps_on_a_tiny_set_lower_the_loss(tiny: object, tmp_path: Path) -> None:
    config = TrainConfig(epochs=6, batch_size=8, lr=1e-3, jitter=Jitter.none(), log_every=1)
    net = seeded_net(len(KINDS), depth_head=True, seed=0)
    trainer = PerceptionTrainer(net, tiny, None, config)
    history = trainer.fit(progress=False)["train"]
    assert len(history) == 12
    first, last = history[0], history[-3:]
    assert np.mean([r["loss"] for r in last]) < 0.7 * first["loss"]
    assert np.mean([r["bce"] for r in last]) < first["bce"]
    assert trainer.images_per_s > 0


def test_kind_weights_by_their_definition() -> None:
    labels = torch.zeros(10, 3, 2, 5)  # 100 cells per kind
    labels[:, 0, 0, :] = 1  # kind 0 in half the cells: weight 1
    labels[0, 1, 0, 0] = 1  # kind 1 in 1 cell of 100: (99 / 1) ** b
    w = kind_weights(labels, 0.5)
    assert w.shape == (3, 1, 1)
    assert w[0].item() == pytest.approx(1.0)
    assert w[1].item() == pytest.approx(99**0.5, rel=1e-4)
    assert w[2].item() == MAX_KIND_WEIGHT  # never seen: bounded
    assert kind_weights(labels, 1.0)[1].item() == MAX_KIND_WEIGHT  # 99 clipped to the bound
    assert kind_weights(labels, 0.0) is None
    with pytest.raises(ValueError, match="balance"):
        kind_weights(labels, -0.5)


def test_balanced_kinds_raise_the_rare_kinds_scores_where_they_are(tiny: object) -> None:
    """The same net, views and steps with and without balance: weighted positives end with
    higher scores on the cells that show a kind, and the val loss is the plain BCE both ways."""
    labels = torch.from_numpy(tiny.labels(0.1))
    x = to_input(torch.from_numpy(np.ascontiguousarray(tiny.rgb)))
    scores = []
    for balance in (0.0, 1.0):
        config = TrainConfig(epochs=3, batch_size=8, balance=balance, jitter=Jitter.none())
        trainer = PerceptionTrainer(seeded_net(len(KINDS), True, 0), tiny, tiny, config)
        trainer.fit(progress=False)
        with torch.inference_mode():
            logits, _ = trainer.net(x)
        scores.append(torch.sigmoid(logits)[labels > 0].mean().item())
        assert trainer.history["val"][-1]["bce"] > 0
    assert scores[1] > scores[0] + 0.05


def test_training_resumes_where_it_stopped(tiny: object, tmp_path: Path) -> None:
    def config(epochs: int) -> TrainConfig:
        return TrainConfig(epochs=epochs, batch_size=8, jitter=Jitter(), log_every=1)

    whole = PerceptionTrainer(seeded_net(len(KINDS), True, 0), tiny, None, config(2))
    whole.fit(progress=False)
    first = PerceptionTrainer(seeded_net(len(KINDS), True, 0), tiny, None, config(2))
    first.fit(progress=False, checkpoint=tmp_path / "state.pt", until=1)  # stopped half way
    assert first.step == 2
    rest = PerceptionTrainer(seeded_net(len(KINDS), True, 0), tiny, None, config(2))
    rest.load(tmp_path / "state.pt")
    rest.fit(progress=False)
    assert rest.step == whole.step == 4
    done = rest.net.state_dict()
    for name, a in whole.net.state_dict().items():
        assert torch.allclose(a.float(), done[name].float(), atol=1e-6), name
    other = PerceptionTrainer(seeded_net(len(KINDS), True, 0), tiny, None, TrainConfig(lr=0.1))
    with pytest.raises(ValueError, match="other training options"):
        other.load(tmp_path / "state.pt")


def test_average_precision_and_auc_by_their_definitions() -> None:
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    labels = np.array([1, 0, 1, 0])
    # Positives at ranks 1 and 3: precision 1/1 and 2/3.
    assert average_precision(scores, labels) == pytest.approx((1 + 2 / 3) / 2)
    # Pairs (positive above negative): (0.9 > 0.8), (0.9 > 0.6), (0.7 > 0.6); not 0.7 < 0.8.
    assert roc_auc(scores, labels) == pytest.approx(3 / 4)
    assert roc_auc(np.array([0.5, 0.5]), np.array([1, 0])) == pytest.approx(0.5)  # a tie
    assert math.isnan(average_precision(scores, np.zeros(4)))


def test_the_linear_probe_finds_a_linear_signal_and_not_noise() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 8)).astype(np.float32)
    y = np.stack([(x[:, 0] > 0.5), rng.random(600) < 0.3], axis=1).astype(np.float32)
    layer, mean, std = fit_probe(x[:400], y[:400])
    with torch.inference_mode():
        s = layer(torch.from_numpy((x[400:] - mean) / std)).numpy()
    assert roc_auc(s[:, 0], y[400:, 0]) > 0.97
    assert abs(roc_auc(s[:, 1], y[400:, 1]) - 0.5) < 0.15


def test_probe_trunk_reports_every_kind(tiny: object) -> None:
    trunk = seeded_net(len(KINDS), True, 0).trunk
    train, val = tiny.subset(np.arange(8)), tiny.subset(np.arange(8, 16))
    for result in (probe_trunk(trunk, train, val, 0.1, 1), colour_probe(train, val, 0.1, 1)):
        assert set(result["per_kind"]) == set(KINDS)
        assert result["train_cells"] == result["val_cells"] == 8 * 4
        for kind in result["kinds_scored"]:
            assert 0.0 <= result["per_kind"][kind]["ap"] <= 1.0
        for test in ("hue_shifted", "hue_free"):
            assert set(result[test]["ap"]) == set(result["kinds_scored"])


def test_hue_shifted_frames_keep_greys_and_turn_colours(tiny: object) -> None:
    frames = np.stack([np.full((8, 8, 3), 128, np.uint8), np.zeros((8, 8, 3), np.uint8)] * 8)
    frames[1::2] = (150, 90, 90)  # a muted red
    turned = hue_shifted(frames, seed=0)
    assert turned.dtype == np.uint8 and turned.shape == frames.shape
    assert np.abs(turned[0::2].astype(int) - 128).max() <= 1  # grey stays grey
    assert len({tuple(f[0, 0]) for f in turned[1::2]}) == 8  # each red turned its own way
    assert np.array_equal(hue_shifted(frames, seed=0), turned)  # seeded


def test_colour_features_of_a_plain_cell() -> None:
    frame = np.zeros((1, 64, 64, 3), np.uint8)
    frame[0, :32, :32] = (255, 0, 0)  # the top-left cell red, the rest black
    f = colour_features(frame, (2, 2))
    assert f.shape == (4, 6 + 36 + 4)
    np.testing.assert_allclose(f[0, :6], [1, 0, 0, 0, 0, 0])
    hist = f[0, 6:42]
    assert hist.sum() == pytest.approx(1.0) and hist.max() == pytest.approx(1.0)
    assert f[0, -1] == 1.0 and f[3, 42] == 1.0  # bright red; black is in the darkest bin


def test_the_command_writes_a_trunk_train_can_load_and_a_report(tmp_path: Path) -> None:
    from sim_runner.commands import main
    from sim_runner.learning.perception.weights import SOURCE_TRAINED, read_trunk_weights

    out = tmp_path / "trunk"
    argv = ["train-trunk", "--out", str(out), "--frames", "16", "--val-frames", "8"]
    argv += ["--houses", "2", "--val-houses", "2", "--resolution", "64", "--input-size", "64"]
    argv += ["--epochs", "1", "--batch-size", "8", "--probe-frames", "16", "--threads", "1"]
    assert main(argv) == 0
    _, identity = read_trunk_weights(out / "trunk.pt")
    assert identity["source"] == SOURCE_TRAINED and identity["info"]["input_size"] == [64, 64]
    report = json.loads((out / "report.json").read_text())
    assert report["data"]["train"]["frames"] == 16 and report["data"]["val"]["houses"] == 2
    assert report["steps"] == 2 and report["throughput"]["train_images_per_s"] > 0
    assert set(report["probe"]) >= {"random", "learned", "colour"}
    assert (out / "loss.png").stat().st_size > 1000 and (out / "state.pt").is_file()
    # Frame sets are cached in the output folder and reused by a resumed run.
    cached = sorted(p.name for p in out.glob("frames-*.npz"))
    assert len(cached) == 2
    assert main([*argv, "--resume", "--probe-frames", "0"]) == 0
    assert sorted(p.name for p in out.glob("frames-*.npz")) == cached
    # The kinds' balance is an option of the loop: it is recorded and a bad one is refused.
    assert (
        main([*argv, "--out", str(tmp_path / "b"), "--balance", "0.5", "--probe-frames", "0"]) == 0
    )
    assert json.loads((tmp_path / "b" / "report.json").read_text())["config"]["balance"] == 0.5
    assert main([*argv, "--balance", "-1"]) == 2


def test_frames_of_the_contents_world_come_from_its_houses() -> None:
    """--world reaches the houses: the same spec in the two worlds names another frame set and
    renders other pixels of the same houses."""
    from sim_runner.learning.perception.frames import FrameSpec, render_frames

    classic = render_frames(FrameSpec(frames=6, houses=2, world="classic"), progress=False)
    contents = render_frames(FrameSpec(frames=6, houses=2, world="contents"), progress=False)
    assert FrameSpec(world="classic").key() != FrameSpec(world="contents").key()
    assert not np.array_equal(classic.rgb, contents.rgb)
    assert np.array_equal(classic.house, contents.house)


@pytest.mark.parametrize(
    ("spec", "key"),
    [
        ({}, "ad02d605fae4"),
        ({"split": "val", "frames": 500}, "355671cb354a"),
        ({"frames": 16, "houses": 4, "resolution": 64, "input_size": 64}, "684792ea5e94"),
        ({"world": "contents", "look_noise": 0.5, "hfov_deg": 79.0}, "0681c8d0d358"),
    ],
)
def test_frame_set_names_stay_what_they_were(spec: dict, key: str) -> None:
    """Cached frame sets are found by FrameSpec.key(): the same settings keep naming the same
    file whatever the order or the home of the spec's fields."""
    from sim_runner.learning.perception.frames import FrameSpec

    assert FrameSpec(**spec).key() == key
