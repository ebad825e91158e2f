"""Trunk weight files: train-trunk's, torchvision's layout, refusals, and train --trunk-weights."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from service.model import load_checkpoint
from service.model.checkpoint import ModelMetadata, save_checkpoint
from service.model.qnetwork import QNetwork
from service.model.resnet import ResNet18
from sim_runner.embedded.looks import KINDS
from sim_runner.learning.perception.model import seeded_net
from sim_runner.learning.perception.weights import (
    SOURCE_TORCHVISION,
    SOURCE_TRAINED,
    TrunkWeightsError,
    file_sha256,
    read_trunk_weights,
    save_trunk,
    trunk_file_error,
    weights_record,
)
from sim_runner.learning.training.features import TrunkSpec, make_network, trunk_fingerprint
from tests.sim_runner.learning.tiny_training import tiny_tours, train_tiny


def _trained_trunk(tmp_path: Path) -> tuple[Path, torch.nn.Module]:
    net = seeded_net(len(KINDS), depth_head=True, seed=7)
    with torch.no_grad():  # not the seeded init any more
        for p in net.trunk.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return save_trunk(tmp_path / "trunk.pt", net.trunk, {"kinds": list(KINDS)}), net.trunk


def _torchvision_file(tmp_path: Path) -> tuple[Path, dict[str, torch.Tensor]]:
    """A state dict with torchvision ResNet-18's keys and shapes (fc included), as
    resnet18-f37072fd.pth holds."""
    torch.manual_seed(11)
    state = ResNet18(num_classes=1000).state_dict()
    path = tmp_path / "resnet18-f37072fd.pth"
    torch.save(state, path)
    return path, state


def _no_bn(weights: Path | None) -> QNetwork:
    return make_network(TrunkSpec(seed=0, input_size=(64, 64), weights=weights, bn_images=0))


def test_a_trunk_file_round_trips_into_the_q_network(tmp_path: Path) -> None:
    path, trunk = _trained_trunk(tmp_path)
    state, identity = read_trunk_weights(path)
    assert identity["source"] == SOURCE_TRAINED and identity["info"]["kinds"] == list(KINDS)
    assert identity["sha256"] == file_sha256(path)
    net = _no_bn(path)
    for name, value in trunk.state_dict().items():
        assert torch.equal(net.trunk.state_dict()[name], value), name
        assert torch.equal(state[name], value), name
    # Another trunk, another fingerprint: a feature cache of the seeded trunk is not reused.
    assert trunk_fingerprint(net) != trunk_fingerprint(_no_bn(None))


def test_torchvisions_state_dict_loads_with_its_classifier_ignored(tmp_path: Path) -> None:
    path, state = _torchvision_file(tmp_path)
    _, identity = read_trunk_weights(path)
    assert identity["source"] == SOURCE_TORCHVISION
    net = _no_bn(path)
    own = net.trunk.state_dict()
    assert not any(k.startswith("fc.") for k in own)
    for name, value in own.items():
        assert torch.equal(value, state[name]), name
    record = weights_record(path)["weights_source"]
    assert record["source"] == SOURCE_TORCHVISION and record["sha256"] == file_sha256(path)
    assert weights_record(None) == {}


@pytest.mark.parametrize(
    ("change", "named"),
    [
        (lambda s: s.pop("layer4.1.bn2.running_var"), "missing key layer4.1.bn2.running_var"),
        (lambda s: s.update({"conv1.weight": torch.zeros(64, 1, 7, 7)}), "conv1.weight has shape"),
        (lambda s: s.update({"layer5.0.conv1.weight": torch.zeros(1)}), "unexpected key layer5"),
        (lambda s: s.update({"bn1.weight": [1.0] * 64}), "bn1.weight is a list"),
    ],
)
def test_a_state_dict_that_does_not_fit_is_refused_naming_the_first_mismatch(
    tmp_path: Path, change: object, named: str
) -> None:
    state = ResNet18().state_dict()
    change(state)
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    with pytest.raises(TrunkWeightsError, match=named):
        read_trunk_weights(path)
    assert named in trunk_file_error(path)
    with pytest.raises(TrunkWeightsError):
        _no_bn(path)


def test_files_that_are_no_trunk_are_refused(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("not weights")
    assert "not a torch weights file" in trunk_file_error(text)
    assert "no such file" in trunk_file_error(tmp_path / "absent.pt")
    meta = ModelMetadata(input_size=(64, 64))
    qnet = save_checkpoint(tmp_path / "q.pt", QNetwork((64, 64)), meta)
    assert "'vlv-qnet' file" in trunk_file_error(qnet)
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    assert "not a state dict" in trunk_file_error(tmp_path / "tensor.pt")


@pytest.fixture(scope="module")
def tours(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_tours(tmp_path_factory.mktemp("tours"))


def test_train_uses_the_given_trunk_and_records_it(tours: Path, tmp_path: Path) -> None:
    path, trunk = _trained_trunk(tmp_path)
    out = tmp_path / "run"
    train_tiny(tours, out, "--trunk-weights", str(path))
    model, meta = load_checkpoint(out / "vlv-qnet.pt")
    record = meta.training["trunk"]
    assert record["weights"] == str(path) and record["weights_source"]["source"] == SOURCE_TRAINED
    assert record["weights_source"]["sha256"] == file_sha256(path)
    # The trunk's convolutions are the file's (float16 in the checkpoint); BN was re-estimated.
    w = model.trunk.state_dict()["layer3.0.conv1.weight"]
    torch.testing.assert_close(w, trunk.state_dict()["layer3.0.conv1.weight"], atol=1e-3, rtol=1e-3)
    # The feature cache is named by the trunk's fingerprint, and its sidecar says so.
    fingerprint = record["fingerprint"]
    sidecar = out / "work" / f"features-tours-{fingerprint}.npy.json"
    assert json.loads(sidecar.read_text())["trunk"] == fingerprint


def test_train_refuses_a_wrong_trunk_file_before_any_work(tours: Path, tmp_path: Path) -> None:
    state = ResNet18().state_dict()
    state["conv1.weight"] = torch.zeros(64, 1, 7, 7)
    torch.save(state, tmp_path / "grey.pth")
    out = tmp_path / "run"
    with pytest.raises(SystemExit, match=r"--trunk-weights: .*conv1\.weight has shape"):
        train_tiny(tours, out, "--trunk-weights", str(tmp_path / "grey.pth"))
    assert not out.exists()
