"""Value maps on the first E_test house: tiny grid (1 m), 4 directions, 32x32 camera."""

from __future__ import annotations

import argparse
import csv
import json
import math

import numpy as np
import pytest

from service.inference.runtimes.torch_cpu import TorchRuntime
from service.model import preprocess, save_checkpoint, untrained_model
from sim_runner.commands import build_parser
from sim_runner.commands.value_map import DEFAULT_SCENE
from sim_runner.embedded import EmbeddedEnv
from sim_runner.embedded.render import render
from sim_runner.learning.analysis.value_map import (
    ValueMap,
    read_value_map,
    render_value_map,
    spearman,
    value_map,
    value_maps,
    write_value_map,
)
from sim_runner.nav_env import SimCamera

CATS = ("bed", "toilet")


@pytest.fixture(scope="module")
def env() -> EmbeddedEnv:
    return EmbeddedEnv(camera=SimCamera(width=32, height=32))


@pytest.fixture(scope="module")
def runtime() -> TorchRuntime:
    return TorchRuntime(*untrained_model((32, 32)))


@pytest.fixture(scope="module")
def maps(env, runtime) -> dict[str, ValueMap]:
    return value_maps(
        env, runtime, CATS, scene_id=DEFAULT_SCENE, spacing_m=1.0, directions=4, progress=False
    )


def direct_values(env, runtime, points_xy, directions, category) -> np.ndarray:
    """(P, D) values by hand: render each view, preprocess, predict, max over actions."""
    m = runtime.metadata
    k = m.classes.index(category)
    out = np.empty((len(points_xy), directions))
    for p, (x, y) in enumerate(points_xy):
        views = [
            render(env.house, x, y, 2 * math.pi * d / directions, env.camera).rgb
            for d in range(directions)
        ]
        q = runtime.predict(preprocess(views, m.input_size, m.mean, m.std))  # (D, 5, 3)
        out[p] = q[:, k, :].max(axis=1)
    return out


def test_points_are_navigable_and_on_the_grid(env, maps):
    vm = maps["bed"]
    env.load(DEFAULT_SCENE)
    nav, house = env.navigable_mask(), env.house
    assert vm.spacing_m == pytest.approx(1.0)
    assert vm.points_xy.shape == (len(vm.values), 2) and len(vm.values) > 30
    cells = np.array([house.world_to_cell(x, y) for x, y in vm.points_xy])
    assert nav[cells[:, 0], cells[:, 1]].all()
    # Lattice: every pairwise offset is a whole number of spacings, no point twice.
    offsets = (vm.points_xy - vm.points_xy[0]) / vm.spacing_m
    np.testing.assert_allclose(offsets, np.round(offsets), atol=1e-9)
    assert len(np.unique(np.round(offsets), axis=0)) == len(offsets)
    # Every navigable lattice cell is a point: the lattice rows/cols are those of the points.
    step = round(vm.spacing_m / house.resolution_m)
    full_rows = np.arange(cells[:, 0].min() % step, nav.shape[0], step)
    full_cols = np.arange(cells[:, 1].min() % step, nav.shape[1], step)
    assert nav[np.ix_(full_rows, full_cols)].sum() == len(vm.values)
    assert all(m.points_xy is vm.points_xy for m in maps.values())  # one set of views


def test_values_equal_direct_predictions_max(env, runtime, maps):
    vm = maps["toilet"]
    pick = np.linspace(0, len(vm.values) - 1, 6).round().astype(int)
    expected = direct_values(env, runtime, vm.points_xy[pick], 4, "toilet")
    assert vm.per_direction.shape == (len(vm.values), 4)
    np.testing.assert_allclose(vm.per_direction[pick], expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vm.values[pick], expected.max(axis=1), rtol=1e-5, atol=1e-6)
    # The directions differ (else max vs mean would not be tested at all).
    assert np.ptp(vm.per_direction, axis=1).max() > 1e-4


def test_values_equal_direct_predictions_mean(env, runtime):
    vm = value_map(
        env,
        runtime,
        "chair",
        scene_id=DEFAULT_SCENE,
        spacing_m=3.0,
        directions=3,
        reduce="mean",
        batch_size=4,  # one point per forward pass
        progress=False,
    )
    expected = direct_values(env, runtime, vm.points_xy, 3, "chair")
    np.testing.assert_allclose(vm.per_direction, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(vm.values, expected.mean(axis=1), rtol=1e-5, atol=1e-6)
    assert vm.reduce == "mean" and vm.directions == 3
    assert not np.allclose(vm.values, expected.max(axis=1))


def test_ground_truth_is_gamma_power_of_geodesic(env, maps):
    env.load(DEFAULT_SCENE)
    for category, vm in maps.items():
        field = env.geodesic_field(category)
        cells = np.array([env.house.world_to_cell(x, y) for x, y in vm.points_xy])
        d = field[cells[:, 0], cells[:, 1]]
        np.testing.assert_array_equal(vm.geodesic_m, d)
        np.testing.assert_allclose(vm.gt_values, 0.99 ** (d / 0.25), rtol=1e-12)
        # Points are cell centres, where the env's own distance query gives the same metres.
        some = vm.points_xy[:: max(1, len(vm.values) // 5)]
        mine = vm.geodesic_m[:: max(1, len(vm.values) // 5)]
        np.testing.assert_allclose([env.geodesic_distance(tuple(p), category) for p in some], mine)
        assert np.isfinite(d).all() and (vm.gt_values > 0).all() and (vm.gt_values <= 1).all()
        assert vm.spearman == pytest.approx(spearman(vm.values, vm.gt_values))


def test_spearman_hand_cases():
    assert spearman([1, 2, 3, 4], [2, 4, 9, 100]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [5, 1, 0, -3]) == pytest.approx(-1.0)
    # No ties: 1 - 6 sum(d^2) / (n (n^2 - 1)) with d = (-2, 1, -1, 2, 0): 1 - 60 / 120.
    assert spearman([10, 20, 30, 40, 50], [3, 1, 4, 2, 5]) == pytest.approx(0.5)
    # Ties: ranks (1, 2.5, 2.5, 4) vs (1, 2, 3, 4): 4.5 / sqrt(4.5 * 5).
    assert spearman([1, 2, 2, 3], [1, 2, 3, 4]) == pytest.approx(4.5 / math.sqrt(22.5))
    assert spearman([0.3, 0.3, 0.3, 0.1], [1, 1, 2, 0]) == pytest.approx(
        # ranks (3, 3, 3, 1) vs (2.5, 2.5, 4, 1)
        np.corrcoef([3, 3, 3, 1], [2.5, 2.5, 4, 1])[0, 1]
    )
    assert math.isnan(spearman([1, 1, 1], [1, 2, 3]))
    assert math.isnan(spearman([1.0], [2.0]))
    with pytest.raises(ValueError, match="one length"):
        spearman([1, 2], [1, 2, 3])


def test_spearman_matches_rank_definition_with_ties():
    # Average rank by definition: 1 + (# smaller) + (# equal others) / 2; then Pearson.
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 6, 200), rng.integers(0, 4, 200) + rng.integers(0, 6, 200)

    def ranks(x):
        return np.array([1 + (x < v).sum() + ((x == v).sum() - 1) / 2 for v in x])

    assert spearman(a, b) == pytest.approx(np.corrcoef(ranks(a), ranks(b))[0, 1], abs=1e-12)


def test_files_round_trip(env, maps, tmp_path):
    vm = maps["bed"]
    paths = write_value_map(vm, tmp_path, {"note": "test"})
    png = render_value_map(
        vm, env.top_down_map(), env.house.target_objects(), tmp_path / "bed.png", "untrained"
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = read_value_map(paths["json"])
    for name in ("points_xy", "values", "per_direction", "geodesic_m", "gt_values"):
        np.testing.assert_array_equal(getattr(back, name), getattr(vm, name))
    assert (back.scene_id, back.category, back.reduce) == (DEFAULT_SCENE, "bed", "max")
    assert back.spacing_m == vm.spacing_m and back.spearman == vm.spearman
    assert json.loads(paths["json"].read_text())["config"] == {"note": "test"}
    with paths["csv"].open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(vm.values)
    assert float(rows[0]["gt_value"]) == pytest.approx(vm.gt_values[0], rel=1e-5)
    assert float(rows[-1]["value_dir3"]) == pytest.approx(vm.per_direction[-1, 3], rel=1e-5)


def test_json_keeps_inf_and_nan_as_null(maps):
    vm = maps["bed"]
    odd = ValueMap(**{**vm.__dict__, "geodesic_m": np.full(len(vm.values), np.inf)})
    odd = ValueMap(**{**odd.__dict__, "spearman": math.nan})
    text = json.dumps(odd.to_dict(), allow_nan=False)  # strict JSON: would raise on inf/nan
    back = ValueMap.from_dict(json.loads(text))
    assert np.isinf(back.geodesic_m).all() and math.isnan(back.spearman)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"category": "sofa"}, "unknown category 'sofa'"),
        ({"spacing_m": 0.0}, "spacing must be > 0"),
        ({"spacing_m": -1.0}, "spacing must be > 0"),
        ({"directions": 0}, "directions must be >= 1"),
        ({"reduce": "median"}, "unknown reduce 'median'"),
    ],
)
def test_bad_arguments(env, runtime, kwargs, message):
    args = {"category": "bed", "scene_id": DEFAULT_SCENE, "progress": False, **kwargs}
    with pytest.raises(ValueError, match=message):
        value_map(env, runtime, **args)


def cli(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(["value-map", *argv])


def test_cli_writes_files_and_table(tmp_path, capsys):
    out = tmp_path / "run"
    small = ["--spacing", "3", "--directions", "2", "--resolution", "32", "--out", str(out)]
    # Not the shipped model: a tiny untrained one.
    untrained = ["--untrained", "--untrained-input-size", "32"]
    args = cli(["--split", "test", "--house-index", "0", "--category", "bed", *untrained, *small])
    assert args.func(args) == 0
    printed = capsys.readouterr()
    assert "untrained" in printed.err
    assert "bed" in printed.out and "spearman" in printed.out
    assert sorted(p.name for p in out.iterdir()) == ["bed.csv", "bed.json", "bed.png"]
    saved = json.loads((out / "bed.json").read_text())
    assert saved["scene_id"] == DEFAULT_SCENE and saved["directions"] == 2
    assert saved["config"]["trained"] is False and saved["config"]["input_size"] == [32, 32]
    assert f"{read_value_map(out / 'bed.json').spearman:+.3f}" in printed.out

    # An explicit checkpoint is what gets loaded (its input size, its path in the config).
    ckpt = save_checkpoint(tmp_path / "q.pt", *untrained_model((64, 64), seed=1))
    args = cli(["--checkpoint", str(ckpt), "--category", "toilet", *small])
    assert args.func(args) == 0
    saved = json.loads((out / "toilet.json").read_text())
    assert saved["config"]["checkpoint"] == str(ckpt) and saved["config"]["input_size"] == [64, 64]


def test_cli_bad_scene_arguments(capsys):
    args = cli(["--house-index", "3"])
    assert args.func(args) == 2
    assert "--house-index needs --split" in capsys.readouterr().err
    args = cli(["--split", "test", "--house-index", "999"])
    assert args.func(args) == 2
    assert "out of range" in capsys.readouterr().err
