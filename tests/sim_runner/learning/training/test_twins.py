"""Repainted twins of the tours: made by `tours --world-control paint-swap`, checked to be the
tours step for step, and learned from beside them by `train --twins`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim_runner.learning.labels.pseudo_labels import Transitions
from sim_runner.learning.tours.data import load_tours
from sim_runner.learning.tours.walker import TourConfig, write_tours
from sim_runner.learning.training.twins import (
    check_twin_sets,
    check_twins,
    twin_rows,
    twin_transitions,
)
from sim_runner.nav_env import SimCamera
from tests.sim_runner.learning.tiny_training import train_tiny

SMALL = dict(split="video", houses=1, tours_per_house=2, max_steps=16, world="spare")
CAMERA = SimCamera(width=32, height=32)


def _tours(root: Path, name: str, **changes: object) -> Path:
    config = TourConfig(**{**SMALL, "camera": CAMERA, **changes})
    write_tours(root / name, config, progress=False)
    return root / name


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("twins")
    return {
        "tours": _tours(root, "tours"),
        "twins": _tours(root, "twins", world_control="paint-swap"),
        "twins1": _tours(root, "twins1", world_control="paint-swap", paint_draw=1),
        "other": _tours(root, "other", world_control="paint-swap", seed=1),
    }


def test_twin_rows_map_step_and_view_onto_the_chosen_views() -> None:
    rows = np.array([0 * 4 + 0, 0 * 4 + 2, 5 * 4 + 0, 5 * 4 + 2])  # steps 0 and 5, views 0, 2
    assert twin_rows(rows, 4, (0, 2), 100).tolist() == [100, 101, 110, 111]
    assert twin_rows(np.array([7 * 4]), 4, (0,), 1000).tolist() == [1007]
    with pytest.raises(ValueError, match=r"views \[1\]"):
        twin_rows(np.array([1]), 4, (0, 2), 0)


def test_twin_transitions_keep_the_labels_and_move_the_frames() -> None:
    m = 3
    t = Transitions(
        before=np.array([0, 4, 8]),
        after=np.array([4, 8, 12]),
        action=np.array([0, 1, 2]),
        reward=np.eye(3, 5, dtype=np.float32),
        terminal=np.eye(3, 5, dtype=np.float32),
        next_action=np.array([1, 2, -1]),
        mc_return=np.full((m, 5), 0.5, np.float32),
        stream=np.zeros(m, np.int64),
    )
    twin = twin_transitions(t, 4, (0,), 50)
    assert twin.before.tolist() == [50, 51, 52] and twin.after.tolist() == [51, 52, 53]
    for name in ("action", "reward", "terminal", "next_action", "mc_return", "stream"):
        assert np.array_equal(getattr(twin, name), getattr(t, name)), name


def test_paint_swapped_tours_are_the_tours_step_for_step_in_other_pixels(
    datasets: dict[str, Path],
) -> None:
    tours, twins = load_tours(datasets["tours"]), load_tours(datasets["twins"])
    info = check_twins(tours, twins)
    assert info == {
        "dataset": str(twins.root),
        "world_control": "paint-swap",
        "paint_draw": 0,
        "steps": len(tours),
    }
    a = np.concatenate([rgb for _, rgb in tours.iter_rgb(64)])
    b = np.concatenate([rgb for _, rgb in twins.iter_rgb(64)])
    assert a.shape == b.shape
    assert (a != b).any(axis=-1).mean() > 0.2  # walls and floors are most of a view


def test_twins_must_be_the_same_tours_under_a_world_control(datasets: dict[str, Path]) -> None:
    tours = load_tours(datasets["tours"])
    with pytest.raises(ValueError, match="not drawn under a world control"):
        check_twins(tours, load_tours(datasets["tours"]))
    with pytest.raises(ValueError, match=r"step for step|other steps"):
        check_twins(tours, load_tours(datasets["other"]))


def test_train_learns_from_the_tours_and_their_twins(
    datasets: dict[str, Path], tmp_path: Path
) -> None:
    alone = train_tiny(datasets["tours"], tmp_path / "alone", "--views", "0")
    both = train_tiny(
        datasets["tours"], tmp_path / "both", "--views", "0", "--twins", str(datasets["twins"])
    )
    assert both["training"]["transitions"] == 2 * alone["training"]["transitions"]
    assert [t["world_control"] for t in both["training"]["twins"]] == ["paint-swap"]
    assert both["timings_s"]["features_twins_s"] > 0
    (features,) = (tmp_path / "both" / "work").glob("features-twins-*.npy")
    table = np.load(features, mmap_mode="r")
    assert table.shape[:2] == (len(load_tours(datasets["tours"])), 1)  # the front view only
    sidecar = json.loads(features.with_name(features.name + ".json").read_text())
    assert sidecar["views"] == [0]
    with pytest.raises(SystemExit, match=r"step for step|other steps"):
        train_tiny(datasets["tours"], tmp_path / "bad", "--twins", str(datasets["other"]))
    with pytest.raises(SystemExit, match="--twins"):
        train_tiny(
            datasets["tours"],
            tmp_path / "strong",
            "--twins",
            str(datasets["twins"]),
            "--supervision",
            "strong",
        )


def test_twin_rows_find_each_twin_frame_in_the_training_table() -> None:
    """The table the head learns from: tours (step, every view), videos, then twins (step,
    chosen view); a tour frame's twin row holds that frame's twin features."""
    from sim_runner.learning.training.pipeline import _Inputs

    rng = np.random.default_rng(0)
    tours = rng.normal(size=(6, 4, 2, 1, 1)).astype(np.float16)  # 6 steps, 4 views
    videos = rng.normal(size=(3, 1, 2, 1, 1)).astype(np.float16)
    twins = rng.normal(size=(6, 2, 2, 1, 1)).astype(np.float16)  # views (1, 3)
    second = rng.normal(size=(6, 2, 2, 1, 1)).astype(np.float16)  # another repaint
    inputs = _Inputs(
        None, None, None, "", tours, video_features=videos, twin_features=[twins, second]
    )
    table = inputs.table().numpy()
    assert inputs.twin_offset() == 6 * 4 + 3 and len(table) == 24 + 3 + 12 + 12
    assert inputs.twin_offset(1) == 24 + 3 + 12
    later = twin_rows((np.arange(6) * 4 + 3), 4, (1, 3), inputs.twin_offset(1))
    assert np.array_equal(table[later], second[:, 1])
    steps, views = np.meshgrid(np.arange(6), [1, 3], indexing="ij")
    rows = twin_rows((steps * 4 + views).ravel(), 4, (1, 3), inputs.twin_offset())
    assert np.array_equal(table[rows], twins.reshape(12, 2, 1, 1))
    assert np.array_equal(table[(steps * 4 + views).ravel()], tours[:, [1, 3]].reshape(12, 2, 1, 1))


def test_further_repaints_are_twins_of_their_own(datasets: dict[str, Path]) -> None:
    """tours --paint-draw 1 walks the same steps in a third paint; two sets of one draw are
    refused (the second would teach nothing the first did not)."""
    tours = load_tours(datasets["tours"])
    first, second = load_tours(datasets["twins"]), load_tours(datasets["twins1"])
    infos = check_twin_sets(tours, [first, second])
    assert [i["paint_draw"] for i in infos] == [0, 1]
    a, b = (np.concatenate([rgb for _, rgb in d.iter_rgb(64)]) for d in (first, second))
    assert (a != b).any(axis=-1).mean() > 0.2
    with pytest.raises(ValueError, match="same repaint"):
        check_twin_sets(tours, [first, load_tours(datasets["twins"])])


def test_train_learns_from_every_twin_set(datasets: dict[str, Path], tmp_path: Path) -> None:
    alone = train_tiny(datasets["tours"], tmp_path / "alone", "--views", "0")
    sets = [str(datasets["twins"]), str(datasets["twins1"])]
    three = train_tiny(datasets["tours"], tmp_path / "three", "--views", "0", "--twins", *sets)
    assert three["training"]["transitions"] == 3 * alone["training"]["transitions"]
    assert [t["paint_draw"] for t in three["training"]["twins"]] == [0, 1]
    caches = sorted(p.name for p in (tmp_path / "three" / "work").glob("features-twins*.npy"))
    assert len(caches) == 2 and caches[1].startswith("features-twins1-")
    with pytest.raises(SystemExit, match="same repaint"):
        train_tiny(datasets["tours"], tmp_path / "twice", "--twins", sets[0], sets[0])


def test_the_contact_sheet_shows_each_step_in_each_paint(
    datasets: dict[str, Path], tmp_path: Path
) -> None:
    """benchmarks/twins_sheet.py: one row per step spread over the tours, one column per paint;
    a set that is not the tours' twins is refused."""
    import importlib.util

    import matplotlib.image

    path = Path(__file__).resolve().parents[4] / "benchmarks" / "twins_sheet.py"
    spec = importlib.util.spec_from_file_location("twins_sheet", path)
    assert spec is not None and spec.loader is not None
    sheet = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sheet)
    assert sheet.sheet_steps(100, 5).tolist() == [0, 25, 50, 74, 99]
    assert sheet.sheet_steps(3, 6).tolist() == [0, 1, 2]
    sets = [datasets["tours"], datasets["twins"], datasets["twins1"]]
    out = sheet.draw_sheet(sets, 3, 0, tmp_path / "sheet.png")
    image = matplotlib.image.imread(out)
    assert image.shape[1] > image.shape[0] * 0.8  # three columns of three rows, square cells
    assert sheet.main([str(datasets["tours"]), str(datasets["other"]), "--out", str(out)]) == 2
