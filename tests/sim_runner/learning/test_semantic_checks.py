"""The semantic checks (sim_runner.learning.analysis.semantic_checks).

Synthetic values with known answers: one whose heads read only their own class's pixels (each
target class painted a pure colour nothing else has) sees the object and no paint; one that
reads the mean colour of the image sees paint and no object. The counterfactual view has no
pixel of the removed object; the command writes its files from the shipped model.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from service.policy.topological_graph import ScoreWeights
from sim_runner.commands import main
from sim_runner.detector import GroundTruthDetector
from sim_runner.embedded import EmbeddedEnv, House, generate_house
from sim_runner.embedded.house import split_seeds
from sim_runner.embedded.render import render
from sim_runner.learning.analysis.semantic_checks import (
    DETECTION_THRESHOLD,
    CheckSettings,
    find_views,
    measure,
    run_checks,
    summarise,
    undetected_share,
    variant_houses,
    verdict,
)
from sim_runner.nav_env import SimCamera

CAM = SimCamera(width=96, height=96)
#: One pure colour per class: each has a zero channel no wall, floor or other furniture has.
PURE = {
    "bed": (1.0, 0.0, 1.0),
    "chair": (0.0, 1.0, 1.0),
    "couch": (1.0, 1.0, 0.0),
    "dining_table": (1.0, 0.0, 0.0),
    "toilet": (0.0, 1.0, 0.0),
}


def pure_house(seed: int) -> House:
    """A generated house with every target object in its class's PURE colour."""
    house = generate_house(seed)
    objects = [
        dataclasses.replace(o, rgb=PURE[o.category], accent_rgb=PURE[o.category])
        if o.category
        else o
        for o in house.objects
    ]
    return dataclasses.replace(house, objects=objects, render_cache=None, version=1)


def pixels_of(images) -> np.ndarray:
    """(B, classes): share of each image's pixels in each class's PURE colour pattern."""
    out = []
    for image in images:
        z = image == 0
        lit = ~z
        masks = [
            z[..., 1] & lit[..., 0] & lit[..., 2],
            z[..., 0] & lit[..., 1] & lit[..., 2],
            z[..., 2] & lit[..., 0] & lit[..., 1],
            z[..., 1] & z[..., 2] & lit[..., 0],
            z[..., 0] & z[..., 2] & lit[..., 1],
        ]
        out.append([m.mean() for m in masks])
    return np.array(out)


def object_reader(images) -> np.ndarray:
    """Each head: 10 x its own class's share of the image."""
    return 10.0 * pixels_of(images)


def contents_reader(images) -> np.ndarray:
    """Each head: 10 x the share of the image in the other classes' colours (the room's
    contents, as far as this test can tell them from the image)."""
    shares = pixels_of(images)
    return 10.0 * (shares.sum(axis=1, keepdims=True) - shares)


def paint_reader(images) -> np.ndarray:
    """Every head: the image's mean brightness (0-1)."""
    mean = np.array([image.mean() / 255.0 for image in images])
    return np.repeat(mean[:, None], len(CATEGORIES), axis=1)


@pytest.fixture(scope="module")
def views_and_houses():
    env = EmbeddedEnv(camera=CAM)
    rng = np.random.default_rng(0)
    out = []
    for i, seed in enumerate(split_seeds("val", 3)):
        house = pure_house(seed)
        views = find_views(env, f"embedded/val/{i:04d}", house, rng, points=6, max_views=12)
        out.append((house, views))
    assert sum(len(v) for _, v in out) >= 6
    return out


def checks(views_and_houses, value_fn):
    views = [v for _, vs in views_and_houses for v in vs]
    values = np.concatenate([measure(h, vs, value_fn, CAM) for h, vs in views_and_houses])
    return views, values, summarise(views, values, resamples=500)


def test_undetected_views_are_seen_but_not_detected(views_and_houses) -> None:
    assert ScoreWeights().detection_threshold == DETECTION_THRESHOLD  # the server's
    share = undetected_share()
    d = GroundTruthDetector()
    assert 1.0 - math.exp(-share / d.scale) == pytest.approx(0.5 - 2 * d.noise)
    for house, views in views_and_houses:
        for v in views:
            obs = render(house, v.x, v.y, v.heading_rad, CAM)
            counts = [(obs.instance == i).mean() for i in v.object_ids]
            assert max(counts) == pytest.approx(v.share) and 0.003 <= v.share < share
            # Every instance of the class in view is listed.
            shown = set(np.unique(obs.instance[obs.semantic == CATEGORIES.index(v.category)]))
            assert shown == set(v.object_ids)


def test_the_counterfactual_view_has_no_pixel_of_the_object(views_and_houses) -> None:
    for house, views in views_and_houses:
        for v, (with_, without, *_) in zip(views, variant_houses(house, views), strict=True):
            a = render(with_, v.x, v.y, v.heading_rad, CAM)
            b = render(without, v.x, v.y, v.heading_rad, CAM)
            assert np.isin(a.instance, v.object_ids).any()
            assert not np.isin(b.instance, v.object_ids).any()
            # Nor of any object of its class (one it hid would show otherwise).
            assert (b.semantic != CATEGORIES.index(v.category)).all()


def test_a_value_reading_the_target_sees_the_object_not_the_paint(views_and_houses) -> None:
    views, values, summary = checks(views_and_houses, object_reader)
    overall = summary["overall"]
    assert overall["object_target"]["lo"] > 0 and overall["object_specific"]["lo"] > 0
    assert overall["paint_target"]["mean"] == 0.0  # paint changes no object's pixels
    assert "reads the object" in verdict(overall)
    assert "class-specific part is" not in verdict(overall)  # no paint effect to compare with
    # Without its object the target head reads nothing: the class's pixels are all gone.
    heads = [CATEGORIES.index(v.category) for v in views]
    assert (values[np.arange(len(views)), 1, heads] == 0).all()
    assert (values[np.arange(len(views)), 0, heads] >= 10 * 0.003).all()


def test_a_value_reading_paint_sees_the_paint_not_the_object(views_and_houses) -> None:
    _, _, summary = checks(views_and_houses, paint_reader)
    overall = summary["overall"]
    assert overall["paint_target"]["lo"] > 0.005
    assert overall["object_specific"]["mean"] == pytest.approx(0.0, abs=1e-12)
    assert verdict(overall).endswith("the value reads paint")
    assert "(the class-specific part is 0% of it)" in verdict(overall)


def test_the_spread_figures_do_not_change_with_a_heads_scale(views_and_houses) -> None:
    """A model whose heads read the same things on other scales (one head x 40, another
    offset) has other raw effects and the same effects in units of each head's spread."""
    views, values, summary = checks(views_and_houses, object_reader)
    scale = np.array([40.0, 1.0, 0.2, 3.0, 1.0])
    rescaled = summarise(views, values * scale + np.array([0, 0.5, 0, 0, 0]), resamples=500)
    for name in ("object_specific_sd", "paint_target_sd"):
        assert rescaled["overall"][name]["mean"] == pytest.approx(
            summary["overall"][name]["mean"], abs=1e-9
        )
    raw, same = summary["overall"]["object_specific"], rescaled["overall"]["object_specific"]
    assert abs(raw["mean"] - same["mean"]) > 1e-3  # the raw effect does move with the scale
    assert summary["overall"]["object_specific_sd"]["lo"] > 0  # and it still sees the object
    assert "in each head's spread over these views: class-specific +" in verdict(summary["overall"])
    # The paint reader's heads move with the paint by a whole spread's share, not by nothing.
    _, _, paint = checks(views_and_houses, paint_reader)
    assert paint["overall"]["paint_target_sd"]["lo"] > 0.05
    assert paint["overall"]["object_specific_sd"]["mean"] == pytest.approx(0.0, abs=1e-9)


def test_a_value_reading_the_rooms_contents_drops_when_they_go(views_and_houses) -> None:
    views, values, summary = checks(views_and_houses, contents_reader)
    heads = np.array([CATEGORIES.index(v.category) for v in views])
    rows = np.arange(len(views))
    # Stripped to its class, a view shows no other class: the reader reads 0 there, so the
    # contents effect of each view is its value as it is.
    assert (values[rows, 3, heads] == 0).all() and (values[rows, 0, heads] > 0).any()
    overall = summary["overall"]
    assert overall["contents_target"]["mean"] == pytest.approx(values[rows, 0, heads].mean())
    assert overall["contents_target"]["lo"] > 0
    # Removing the target cannot lower its own head (it reads the others' colours; what the
    # target hid may show instead).
    assert (values[rows, 0, heads] <= values[rows, 1, heads]).all()
    assert "; contents effect +" in verdict(overall)
    # The object reader is not moved by the contents (taking them away can only unhide it).
    _, _, by_object = checks(views_and_houses, object_reader)
    assert by_object["overall"]["contents_target"]["mean"] <= 0.0


def test_the_stripped_view_shows_the_target_and_nothing_else(views_and_houses) -> None:
    for house, views in views_and_houses:
        for v, (*_, bare) in zip(views, variant_houses(house, views), strict=True):
            b = render(bare, v.x, v.y, v.heading_rad, CAM)
            shown = set(np.unique(b.instance[b.instance >= 0]).tolist())
            assert set(v.object_ids) <= shown  # the target is still there...
            category = {o.id: o.category for o in house.objects}
            assert {category[i] for i in shown} == {v.category}  # ...and only its class


def test_the_checks_refuse_test_houses_and_take_houses_of_no_split() -> None:
    with pytest.raises(ValueError, match="never 'test'"):
        run_checks(object_reader, CheckSettings(split="test"))
    with pytest.raises(ValueError, match="never 'seeds:2000000:2'"):  # the test houses by seed
        run_checks(object_reader, CheckSettings(split="seeds:2000000:2"))
    settings = CheckSettings(split="seeds:5000000:1", points_per_house=6, resamples=100)
    views, values, _ = run_checks(object_reader, settings)
    assert views and {v.scene_id for v in views} == {"embedded/seed/5000000"}
    assert len(values) == len(views)


def test_the_command_writes_its_files_from_the_shipped_model(tmp_path: Path) -> None:
    out = tmp_path / "checks"
    args = ["semantic-checks", "--houses", "2", "--points-per-house", "3", "--resolution", "64"]
    assert main([*args, "--resamples", "200", "--out", str(out)]) == 0
    summary = json.loads((out / "semantic-checks.json").read_text())
    assert summary["trained"] and summary["settings"]["houses"] == 2
    assert summary["command"].startswith("python -m sim_runner semantic-checks --split val")
    with (out / "views.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["overall"]["views"] > 0
    assert {r["category"] for r in rows} <= set(CATEGORIES)
    assert (out / "effects.png").stat().st_size > 0 and (out / "contact-sheet.png").exists()


def test_perception_checks_read_the_trunks_own_kind_head(tmp_path: Path) -> None:
    """--perception STATE: a view's value for a class is the largest sigmoid of that class's
    kind logit over the trunk's cells; the command runs on a train-trunk state and refuses a
    file that is none, and refuses a checkpoint beside it."""
    import torch

    from service.model.preprocess import preprocess
    from sim_runner.embedded.looks import KINDS
    from sim_runner.learning.analysis.semantic_checks import perception_value_fn
    from sim_runner.learning.perception.model import seeded_net

    net = seeded_net(len(KINDS), depth_head=True, seed=3).eval()
    state = tmp_path / "state.pt"
    torch.save({"net": net.state_dict(), "epoch": 0}, state)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in range(3)]
    got = perception_value_fn(state, input_size=64)(images)
    with torch.no_grad():
        logits, _ = net(torch.from_numpy(preprocess(images, (64, 64))))
    for j, c in enumerate(CATEGORIES):
        want = torch.sigmoid(logits[:, KINDS.index(c)]).amax(dim=(1, 2)).numpy()
        np.testing.assert_allclose(got[:, j], want, rtol=1e-5)
    assert got.shape == (3, len(CATEGORIES)) and np.ptp(got) > 0
    out = tmp_path / "checks"
    args = ["semantic-checks", "--houses", "1", "--points-per-house", "3", "--resolution", "64"]
    args += ["--perception", str(state), "--input-size", "64", "--resamples", "100"]
    assert main([*args, "--out", str(out)]) == 0
    summary = json.loads((out / "semantic-checks.json").read_text())
    assert "kind head" in summary["checkpoint"] and "--perception" in summary["command"]
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match=r"not a train-trunk state\.pt"):
        perception_value_fn(tmp_path / "other.pt")
    assert main(["semantic-checks", "--perception", str(state), "--checkpoint", "x.pt"]) == 2


def test_the_checks_run_in_the_contents_world(tmp_path: Path) -> None:
    """--world contents: the views come from the contents world's houses (their furniture is
    drawn in the house's materials, not the classic kinds' colours), and the paint variant
    repaints walls and floors."""
    out = tmp_path / "checks"
    args = ["semantic-checks", "--houses", "2", "--points-per-house", "3", "--resolution", "64"]
    assert main([*args, "--world", "contents", "--resamples", "200", "--out", str(out)]) == 0
    summary = json.loads((out / "semantic-checks.json").read_text())
    assert summary["settings"]["world"] == "contents" and "--world contents" in summary["command"]
    settings = CheckSettings(houses=2, points_per_house=3, resolution=64, world="contents")
    views, _, by_paint = run_checks(paint_reader, settings)
    assert len(views) == summary["overall"]["views"] > 0
    assert by_paint["overall"]["paint_target"]["lo"] > 0.005  # the repaint moves the paint
    house = generate_house(EmbeddedEnv.scene_seed(views[0].scene_id), world="contents")
    assert house.world == "contents"
    first = variant_houses(house, views[:1])[0]
    assert [r.look for r in first[2].rooms] != [r.look for r in house.rooms]


def test_look_noise_in_the_contents_world_is_one_line(capsys: pytest.CaptureFixture) -> None:
    assert main(["semantic-checks", "--world", "contents", "--look-noise", "1"]) == 2
    assert capsys.readouterr().err.strip() == "error: look_noise applies to the classic world only"
