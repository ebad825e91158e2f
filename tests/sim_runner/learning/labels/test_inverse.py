"""The inverse model: shapes, checkpoints, determinism, and that it learns a recoverable action."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from sim_runner.learning.labels.inverse_model import (
    FIT_FLOOR,
    InverseConfig,
    InverseModel,
    fit_warning,
    load_inverse,
    predict_actions,
    save_inverse,
    train_inverse,
)


@dataclass
class FakeTours:
    """The two arrays of a Tours the inverse model reads."""

    action: np.ndarray  # (N,) int8, -1 at each tour's last step
    tour: np.ndarray  # (N,) int32


def synthetic(tours: int, steps: int, channels: int = 32, views: int = 4, seed: int = 0):
    """(features (N, V, C, 3, 3) float16, FakeTours) of a world the action is recoverable in.

    A fixed panorama of 12 columns (30 degree headings) and 6 depth rows: view v of a step with
    heading index h and depth index z shows columns h + 3v .. h + 3v + 2 and rows z .. z + 2,
    plus noise. turn_left is h + 1, turn_right h - 1, move_forward z + 1; actions mostly forward.
    """
    rng = np.random.default_rng(seed)
    columns = np.abs(rng.normal(size=(channels, 12)))
    rows = np.abs(rng.normal(size=(channels, 6)))
    feats, actions, ids = [], [], []
    for t in range(tours):
        h, z = rng.integers(12), rng.integers(6)
        for s in range(steps):
            cols = (h + 3 * np.arange(views)[:, None] + np.arange(3)) % 12  # (V, 3)
            f = columns[:, cols].transpose(1, 0, 2)[:, :, None, :]  # (V, C, 1, 3)
            f = f + rows[:, (z + np.arange(3)) % 6][None, :, :, None]  # (V, C, 3, 3)
            feats.append(f + 0.1 * rng.normal(size=f.shape))
            ids.append(t)
            a = int(rng.choice(3, p=[0.6, 0.2, 0.2])) if s < steps - 1 else -1
            actions.append(a)
            z, h = (z + 1) % 6 if a == 0 else z, (h + (a == 1) - (a == 2)) % 12
    features = np.stack(feats).astype(np.float16)
    return features, FakeTours(np.array(actions, np.int8), np.array(ids, np.int32))


def test_shapes_and_float16_input():
    model = InverseModel((512, 3, 3)).eval()
    f0 = torch.rand(5, 512, 3, 3)
    f1 = torch.rand(5, 512, 3, 3)
    logits = model(f0, f1)
    assert logits.shape == (5, 3) and logits.dtype == torch.float32
    half = model(f0.half(), f1.half())
    assert torch.allclose(half, logits, atol=1e-2)
    with pytest.raises(ValueError, match="expected features"):
        model(torch.rand(5, 512, 4, 4), torch.rand(5, 512, 4, 4))


def test_the_layers_are_the_designs():
    model = InverseModel((512, 3, 3))
    assert model.conv1.in_channels == 1024 and model.conv1.kernel_size == (1, 1)
    assert (model.conv2.out_channels, model.conv2.kernel_size) == (256, (3, 3))
    assert (model.conv3.out_channels, model.conv3.kernel_size) == (64, (3, 3))
    assert (model.fc1.in_features, model.fc1.out_features) == (64 * 9, 128)
    assert model.dropout.p == 0.5 and model.fc2.out_features == 3


def test_training_is_deterministic_for_a_seed():
    features, tours = synthetic(tours=6, steps=8)
    config = InverseConfig(steps=5, batch_size=16, seed=3)
    m1, r1 = train_inverse(features, tours, config, progress=False)
    m2, r2 = train_inverse(features, tours, config, progress=False)
    for (k, a), b in zip(m1.state_dict().items(), m2.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert r1["loss_start"] == r2["loss_start"] and r1["confusion"] == r2["confusion"]
    m3, _ = train_inverse(features, tours, InverseConfig(steps=5, batch_size=16, seed=4), False)
    assert not torch.equal(m1.fc2.weight, m3.fc2.weight)


def test_held_out_split_is_by_tour():
    features, tours = synthetic(tours=20, steps=6)
    _, report = train_inverse(features, tours, InverseConfig(steps=1), progress=False)
    assert report["tours"] == {"train": 17, "heldout": 3}
    # Front view only, 5 pairs per tour.
    assert report["pairs"] == {"train": 17 * 5, "heldout": 3 * 5}
    assert sum(report["action_counts"]["train"]) == 85
    assert np.sum(report["confusion"]) == 15
    # Class-balanced: weight_a * count_a is the same for every action present.
    counts, weights = report["action_counts"]["train"], report["class_weights"]
    assert np.allclose([w * c for w, c in zip(weights, counts, strict=True)], 85 / 3)


def test_it_learns_a_recoverable_action_and_predicts_every_view():
    features, tours = synthetic(tours=40, steps=12)  # 440 front pairs
    config = InverseConfig(lr=1e-3, epochs=10, batch_size=16, holdout_fraction=0.25)
    model, report = train_inverse(features, tours, config, progress=False)
    assert report["heldout_accuracy"] > 0.8, report
    assert report["heldout_balanced_accuracy"] > 0.8, report
    assert report["loss_end"] < 0.5 * report["loss_start"]
    assert report["steps"] == 10 * int(np.ceil(report["pairs"]["train"] / 16))
    assert report["train_accuracy"] >= FIT_FLOOR and fit_warning(report) is None

    pseudo = predict_actions(model, features, tours, views=(0, 1, 2))
    assert pseudo.shape == (len(tours.action), 4) and pseudo.dtype == np.int8
    ends = tours.action == -1
    assert (pseudo[ends] == -1).all()
    assert (pseudo[~ends, :3] >= 0).all() and (pseudo[:, 3] == -1).all()
    # Views 1 and 2 never trained; their shifts follow the same rule, so they agree too.
    agree = (pseudo[~ends, :3] == tours.action[~ends, None]).mean()
    assert agree > 0.8


def test_save_load_round_trip(tmp_path):
    features, tours = synthetic(tours=4, steps=5, channels=8)
    config = InverseConfig(steps=2, batch_size=4, views=(0, 2))
    model, report = train_inverse(features, tours, config, progress=False)
    path = save_inverse(tmp_path / "inverse.pt", model, config, report)
    payload = torch.load(path, weights_only=True)
    assert payload["format"] == "vlv-inverse" and payload["format_version"] == 1
    assert payload["feature_shape"] == [8, 3, 3]
    loaded, cfg, rep = load_inverse(path)
    assert cfg == config and rep == report and not loaded.training
    x = torch.rand(3, 8, 3, 3)
    assert torch.equal(loaded(x, x), model.eval()(x, x))
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="vlv-inverse"):
        load_inverse(tmp_path / "other.pt")


def test_a_model_that_did_not_fit_its_pairs_is_warned_about():
    # The fitted model of the test above is not warned about; one step cannot fit.
    features, tours = synthetic(tours=40, steps=12)
    stopped = InverseConfig(lr=1e-3, steps=1, batch_size=16, holdout_fraction=0.25)
    _, early = train_inverse(features, tours, stopped, progress=False)
    warning = fit_warning(early)
    assert early["train_accuracy"] < FIT_FLOOR and warning is not None
    assert f"{early['train_accuracy']:.3f}" in warning and "--inverse-lr" in warning
    assert fit_warning({"train_accuracy": None}) is None
