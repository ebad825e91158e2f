"""Synthetic tours: the dataset's arrays, determinism, the walk, the views and the ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from client.vocabulary import CATEGORIES, FORWARD_STEP_M, MOVE_ACTIONS, TURN_RAD
from service.planning import distance_field, sample_field
from sim_runner.commands import build_parser
from sim_runner.embedded import EmbeddedEnv
from sim_runner.embedded.render import render
from sim_runner.learning.tours.data import VIEWS, load_tours
from sim_runner.learning.tours.walker import (
    VIEW_REACH_M,
    TourConfig,
    generate_tours,
    planning_mask,
    sample_endpoints,
    walk_tour,
)
from sim_runner.nav_env import SimCamera

CAMERA = SimCamera(width=48, height=48)
TINY = {"houses": 2, "tours_per_house": 2, "camera": CAMERA, "seed": 3, "progress": False}


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("noisy")
    generate_tours(out, **TINY)
    return out


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("clean")
    generate_tours(out, random_action_prob=0.0, **TINY)
    return out


@pytest.fixture(scope="module")
def env() -> EmbeddedEnv:
    return EmbeddedEnv(camera=CAMERA, cache_houses=2)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def test_manifest_and_every_array_has_its_shape_and_dtype(noisy: Path) -> None:
    m = json.loads((noisy / "manifest.json").read_text())
    assert m["format"] == "vlv-tours" and m["format_version"] == 1 and m["views"] == VIEWS
    assert m["scenes"] == ["embedded/video/0000", "embedded/video/0001"]
    assert m["camera"] == {"width": 48, "height": 48, "hfov_deg": 90.0, "height_m": 0.88}
    assert m["config"]["random_action_prob"] == 0.2 and m["config"]["tours_per_house"] == 2
    assert m["seed"] == 3 and m["tours"] == 4 and m["wall_s"] > 0
    assert [s["file"] for s in m["shards"]] == ["shard-00000.npz", "shard-00001.npz"]
    assert sum(s["steps"] for s in m["shards"]) == m["steps"]

    tours = load_tours(noisy)
    n = m["steps"]
    assert len(tours) == n
    expected = {
        "tour": ((n,), np.int32),
        "t": ((n,), np.int16),
        "xy": ((n, 2), np.float32),
        "heading": ((n,), np.float32),
        "action": ((n,), np.int8),
        "random_action": ((n,), np.bool_),
        "det_score": ((n, VIEWS, 5), np.float32),
        "visible": ((n, VIEWS, 5), np.float32),
        "geodesic": ((n, 5), np.float32),
        "geodesic_view": ((n, VIEWS, 5), np.float32),
        "scene": ((n,), np.int32),
    }
    for name, (shape, dtype) in expected.items():
        a = getattr(tours, name)
        assert a.shape == shape and a.dtype == dtype, name
    with np.load(noisy / "shard-00000.npz") as z:
        rgb = z["rgb"]
    assert rgb.shape == (m["shards"][0]["steps"], VIEWS, 48, 48, 3) and rgb.dtype == np.uint8
    assert len(np.unique(tours.tour)) == 4
    assert tours.scene.tolist() == [0] * m["shards"][0]["steps"] + [1] * m["shards"][1]["steps"]
    assert ((tours.det_score >= 0) & (tours.det_score <= 1)).all()
    assert ((tours.visible >= 0) & (tours.visible <= 1)).all()


def test_iter_rgb_and_rgb_give_the_frames_in_global_order(noisy: Path) -> None:
    tours = load_tours(noisy)
    chunks = list(tours.iter_rgb(chunk_steps=37))
    assert [s for s, _ in chunks] == list(range(0, len(tours), 37))
    assert all(len(c) == 37 for _, c in chunks[:-1]) and 0 < len(chunks[-1][1]) <= 37
    frames = np.concatenate([c for _, c in chunks])
    assert frames.shape == (len(tours), VIEWS, 48, 48, 3)
    picks = [len(tours) - 1, 0, 40, int(tours.offsets[1])]
    assert np.array_equal(tours.rgb(picks), frames[picks])
    with pytest.raises(IndexError, match=r"step indices must be in \[0, 192\), got \[192\]"):
        tours.rgb([len(tours)])


def test_same_arguments_give_identical_arrays_for_any_workers(noisy: Path, tmp_path: Path) -> None:
    generate_tours(tmp_path, workers=2, **TINY)
    for name in ("shard-00000.npz", "shard-00001.npz"):
        with np.load(noisy / name) as a, np.load(tmp_path / name) as b:
            assert sorted(a.files) == sorted(b.files)
            for key in a.files:
                assert np.array_equal(a[key], b[key]), (name, key)
    other = tmp_path / "other-seed"
    generate_tours(other, **{**TINY, "houses": 1, "seed": 4})
    with np.load(noisy / "shard-00000.npz") as a, np.load(other / "shard-00000.npz") as b:
        assert a["xy"].shape != b["xy"].shape or not np.array_equal(a["xy"], b["xy"])


def test_tours_are_time_ordered_and_steps_follow_their_actions(noisy: Path) -> None:
    tours = load_tours(noisy)
    ends = tours.action == -1
    # A tour's steps are consecutive, t counts from 0, and only its last step has no action.
    for tid in np.unique(tours.tour):
        rows = np.flatnonzero(tours.tour == tid)
        assert np.array_equal(rows, np.arange(rows[0], rows[-1] + 1))
        assert tours.t[rows].tolist() == list(range(len(rows)))
        assert ends[rows].tolist() == [False] * (len(rows) - 1) + [True]
    assert not tours.random_action[ends].any()
    assert set(np.unique(tours.action[~ends]).tolist()) <= {0, 1, 2}

    n = np.flatnonzero(~ends)
    a = tours.action[n]
    moved = np.linalg.norm(tours.xy[n + 1] - tours.xy[n], axis=1)
    turned = _wrap(tours.heading[n + 1].astype(np.float64) - tours.heading[n])
    forward, left, right = a == 0, a == 1, a == 2
    assert (moved[forward] <= FORWARD_STEP_M + 1e-5).all()
    assert np.median(moved[forward]) > 0.9 * FORWARD_STEP_M  # most moves are not blocked
    assert np.abs(turned[forward]).max() < 1e-5
    assert moved[left | right].max() < 1e-6
    assert np.allclose(turned[left], TURN_RAD, atol=1e-5)
    assert np.allclose(turned[right], -TURN_RAD, atol=1e-5)


def test_noise_free_tours_reach_their_goal_along_a_near_shortest_path(
    clean: Path, env: EmbeddedEnv
) -> None:
    tours = load_tours(clean)
    assert not tours.random_action.any()
    assert tours.manifest["reached"] == tours.manifest["tours"] == 4
    max_steps = tours.manifest["config"]["max_steps"]
    for tid in np.unique(tours.tour):
        rows = np.flatnonzero(tours.tour == tid)
        assert len(rows) < max_steps  # so it ended at its goal
        env.load(tours.manifest["scenes"][tours.scene[rows[0]]])
        xy = tours.xy[rows].astype(np.float64)
        ox, oy = env.house.origin_xy
        res = env.resolution_m
        to_end = distance_field(
            env.navigable_mask(), np.array([[(xy[-1, 1] - oy) / res, (xy[-1, 0] - ox) / res]]), res
        )
        shortest = sample_field(to_end, ((xy[0, 1] - oy) / res, (xy[0, 0] - ox) / res))
        travelled = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
        assert shortest > 2.0
        assert 0.97 * shortest < travelled < 1.25 * shortest


def test_a_walk_ends_within_the_goal_radius(env: EmbeddedEnv) -> None:
    config = TourConfig(camera=CAMERA, random_action_prob=0.0)
    env.load("embedded/video/0002")
    mask = planning_mask(env)
    rng = np.random.default_rng(5)
    start, goal, field = sample_endpoints(env, mask, rng, config)
    assert config.min_dist_m <= sample_field(field, _rc(env, start)) <= config.max_dist_m
    walk = walk_tour(env, mask, start, field, rng, config)
    assert walk.reached and len(walk.action) < config.max_steps
    assert all(obs.rgb_made for obs in walk.frames)  # kept frames hold images, not recipes
    end = tuple(walk.xy[-1].astype(np.float64))
    assert math.dist(end, goal) <= config.goal_radius_m + 0.05
    assert env.geodesic_distance(start, "bed") == pytest.approx(
        env.geodesic_distance(tuple(walk.xy[0].astype(np.float64)), "bed"), abs=1e-3
    )


def _rc(env: EmbeddedEnv, xy: tuple[float, float]) -> tuple[float, float]:
    ox, oy = env.house.origin_xy
    return (xy[1] - oy) / env.resolution_m, (xy[0] - ox) / env.resolution_m


def test_views_detections_visibility_and_geodesics_match_the_simulator(
    noisy: Path, env: EmbeddedEnv
) -> None:
    tours = load_tours(noisy)
    # Steps spread over both houses; enough that some views show targets.
    picks = np.linspace(0, len(tours) - 1, 12).astype(int)
    frames = tours.rgb(picks)
    seen = 0
    for k, n in enumerate(picks):
        env.load(tours.manifest["scenes"][tours.scene[n]])
        x, y, h = float(tours.xy[n, 0]), float(tours.xy[n, 1]), float(tours.heading[n])
        for v in range(VIEWS):
            obs = render(env.house, x, y, h + v * math.pi / 2, CAMERA)
            # float32 poses: a pixel on an edge may flip, nothing more.
            assert (frames[k, v] == obs.rgb).all(axis=-1).mean() > 0.97, (n, v)
            present = np.array([(obs.semantic == c).any() for c in range(len(CATEGORIES))])
            fraction = np.array([(obs.semantic == c).mean() for c in range(len(CATEGORIES))])
            assert np.array_equal(tours.visible[n, v] > 0, present), (n, v)
            assert np.allclose(tours.visible[n, v], fraction, atol=0.03)
            assert (tours.det_score[n, v][~present] == 0).all()
            assert (tours.det_score[n, v][fraction > 0.08] > 0).all()  # scores ~0.98 +- 0.05
            seen += int(present.any())
        for c, name in enumerate(CATEGORIES):
            assert tours.geodesic[n, c] == pytest.approx(env.geodesic_distance((x, y), name), 1e-4)
        # A view's value distance goes through a point at most VIEW_REACH_M away.
        finite = np.isfinite(tours.geodesic[n])
        assert np.array_equal(np.isfinite(tours.geodesic_view[n]), np.tile(finite, (VIEWS, 1)))
        g, gv = tours.geodesic[n][finite], tours.geodesic_view[n][:, finite]
        assert (gv >= g - 0.1).all() and (gv <= g + 2 * VIEW_REACH_M + 0.1).all()
    assert seen > 0


def test_geodesic_view_reaches_as_far_as_the_disk_goes(noisy: Path, env: EmbeddedEnv) -> None:
    tours = load_tours(noisy)
    n = int(np.argmax(np.isfinite(tours.geodesic).sum(axis=1)))
    env.load(tours.manifest["scenes"][tours.scene[n]])
    x, y, h = float(tours.xy[n, 0]), float(tours.xy[n, 1]), float(tours.heading[n])
    c = int(np.flatnonzero(np.isfinite(tours.geodesic[n]))[0])
    for v in range(VIEWS):
        angle = h + v * math.pi / 2
        # Brute force: the farthest 1 cm sample along the view that the disk reaches in a line.
        samples = np.arange(0, int(VIEW_REACH_M * 100) + 1) / 100
        rc = np.array(
            [_rc(env, (x + d * math.cos(angle), y + d * math.sin(angle))) for d in samples]
        )
        free = env._current().disk_free(rc)
        reach = samples[len(free) - 1 if free.all() else int(np.argmin(free)) - 1]
        p = (x + reach * math.cos(angle), y + reach * math.sin(angle))
        expected = reach + env.geodesic_distance(p, CATEGORIES[c])
        assert tours.geodesic_view[n, v, c] == pytest.approx(expected, abs=0.03), v


def test_random_action_share_is_near_the_probability() -> None:
    # Tiny frames: only the walk matters here.
    small = EmbeddedEnv(camera=SimCamera(width=8, height=8), cache_houses=1)
    config = TourConfig(camera=small.camera, random_action_prob=0.3, max_steps=60)
    small.load("embedded/video/0003")
    mask = planning_mask(small)
    rng = np.random.default_rng(11)
    randoms, random_actions = [], []
    for _ in range(40):
        start, _, field = sample_endpoints(small, mask, rng, config)
        walk = walk_tour(small, mask, start, field, rng, config)
        acted = walk.action >= 0
        randoms.append(walk.random_action[acted])
        random_actions.append(walk.action[acted][walk.random_action[acted]])
    share = np.concatenate(randoms)
    assert len(share) > 1800
    sigma = math.sqrt(0.3 * 0.7 / len(share))
    assert abs(share.mean() - 0.3) < 3 * sigma
    counts = np.bincount(np.concatenate(random_actions), minlength=len(MOVE_ACTIONS))
    assert counts.min() > 0.2 * counts.sum()  # the random one is uniform over the 3


def test_load_tours_rejects_what_is_not_a_v1_tours_dataset(noisy: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no manifest"):
        load_tours(tmp_path)
    manifest = json.loads((noisy / "manifest.json").read_text())
    for change, message in (({"format": "vlv-episodes"}, "format"), ({"format_version": 2}, "2")):
        (tmp_path / "manifest.json").write_text(json.dumps({**manifest, **change}))
        with pytest.raises(ValueError, match=message):
            load_tours(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="missing"):
        load_tours(tmp_path)  # the shards are elsewhere


def test_the_tours_command_writes_a_dataset_and_summarises_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = build_parser().parse_args(
        [
            *("tours", "--out", str(tmp_path), "--houses", "1", "--tours-per-house", "1"),
            *("--resolution", "16", "--max-steps", "6", "--split", "train"),
        ]
    )
    assert args.func(args) == 0
    tours = load_tours(tmp_path)
    assert tours.manifest["split"] == "train" and tours.manifest["config"]["max_steps"] == 6
    assert tours.manifest["scenes"] == ["embedded/train/0000"] and len(tours) <= 6
    out = capsys.readouterr().out
    assert "1 houses, 1 tours" in out and "frames/s" in out


def test_the_command_writes_what_generate_tours_writes_with_its_options(tmp_path: Path) -> None:
    """The command hands its options over as a TourConfig (write_tours): the same dataset, to
    the array and the recorded config, as generate_tours called with those options."""
    args = build_parser().parse_args(
        [
            *("tours", "--out", str(tmp_path / "cli"), "--houses", "1", "--split", "train"),
            *("--tours-per-house", "2", "--resolution", "16", "--max-steps", "8", "--seed", "5"),
            *("--min-dist", "1.5", "--max-dist", "6", "--random-action-prob", "0.4"),
            *("--look-noise", "0.5"),
        ]
    )
    assert args.func(args) == 0
    direct = generate_tours(
        tmp_path / "direct",
        split="train",
        houses=1,
        tours_per_house=2,
        min_dist_m=1.5,
        max_dist_m=6.0,
        max_steps=8,
        random_action_prob=0.4,
        camera=SimCamera(width=16, height=16),
        seed=5,
        progress=False,
        look_noise=0.5,
    )
    cli = load_tours(tmp_path / "cli")
    assert cli.manifest["config"] == direct["config"]
    assert cli.manifest["config"]["look_noise"] == 0.5 and cli.manifest["seed"] == 5
    again = load_tours(tmp_path / "direct")
    for name in ("tour", "action", "xy", "random_action", "visible"):
        np.testing.assert_array_equal(getattr(cli, name), getattr(again, name))
    with pytest.raises(ValueError, match="random_action_prob"):
        generate_tours(tmp_path / "bad", random_action_prob=1.5, progress=False)
