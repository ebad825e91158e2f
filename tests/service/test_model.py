"""The network: Q-network shapes, torchvision compatibility, checkpoints, preprocessing (the
runtimes that run it: tests/service/inference/test_runtimes.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from client.vocabulary import MOVE_ACTIONS
from service.model import (
    CLASSES,
    IMAGENET_MEAN,
    IMAGENET_STD,
    CheckpointError,
    ModelMetadata,
    QNetwork,
    ResNet18,
    TrunkStateDictError,
    load_checkpoint,
    preprocess,
    save_checkpoint,
    untrained_model,
    values,
)
from tests.service.qnet_helpers import SMALL, q_of, random_batch, with_running_stats


def _seeded(seed: int, factory):
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return factory()


# --- the Q-network ------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(96, 96), (128, 128), (224, 224), (96, 160), (65, 97)])
def test_q_shape_for_input_sizes(size):
    model = QNetwork(size).eval()
    q = q_of(model, random_batch(2, size))
    assert q.shape == (2, len(CLASSES), len(MOVE_ACTIONS)) == (2, 5, 3)
    assert q.dtype == torch.float32
    assert torch.isfinite(q).all()


@pytest.mark.parametrize(
    "size", [(1, 1), (31, 31), (32, 32), (33, 33), (64, 64), (95, 129), (127, 200), (224, 224)]
)
def test_feature_size_matches_a_dry_run_of_the_trunk(size):
    model = QNetwork(size).eval()
    with torch.no_grad():
        feats = model.trunk(torch.zeros(1, 3, *size))
    assert feats.shape[1] == 512
    assert tuple(feats.shape[2:]) == model.feature_size
    # Every stride-2 stage rounds up, which composes to ceil(size / 32).
    assert model.feature_size == (-(-size[0] // 32), -(-size[1] // 32))
    assert model.fc1.in_features == 64 * feats.shape[2] * feats.shape[3]


def test_wrong_input_size_is_a_clear_error():
    model = QNetwork(SMALL).eval()
    with pytest.raises(ValueError, match=r"expected images of size \(64, 64\)"):
        q_of(model, random_batch(1, (96, 96)))


def test_values_are_the_max_over_actions():
    q = q_of(QNetwork(SMALL), random_batch(3))
    v = QNetwork.values(q)
    assert v.shape == (3, 5)
    assert torch.equal(v, q.max(dim=-1).values)
    # The numpy form is what the server applies to runtime outputs.
    qn = np.array([[[0.25, 0.5, -1.0]] * 5, [[-3.0, -2.0, -2.5]] * 5], np.float32)
    np.testing.assert_array_equal(values(qn), [[0.5] * 5, [-2.0] * 5])


def test_constants():
    assert CLASSES == ("bed", "chair", "couch", "dining_table", "toilet")
    assert MOVE_ACTIONS == ("move_forward", "turn_left", "turn_right")
    assert IMAGENET_MEAN == (0.485, 0.456, 0.406)
    assert IMAGENET_STD == (0.229, 0.224, 0.225)


# --- torchvision compatibility ------------------------------------------------------------------

# Names and shapes as torchvision.models.resnet18().state_dict() has them (written out by hand,
# not derived from our code, so a renamed module here fails).
TORCHVISION_KEYS = {
    "conv1.weight": (64, 3, 7, 7),
    "bn1.weight": (64,),
    "bn1.bias": (64,),
    "bn1.running_mean": (64,),
    "bn1.running_var": (64,),
    "bn1.num_batches_tracked": (),
    "layer1.0.conv1.weight": (64, 64, 3, 3),
    "layer1.1.bn2.running_var": (64,),
    "layer2.0.conv1.weight": (128, 64, 3, 3),
    "layer2.0.downsample.0.weight": (128, 64, 1, 1),
    "layer2.0.downsample.1.weight": (128,),
    "layer2.0.downsample.1.running_mean": (128,),
    "layer3.0.downsample.0.weight": (256, 128, 1, 1),
    "layer3.1.conv2.weight": (256, 256, 3, 3),
    "layer4.0.downsample.0.weight": (512, 256, 1, 1),
    "layer4.1.bn2.num_batches_tracked": (),
    "fc.weight": (1000, 512),
    "fc.bias": (1000,),
}


def test_resnet18_state_dict_has_torchvision_names_and_shapes():
    sd = ResNet18().state_dict()
    assert len(sd) == 122  # 62 parameters + 20 BatchNorms x 3 buffers
    for key, shape in TORCHVISION_KEYS.items():
        assert key in sd, key
        assert tuple(sd[key].shape) == shape, key
    # Only the first block of layers 2-4 projects its shortcut.
    assert not any(k.startswith(("layer1.0.downsample", "layer2.1.downsample")) for k in sd)
    assert sum(p.numel() for p in ResNet18().parameters()) == 11_689_512  # torchvision's count


def test_trunk_names_are_torchvision_names_without_fc():
    full = set(ResNet18().state_dict())
    trunk = set(QNetwork(SMALL).trunk.state_dict())
    assert trunk == {k for k in full if not k.startswith("fc.")}
    assert len(trunk) == 120


def test_full_resnet18_loads_strictly_and_classifies():
    source = _seeded(1, ResNet18).eval()
    other = ResNet18()
    other.load_state_dict(source.state_dict(), strict=True)
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        logits = other.eval()(x)
        assert logits.shape == (2, 1000)
        # Every weight and statistic came across: the copy classifies exactly as its source,
        # not as a network of its own initialisation.
        assert torch.equal(logits, source(x))
        assert not torch.allclose(logits, _seeded(2, ResNet18).eval()(x))


def test_load_torchvision_trunk_changes_outputs_and_copies_weights():
    model = QNetwork(SMALL).eval()
    x = random_batch(2)
    before = q_of(model, x)
    donor = _seeded(123, ResNet18).state_dict()
    model.load_torchvision_trunk(donor)
    for key, value in model.trunk.state_dict().items():
        assert torch.equal(value, donor[key]), key
    assert not torch.allclose(q_of(model, x), before)


@pytest.mark.parametrize("variant", ["module_prefix", "no_fc", "no_num_batches_tracked"])
def test_load_torchvision_trunk_accepts_common_variants(variant):
    donor = _seeded(7, ResNet18).state_dict()
    if variant == "module_prefix":  # saved from nn.DataParallel
        sd = {f"module.{k}": v for k, v in donor.items()}
    elif variant == "no_fc":
        sd = {k: v for k, v in donor.items() if not k.startswith("fc.")}
    else:  # torchvision's published weights predate the counters
        sd = {k: v for k, v in donor.items() if not k.endswith("num_batches_tracked")}
    model = QNetwork(SMALL)
    model.load_torchvision_trunk(sd)
    assert torch.equal(model.trunk.conv1.weight, donor["conv1.weight"])
    assert torch.equal(model.trunk.layer4[1].bn2.running_var, donor["layer4.1.bn2.running_var"])


def test_load_torchvision_trunk_rejects_bad_state_dicts():
    model = QNetwork(SMALL)
    good = ResNet18().state_dict()
    original = model.trunk.conv1.weight.clone()

    missing = {k: v for k, v in good.items() if k != "layer3.1.conv2.weight"}
    with pytest.raises(TrunkStateDictError, match=r"1 missing key\(s\): layer3\.1\.conv2\.weight"):
        model.load_torchvision_trunk(missing)

    unexpected = {**good, "layer5.0.conv1.weight": torch.zeros(1)}
    with pytest.raises(TrunkStateDictError, match=r"unexpected key\(s\): layer5\.0\.conv1\.weight"):
        model.load_torchvision_trunk(unexpected)

    grey = {**good, "conv1.weight": torch.zeros(64, 1, 7, 7)}
    with pytest.raises(
        TrunkStateDictError, match=r"conv1\.weight: expected \(64, 3, 7, 7\), got \(64, 1, 7, 7\)"
    ):
        model.load_torchvision_trunk(grey)

    resnet34_like = {**good, "layer1.2.conv1.weight": torch.zeros(64, 64, 3, 3)}
    with pytest.raises(TrunkStateDictError, match="unexpected"):
        model.load_torchvision_trunk(resnet34_like)

    with pytest.raises(TrunkStateDictError, match="must be tensors"):
        model.load_torchvision_trunk({**good, "conv1.weight": [[0.0]]})

    with pytest.raises(TrunkStateDictError, match="100 missing"):
        model.load_torchvision_trunk(
            QNetwork(SMALL).state_dict()
        )  # trunk.* names, not torchvision's

    assert isinstance(TrunkStateDictError("x"), ValueError)
    assert torch.equal(model.trunk.conv1.weight, original)  # failed loads change nothing


# --- checkpoints --------------------------------------------------------------------------------


def _metadata(**overrides) -> ModelMetadata:
    base = dict(
        input_size=SMALL,
        trained=True,
        training={"data": "tours-v1", "steps": 300, "seed": 3, "commit": "abc123", "wall_s": 1.5},
    )
    return ModelMetadata(**{**base, **overrides})


def test_checkpoint_round_trip_preserves_outputs_and_metadata(tmp_path):
    model = with_running_stats(_seeded(5, lambda: QNetwork(SMALL)))
    metadata = _metadata()
    path = save_checkpoint(tmp_path / "sub" / "q.pt", model, metadata)
    loaded, loaded_meta = load_checkpoint(path)

    assert loaded_meta == metadata
    assert loaded_meta.input_size == (64, 64) and isinstance(loaded_meta.input_size, tuple)
    assert not loaded.training
    x = random_batch(3)
    assert torch.equal(q_of(loaded, x), q_of(model, x))
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key

    raw = torch.load(path, weights_only=True, map_location="cpu")
    assert raw["format"] == "vlv-qnet" and raw["format_version"] == 1
    assert raw["metadata"]["architecture"] == "qnet-resnet18"
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temp file left behind


def test_metadata_dict_round_trip_is_json():
    import json

    metadata = _metadata()
    data = json.loads(json.dumps(metadata.to_dict()))
    assert data["input_size"] == [64, 64]
    assert data["classes"] == list(CLASSES)
    assert ModelMetadata.from_dict(data) == metadata
    assert ModelMetadata.from_dict({**data, "added_in_a_later_writer": 1}) == metadata
    # An older writer's metadata names no classes: it held the five.
    older = ModelMetadata.from_dict({k: v for k, v in data.items() if k != "classes"})
    assert older.classes == CLASSES == ("bed", "chair", "couch", "dining_table", "toilet")
    with pytest.raises(CheckpointError, match="lacks actions"):
        ModelMetadata.from_dict({k: v for k, v in data.items() if k != "actions"})
    with pytest.raises(CheckpointError, match="JSON-able"):
        ModelMetadata(training={"bad": object()})
    with pytest.raises(CheckpointError, match="input_size"):
        ModelMetadata(input_size=(64,))


def _write(path, payload) -> None:
    torch.save(payload, path)


def test_load_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")

    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00not a checkpoint at all" * 10)
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_checkpoint(garbage)

    bare = tmp_path / "bare.pt"
    _write(bare, QNetwork(SMALL).state_dict())  # weights without the envelope
    with pytest.raises(CheckpointError, match="not a vlv-qnet checkpoint"):
        load_checkpoint(bare)

    good = tmp_path / "good.pt"
    model = QNetwork(SMALL)
    save_checkpoint(good, model, _metadata())
    payload = torch.load(good, weights_only=True)

    future = tmp_path / "future.pt"
    _write(future, {**payload, "format_version": 2})
    with pytest.raises(CheckpointError, match="format_version 2; this build reads 1"):
        load_checkpoint(future)

    # The metadata's classes name the weights' rows: six names for five rows do not fit, and
    # a network saved with metadata naming other classes than its own is refused.
    six = tmp_path / "six.pt"
    meta = {**payload["metadata"], "classes": [*CLASSES, "plant"]}
    _write(six, {**payload, "metadata": meta})
    with pytest.raises(CheckpointError, match=r"weights do not fit.*fc3\.weight"):
        load_checkpoint(six)
    reordered = _metadata(classes=("chair", "bed", "couch", "dining_table", "toilet"))
    with pytest.raises(CheckpointError, match=r"classes .* disagree"):
        save_checkpoint(tmp_path / "reordered.pt", model, reordered)

    actions = tmp_path / "actions.pt"
    _write(actions, {**payload, "metadata": {**payload["metadata"], "actions": ["stop"]}})
    with pytest.raises(CheckpointError, match=r"actions .* disagree"):
        load_checkpoint(actions)

    arch = tmp_path / "arch.pt"
    _write(arch, {**payload, "metadata": {**payload["metadata"], "architecture": "qnet-vit"}})
    with pytest.raises(CheckpointError, match="architecture 'qnet-vit'"):
        load_checkpoint(arch)

    resized = tmp_path / "resized.pt"  # the 64x64 net's fc1 cannot serve 128x128 inputs
    _write(resized, {**payload, "metadata": {**payload["metadata"], "input_size": [128, 128]}})
    with pytest.raises(CheckpointError, match=r"weights do not fit.*size mismatch for fc1\.weight"):
        load_checkpoint(resized)

    with pytest.raises(CheckpointError, match="input_size"):
        save_checkpoint(tmp_path / "x.pt", model, _metadata(input_size=(96, 96)))
    assert issubclass(CheckpointError, ValueError)


def test_untrained_model_is_deterministic_and_says_so():
    state = torch.random.get_rng_state()
    a, meta = untrained_model(SMALL, seed=0)
    b, _ = untrained_model(SMALL, seed=0)
    c, _ = untrained_model(SMALL, seed=1)
    assert torch.equal(torch.random.get_rng_state(), state)  # global RNG untouched
    assert meta.trained is False
    assert meta.input_size == SMALL and meta.classes == CLASSES and meta.actions == MOVE_ACTIONS
    assert meta.architecture == "qnet-resnet18"
    assert not a.training
    x = random_batch(2)
    assert torch.equal(q_of(a, x), q_of(b, x))
    assert not torch.allclose(q_of(a, x), q_of(c, x))
    assert untrained_model()[1].input_size == (128, 128)


# --- preprocessing ------------------------------------------------------------------------------


def test_preprocess_shape_dtype_and_normalisation():
    mean_colour = np.round(np.array(IMAGENET_MEAN) * 255).astype(np.uint8)
    images = [
        np.broadcast_to(mean_colour, (48, 80, 3)).copy(),
        np.full((100, 100, 3), 255, np.uint8),
        np.zeros((20, 30, 3), np.uint8),
    ]
    out = preprocess(images, (32, 40), IMAGENET_MEAN, IMAGENET_STD)
    assert out.shape == (3, 3, 32, 40) and out.dtype == np.float32 and out.flags.c_contiguous
    # Rounding the mean to a uint8 costs at most 0.5 / 255 / std ~ 0.009.
    assert np.abs(out[0]).max() < 0.01
    mean, std = np.array(IMAGENET_MEAN), np.array(IMAGENET_STD)
    np.testing.assert_allclose(
        out[1], np.broadcast_to(((1 - mean) / std)[:, None, None], (3, 32, 40)), atol=1e-5
    )
    np.testing.assert_allclose(out[2, :, 0, 0], -mean / std, atol=1e-5)


def test_preprocess_keeps_channel_order_and_layout_of_non_square_images():
    image = np.zeros((60, 200, 3), np.uint8)
    image[:, :100, 0] = 255  # left half red
    image[:, 100:, 2] = 255  # right half blue
    image[:30, :, 1] = 255  # top half has green
    out = preprocess([image], (24, 48), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert out.shape == (1, 3, 24, 48)
    red, green, blue = out[0]
    assert red[:, :20].min() == 1.0 and red[:, 28:].max() == 0.0
    assert blue[:, 28:].min() == 1.0 and blue[:, :20].max() == 0.0
    assert green[:10].min() == 1.0 and green[14:].max() == 0.0


def test_preprocess_interpolation_area_when_shrinking_linear_when_enlarging():
    rng = np.random.default_rng(0)
    # Of the inputs' aspect ratios, so that no crop comes first (test_preprocess_centre_crop...).
    big = rng.integers(0, 256, (90, 120, 3), np.uint8)
    small = rng.integers(0, 256, (8, 10, 3), np.uint8)
    ident = ((0.0, 0.0, 0.0), (1 / 255, 1 / 255, 1 / 255))  # output = raw pixel values
    shrunk = preprocess([big], (30, 40), *ident)[0].transpose(1, 2, 0)
    grown = preprocess([small], (40, 50), *ident)[0].transpose(1, 2, 0)
    area = cv2.resize(big, (40, 30), interpolation=cv2.INTER_AREA)
    linear = cv2.resize(small, (50, 40), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(shrunk, area, atol=1e-4)
    np.testing.assert_allclose(grown, linear, atol=1e-4)
    same = preprocess([big], (90, 120), *ident)[0].transpose(1, 2, 0)
    np.testing.assert_allclose(same, big, atol=1e-4)  # no resampling at the native size


def test_preprocess_centre_crops_an_image_of_another_aspect_ratio_before_resizing():
    # A 640 x 480 camera's frame for a square input: its centre 480 x 480 is what is scored,
    # not the frame squashed (which would make every object a third narrower).
    frame = np.zeros((480, 640, 3), np.uint8)
    frame[:, :80] = (255, 0, 0)  # the 80 columns each side the crop leaves out
    frame[:, 560:] = (0, 0, 255)
    frame[:, 80:560] = (0, 255, 0)
    frame[:240, 300:340] = (255, 255, 255)  # a post in the top half of the centre
    ident = ((0.0, 0.0, 0.0), (1 / 255, 1 / 255, 1 / 255))
    out = preprocess([frame], (96, 96), *ident)[0].transpose(1, 2, 0)
    centre = cv2.resize(frame[:, 80:560], (96, 96), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(out, centre, atol=1e-4)
    assert out[..., 0].max() == 255 and out[:, :5, 0].max() == 0  # no red edge: cropped
    # The post keeps its shape: 40 of 480 columns -> 8 of 96.
    assert int((out[10, :, 2] == 255).sum()) == 8
    # A tall image loses its top and bottom, as much of each.
    tall = np.zeros((100, 50, 3), np.uint8)
    tall[25:75] = 200
    out = preprocess([tall], (10, 10), *ident)[0]
    assert np.all(out == 200)
    # Square frames for a square input are untouched (the embedded simulator's).
    square = np.random.default_rng(1).integers(0, 256, (128, 128, 3), np.uint8)
    np.testing.assert_allclose(
        preprocess([square], (96, 96), *ident)[0].transpose(1, 2, 0),
        cv2.resize(square, (96, 96), interpolation=cv2.INTER_AREA),
        atol=1e-4,
    )


def test_preprocess_accepts_views_and_rejects_bad_images():
    image = np.random.default_rng(1).integers(0, 256, (64, 64, 3), np.uint8)
    flipped = image[:, ::-1]  # a negative-stride view
    out = preprocess([flipped], SMALL, (0.0,) * 3, (1 / 255,) * 3)
    np.testing.assert_allclose(out[0].transpose(1, 2, 0), flipped, atol=1e-4)
    assert preprocess([], SMALL).shape == (0, 3, 64, 64)
    with pytest.raises(ValueError, match="image 1: expected a uint8"):
        preprocess([image, image.astype(np.float32)], SMALL)
    with pytest.raises(ValueError, match=r"image 0: expected shape \(H, W, 3\)"):
        preprocess([image[..., 0]], SMALL)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        preprocess([np.zeros((8, 8, 4), np.uint8)], SMALL)
