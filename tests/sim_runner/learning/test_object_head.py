"""The Q-network's object head: it reads the trunk's per-cell object chances, class by class.

What it claims: a class's value moves when that class's object appears in a cell (and the
other classes' do not), the kind head it reads is perception's and never trains with Q, and it
travels through trunk files, checkpoints, runtimes and ``train --object-head``.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from service.inference.runtimes.build import make_runtime
from service.model import load_checkpoint
from service.model.checkpoint import (
    ARCHITECTURE,
    ARCHITECTURE_OBJECTS,
    CheckpointError,
    ModelMetadata,
    save_checkpoint,
)
from service.model.qnetwork import CLASSES, QNetwork
from service.model.resnet import TRUNK_CHANNELS
from sim_runner.embedded.looks import KINDS
from sim_runner.learning.perception.model import seeded_net
from sim_runner.learning.perception.weights import (
    TrunkWeightsError,
    read_kind_head,
    save_trunk,
)
from sim_runner.learning.training.features import TrunkSpec, make_network
from sim_runner.learning.training.qlearning import head_parameters
from tests.sim_runner.learning.tiny_training import tiny_tours, train_tiny


def _net(object_head: bool, seed: int = 3, size: int = 64) -> QNetwork:
    torch.manual_seed(seed)
    return QNetwork((size, size), object_head=object_head).eval()


def _trunk_file(tmp_path: Path, with_head: bool = True) -> tuple[Path, torch.nn.Conv2d]:
    net = seeded_net(len(KINDS), depth_head=False, seed=5)
    with torch.no_grad():
        net.kinds.weight.copy_(torch.randn_like(net.kinds.weight))
        net.kinds.bias.copy_(torch.arange(len(KINDS), dtype=torch.float32))
    head = net.kinds if with_head else None
    return save_trunk(tmp_path / "trunk.pt", net.trunk, {"kinds": list(KINDS)}, head), net.kinds


def test_a_zero_object_head_is_the_plain_network_of_the_same_seed() -> None:
    plain, objects = _net(False), _net(True)
    missing = objects.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["kinds.bias", "kinds.weight", "object_q"]
    features = torch.randn(4, TRUNK_CHANNELS, 2, 2)
    with torch.no_grad():
        torch.testing.assert_close(objects.head(features), plain.head(features))


def test_a_class_value_moves_with_its_own_object_in_its_cell_and_no_other() -> None:
    net = _net(True)
    c = CLASSES.index("bed")
    weight = torch.zeros(len(CLASSES), TRUNK_CHANNELS)
    weight[c, 0] = 10.0  # channel 0 is "bed here"
    net.set_kind_head(weight, torch.full((len(CLASSES),), -5.0))
    with torch.no_grad():
        net.object_q[c, 1, 0, 1] = 0.4  # action 1 (left) gains when bed is in the top-right cell
    base = torch.zeros(1, TRUNK_CHANNELS, 2, 2)
    seen = base.clone()
    seen[0, 0, 0, 1] = 1.0  # the bed appears in that cell
    with torch.no_grad():
        delta = (net.head(seen) - net.head(base))[0]
    expected = 0.4 * (torch.sigmoid(torch.tensor(5.0)) - torch.sigmoid(torch.tensor(-5.0)))
    # The plain layers see the feature too; take their part out with a zero object head.
    with torch.no_grad():
        net.object_q.zero_()
        plain_delta = (net.head(seen) - net.head(base))[0]
    own = delta - plain_delta
    assert own[c, 1].item() == pytest.approx(expected.item(), rel=1e-4)
    own[c, 1] = 0.0
    assert own.abs().max().item() < 1e-6  # no other class or action moved


def test_the_kind_head_is_not_trained_with_q() -> None:
    net = _net(True)
    names = {n for n, p in net.named_parameters() if any(p is q for q in head_parameters(net))}
    assert "object_q" in names and "fc3.weight" in names
    assert not any(n.startswith(("kinds.", "trunk.")) for n in names)


def test_a_trunk_file_carries_its_kind_head_in_class_order(tmp_path: Path) -> None:
    path, kinds = _trunk_file(tmp_path)
    weight, bias = read_kind_head(path, ("toilet", "bed"))
    rows = [KINDS.index("toilet"), KINDS.index("bed")]
    torch.testing.assert_close(weight, kinds.weight.detach()[rows])
    assert bias.tolist() == [float(r) for r in rows]  # the bias was each kind's index
    with pytest.raises(TrunkWeightsError, match="names no 'piano'"):
        read_kind_head(path, ("bed", "piano"))
    bare, _ = _trunk_file(tmp_path / "bare", with_head=False)
    with pytest.raises(TrunkWeightsError, match="has no kind head"):
        read_kind_head(bare, ("bed",))


def test_make_network_gives_the_object_head_the_files_kind_head(tmp_path: Path) -> None:
    path, kinds = _trunk_file(tmp_path)
    spec = TrunkSpec(seed=0, input_size=(64, 64), weights=str(path), bn_images=0, object_head=True)
    net = make_network(spec)
    assert net.object_head
    rows = [KINDS.index(c) for c in CLASSES]
    torch.testing.assert_close(net.kinds.weight.detach(), kinds.weight.detach()[rows])
    with pytest.raises(ValueError, match="needs a trunk file"):
        make_network(TrunkSpec(input_size=(64, 64), bn_images=0, object_head=True))


def test_checkpoints_keep_the_architecture_and_refuse_a_mismatch(tmp_path: Path) -> None:
    net = _net(True)
    with torch.no_grad():
        net.object_q.normal_()
    meta = ModelMetadata(input_size=(64, 64), architecture=ARCHITECTURE_OBJECTS)
    save_checkpoint(tmp_path / "q.pt", net, meta)
    loaded, loaded_meta = load_checkpoint(tmp_path / "q.pt")
    assert loaded.object_head and loaded_meta.architecture == ARCHITECTURE_OBJECTS
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), net(x))
    with pytest.raises(CheckpointError, match="disagrees with the network's"):
        save_checkpoint(tmp_path / "bad.pt", net, ModelMetadata(input_size=(64, 64)))
    with pytest.raises(CheckpointError, match="'qnet-vgg' is not supported"):
        save_checkpoint(
            tmp_path / "bad.pt", net, ModelMetadata(input_size=(64, 64), architecture="qnet-vgg")
        )
    assert ModelMetadata().architecture == ARCHITECTURE


@pytest.mark.parametrize("runtime", ["onnx", "bf16", "int8"])
def test_the_exported_runtimes_compute_the_object_head(runtime: str) -> None:
    net = _net(True)
    with torch.no_grad():
        net.object_q.normal_(std=0.5)
        net.kinds.weight.normal_(std=0.2)
    meta = ModelMetadata(input_size=(64, 64), architecture=ARCHITECTURE_OBJECTS)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 3, 64, 64)).astype(np.float32)
    plain = copy.deepcopy(net)
    with torch.no_grad():
        plain.object_q.zero_()
        want = net(torch.from_numpy(x)).numpy()
        without = plain(torch.from_numpy(x)).numpy()
    got = make_runtime(runtime, net, meta, threads=1).predict(x)
    head_part = np.abs(want - without).mean()
    if runtime == "onnx":  # exact up to float rounding
        assert np.abs(got - want).max() < 1e-4 < head_part
    else:  # bf16 or INT8: much nearer the network than the network without its object head
        assert np.abs(got - want).mean() < 0.25 * head_part


@pytest.fixture(scope="module")
def tours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_tours(tmp_path_factory.mktemp("tours"))


def test_train_object_head_learns_the_head_and_keeps_the_kind_head(
    tours: Path, tmp_path: Path
) -> None:
    path, kinds = _trunk_file(tmp_path)
    out = tmp_path / "run"
    train_tiny(
        tours, out, "--trunk-weights", str(path), "--object-head", "--lr", "1e-2", "--steps", "30"
    )
    model, meta = load_checkpoint(out / "vlv-qnet.pt")
    assert meta.architecture == ARCHITECTURE_OBJECTS and meta.training["trunk"]["object_head"]
    rows = [KINDS.index(c) for c in CLASSES]
    # float16 in the checkpoint: equal to the file's kind head up to half precision.
    torch.testing.assert_close(
        model.kinds.weight, kinds.weight.detach()[rows], atol=2e-3, rtol=2e-3
    )
    assert model.object_q.abs().max().item() > 0  # it learned (it starts at zero)


def test_train_object_head_refuses_a_trunk_without_a_kind_head(tours: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit, match="--object-head needs --trunk-weights"):
        train_tiny(tours, out, "--object-head")
    bare, _ = _trunk_file(tmp_path, with_head=False)
    with pytest.raises(SystemExit, match=r"--object-head: .*has no kind head"):
        train_tiny(tours, out, "--trunk-weights", str(bare), "--object-head")
    assert not out.exists()
