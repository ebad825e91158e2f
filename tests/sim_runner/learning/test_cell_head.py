"""The Q-network's cell head: Q is the best cell's score, so one cell can carry a class's value.

What it claims: the value is the largest of the cells' scores (a strong cell raises its class's
value whatever the other cells hold, and where it lies picks the action through the learned
offsets), the network holds no fully connected layers, and the head travels through
checkpoints, every runtime and ``train --cell-head``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from service.inference.runtimes.build import make_runtime
from service.model import load_checkpoint
from service.model.checkpoint import (
    ARCHITECTURE_CELLS,
    CheckpointError,
    ModelMetadata,
    save_checkpoint,
)
from service.model.qnetwork import CELL_CHANNELS, QNetwork
from service.model.resnet import TRUNK_CHANNELS
from tests.sim_runner.learning.tiny_training import tiny_tours, train_tiny


def _net(seed: int = 3, size: int = 64) -> QNetwork:
    torch.manual_seed(seed)
    return QNetwork((size, size), cell_head=True).eval()


def _one_feature_head(net: QNetwork, cls: int) -> None:
    """Make cell scores read one feature channel, for class cls only: score = 2 * channel 0."""
    assert net.cell1 is not None and net.cell2 is not None and net.cell_offset is not None
    with torch.no_grad():
        for p in (net.cell1.weight, net.cell1.bias, net.cell2.weight, net.cell2.bias):
            p.zero_()
        net.cell_offset.zero_()
        net.cell1.weight[0, 0] = 1.0  # hidden 0 = relu(channel 0)
        for a in range(net.num_actions):
            net.cell2.weight[cls * net.num_actions + a, 0] = 2.0


def test_the_cell_head_has_no_fully_connected_layers() -> None:
    net = _net()
    names = {n for n, _ in net.named_parameters() if not n.startswith("trunk.")}
    assert names == {"cell1.weight", "cell1.bias", "cell2.weight", "cell2.bias", "cell_offset"}
    assert net.cell_head and not net.object_head
    assert tuple(net.cell1.weight.shape) == (CELL_CHANNELS, TRUNK_CHANNELS, 1, 1)
    with pytest.raises(ValueError, match="not both"):
        QNetwork((64, 64), object_head=True, cell_head=True)


def test_one_strong_cell_carries_its_class_value_whatever_the_others_hold() -> None:
    net = _net()
    _one_feature_head(net, cls=1)
    features = torch.zeros(3, TRUNK_CHANNELS, 2, 2)
    features[1, 0, 1, 0] = 0.5  # one cell shows "the object"
    features[2, 0, 1, 0] = 0.5
    features[2, 1:] = torch.rand(TRUNK_CHANNELS - 1, 2, 2) * 5  # everything else differs
    with torch.no_grad():
        v = QNetwork.values(net.head(features))
    assert v[0].abs().max() == 0
    assert v[1, 1].item() == pytest.approx(1.0) and v[1].sum().item() == pytest.approx(1.0)
    torch.testing.assert_close(v[2], v[1])  # the other cells' contents did not matter


def test_the_offsets_pick_the_action_by_where_the_cell_lies() -> None:
    net = _net()
    _one_feature_head(net, cls=0)
    with torch.no_grad():
        net.cell_offset[0, 0, :, 0] = 0.3  # action 0 prefers the left column
        net.cell_offset[0, 2, :, 1] = 0.3  # action 2 the right one
    left = torch.zeros(1, TRUNK_CHANNELS, 2, 2)
    left[0, 0, 0, 0] = 1.0
    right = torch.zeros(1, TRUNK_CHANNELS, 2, 2)
    right[0, 0, 0, 1] = 1.0
    with torch.no_grad():
        assert net.head(left)[0, 0].argmax().item() == 0
        assert net.head(right)[0, 0].argmax().item() == 2


def test_checkpoints_keep_the_cell_architecture(tmp_path: Path) -> None:
    net, x = _net(), torch.randn(2, 3, 64, 64)
    path = save_checkpoint(
        tmp_path / "q.pt", net, ModelMetadata(input_size=(64, 64), architecture=ARCHITECTURE_CELLS)
    )
    loaded, loaded_meta = load_checkpoint(path)
    with torch.no_grad():
        assert loaded.cell_head and torch.equal(loaded(x), net(x))
    assert loaded_meta.architecture == ARCHITECTURE_CELLS
    plain = ModelMetadata(input_size=(64, 64))  # the default architecture: the FC head
    with pytest.raises(CheckpointError, match="disagrees with the network's 'qnet-resnet18-cells'"):
        save_checkpoint(tmp_path / "bad.pt", _net(), plain)


@pytest.mark.parametrize("runtime", ["onnx", "bf16", "int8"])
def test_the_exported_runtimes_compute_the_cell_head(runtime: str) -> None:
    net = _net()
    meta = ModelMetadata(input_size=(64, 64), architecture=ARCHITECTURE_CELLS)
    x = np.random.default_rng(0).normal(size=(6, 3, 64, 64)).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    got = make_runtime(runtime, net, meta, threads=1).predict(x)
    spread = want.std()
    if runtime == "onnx":  # exact up to float rounding
        assert np.abs(got - want).max() < 1e-4
    else:  # bf16 or INT8: near the network, against how much its values differ
        assert np.abs(got - want).mean() < 0.25 * spread


@pytest.fixture(scope="module")
def tours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_tours(tmp_path_factory.mktemp("tours"))


def test_train_cell_head_learns_a_cell_network(tours: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    train_tiny(tours, out, "--cell-head", "--lr", "1e-2", "--steps", "30")
    model, meta = load_checkpoint(out / "vlv-qnet.pt")
    assert meta.architecture == ARCHITECTURE_CELLS and meta.training["trunk"]["cell_head"]
    assert model.cell_offset.abs().max().item() > 0  # it learned (the offsets start at zero)


def test_train_refuses_two_heads(tours: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit, match="choose one"):
        train_tiny(tours, out, "--cell-head", "--object-head")
    assert not out.exists()
