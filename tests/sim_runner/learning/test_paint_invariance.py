"""Perception pretraining that learns to ignore the paint: repainted twins of every frame, the
paint share of a trunk's features, and the loss that lowers it (train-trunk --repaint
--invariance); and a run that starts from a trained trunk (--init) to add it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from sim_runner.commands import main
from sim_runner.embedded import EmbeddedEnv, generate_house
from sim_runner.embedded.house import split_seeds
from sim_runner.embedded.looks import KINDS
from sim_runner.embedded.render import render
from sim_runner.embedded.world_controls import random_paint
from sim_runner.learning.perception.frames import (
    FrameSpec,
    cached_frames,
    frames_path,
    load_frames,
    render_frames,
)
from sim_runner.learning.perception.model import Jitter, seeded_net
from sim_runner.learning.perception.pipeline import (
    PretrainOptions,
    pretrain,
    start_from,
    trunk_paint_share,
)
from sim_runner.learning.perception.training import (
    PerceptionTrainer,
    TrainConfig,
    paint_share,
    pair_loss,
)
from sim_runner.learning.perception.weights import file_sha256, read_trunk_weights, save_trunk
from sim_runner.nav_env import SimCamera

CAM = SimCamera(width=96, height=96)
TINY = FrameSpec(split="train", frames=12, houses=3, resolution=64, input_size=64, world="contents")


@pytest.fixture(scope="module")
def twins() -> object:
    return render_frames(dataclasses.replace(TINY, repaint=True), progress=False)


@pytest.mark.parametrize("world", ["classic", "contents"])
def test_random_paint_changes_walls_and_floors_and_nothing_else(world: str) -> None:
    house = generate_house(split_seeds("val", 1)[0], world=world)
    painted = random_paint(house, np.random.default_rng(3))
    assert all(a.look != b.look for a, b in zip(house.rooms, painted.rooms, strict=True))
    assert [o.rgb for o in painted.objects] == [o.rgb for o in house.objects]
    env = EmbeddedEnv(camera=CAM, world=world)
    env.load_house(house)
    x, y = env.sample_navigable(np.random.default_rng(0))
    a, b = render(house, x, y, 0.5, CAM), render(painted, x, y, 0.5, CAM)
    for name in ("depth", "semantic", "instance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    furniture = a.instance >= 0
    np.testing.assert_array_equal(a.rgb[furniture], b.rgb[furniture])
    assert (a.rgb != b.rgb).any(axis=2)[~furniture].mean() > 0.5
    again = random_paint(house, np.random.default_rng(3))
    assert [r.look for r in again.rooms] == [r.look for r in painted.rooms]


def test_repainted_twins_are_the_same_views_with_other_paint(twins: object, tmp_path: Path) -> None:
    plain = render_frames(TINY, progress=False)
    # The frames are those of the set without twins; the twins differ, and are per frame.
    np.testing.assert_array_equal(twins.rgb, plain.rgb)
    np.testing.assert_array_equal(twins.shares, plain.shares)
    assert plain.rgb_paint is None and twins.rgb_paint.shape == twins.rgb.shape
    differ = (twins.rgb != twins.rgb_paint).any(axis=3).mean(axis=(1, 2))
    assert (differ > 0.2).all()
    # Adding twins names another file; a set without them keeps its old name.
    assert dataclasses.replace(TINY, repaint=True).key() != TINY.key()
    cached_frames(twins.spec, tmp_path, progress=False)
    loaded = load_frames(frames_path(twins.spec, tmp_path))
    assert loaded.spec.repaint
    np.testing.assert_array_equal(loaded.rgb_paint, twins.rgb_paint)
    assert twins.subset(np.array([2, 0])).rgb_paint.shape[0] == 2


def test_the_paint_share_is_zero_for_the_same_features_and_about_one_for_others() -> None:
    g = torch.Generator().manual_seed(0)
    a = torch.randn(16, 32, 3, 3, generator=g)
    assert float(paint_share(a, a)) == 0.0
    b = torch.randn(16, 32, 3, 3, generator=g)
    assert float(paint_share(a, b)) == pytest.approx(1.0, abs=0.08)
    near = a + 0.1 * b
    assert float(paint_share(a, near)) < 0.01
    # Scale-free: shrinking the features does not lower it.
    assert float(paint_share(0.01 * a, 0.01 * near)) == pytest.approx(float(paint_share(a, near)))


def test_the_pair_loss_is_its_parts_and_a_twin_is_augmented_as_its_view(twins: object) -> None:
    config = TrainConfig(batch_size=4, invariance=2.0, jitter=Jitter())
    net = seeded_net(len(KINDS), depth_head=True, seed=0)
    # Twins equal to their views: with the same augmentation the share is exactly zero.
    same = dataclasses.replace(twins, rgb_paint=twins.rgb.copy())
    trainer = PerceptionTrainer(net, same, None, config)
    g = torch.Generator().manual_seed(5)
    _, _, _, share = trainer._batch(torch.arange(4), g)
    assert share.item() == 0.0
    # With other paint it is not, and the loss is the sum of its weighted parts.
    trainer = PerceptionTrainer(net, twins, None, config)
    loss, bce, depth, share = trainer._batch(torch.arange(4), torch.Generator().manual_seed(5))
    assert share.item() > 0.01
    expected = bce.item() + 2.0 * share.item() + config.depth_weight * depth.item()
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    x = torch.zeros(2, 3, 64, 64)
    labels, depth_m = torch.zeros(2, len(KINDS), 2, 2), torch.ones(2, 2, 2)
    assert pair_loss(net, x, x, labels, depth_m, config)[3].item() == 0.0


def test_training_with_the_invariance_weight_lowers_the_paint_share(twins: object) -> None:
    def share_after(invariance: float) -> float:
        config = TrainConfig(
            epochs=3, batch_size=6, lr=1e-3, invariance=invariance, jitter=Jitter.none()
        )
        net = seeded_net(len(KINDS), depth_head=True, seed=0)
        trainer = PerceptionTrainer(net, twins, None, config)
        trainer.fit(progress=False)
        return trunk_paint_share(trainer.net.trunk, twins)

    without, with_weight = share_after(0.0), share_after(5.0)
    assert with_weight < 0.5 * without


def test_an_invariance_weight_needs_twins_and_the_command_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plain = render_frames(dataclasses.replace(TINY, frames=4), progress=False)
    with pytest.raises(ValueError, match="repainted twins"):
        PerceptionTrainer(seeded_net(len(KINDS), True, 0), plain, None, TrainConfig(invariance=1))
    with pytest.raises(ValueError, match="repainted twins"):
        trunk_paint_share(seeded_net(len(KINDS), True, 0).trunk, plain)
    for extra in (["--invariance", "1"], ["--invariance", "-1", "--repaint"]):
        assert main(["train-trunk", "--out", str(tmp_path), *extra]) == 2
        assert "needs --repaint" in capsys.readouterr().err
        assert not (tmp_path / "trunk.pt").exists()
    notes = tmp_path / "notes.txt"
    notes.write_text("not weights")
    assert main(["train-trunk", "--out", str(tmp_path), "--init", str(notes)]) == 2
    assert "error: --init" in capsys.readouterr().err
    assert not list(tmp_path.glob("frames-*"))  # refused before any frame was rendered


def test_a_run_can_start_from_a_trunk_file_or_torchvisions(tmp_path: Path) -> None:
    donor = seeded_net(len(KINDS), depth_head=True, seed=3)
    path = save_trunk(tmp_path / "trunk.pt", donor.trunk, {"kinds": list(KINDS)}, donor.kinds)
    net = seeded_net(len(KINDS), depth_head=True, seed=0)
    assert start_from(net, path, KINDS)
    for key, value in donor.trunk.state_dict().items():
        assert torch.equal(net.trunk.state_dict()[key], value), key
    assert torch.equal(net.kinds.weight, donor.kinds.weight)
    # torchvision's layout (no kind head): the trunk only, the seeded kind head kept.
    plain = tmp_path / "resnet18.pth"
    torch.save({k: v for k, v in donor.trunk.state_dict().items()}, plain)
    fresh, seeded = (seeded_net(len(KINDS), depth_head=True, seed=0) for _ in range(2))
    assert not start_from(fresh, plain, KINDS)
    assert torch.equal(fresh.trunk.conv1.weight, donor.trunk.conv1.weight)
    assert torch.equal(fresh.kinds.weight, seeded.kinds.weight)
    # A run started from it records where it started.
    spec = dataclasses.replace(TINY, frames=8, houses=2)
    opts = PretrainOptions(
        out=tmp_path / "run",
        train=spec,
        val=dataclasses.replace(spec, split="val", frames=4),
        config=TrainConfig(epochs=1, batch_size=4, jitter=Jitter.none()),
        probe_frames=0,
        init=path,
        progress=False,
    )
    pretrain(opts)
    _, identity = read_trunk_weights(tmp_path / "run" / "trunk.pt")
    assert identity["info"]["init"]["weights_source"]["sha256"] == file_sha256(path)
