"""Benchmark presets (sim_runner/presets, sim_runner.protocol): habitat-lab's ObjectNav values,
the command line winning over them, what a run records; and eval --detector module:function.

The expected values are habitat-lab's (facebookresearch/habitat-lab, main, May 2026):
habitat-lab/habitat/config/benchmark/nav/objectnav/objectnav_hm3d.yaml and objectnav_mp3d.yaml
(sensors 640 x 480, hfov 79, position [0, 0.88, 0], depth 0.5 to 5.0 m, turn_angle 30,
max_episode_steps 500, agent 0.88 m x 0.18 m, allow_sliding False),
habitat-lab/habitat/config/habitat/task/objectnav.yaml (success_distance 0.1, distance_to
VIEW_POINTS) and default_structured_configs.py (forward_step_size 0.25).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from sim_runner.commands import build_parser
from sim_runner.commands.eval import options
from sim_runner.detector import GroundTruthDetector, ModuleDetector, detector_label
from sim_runner.evaluation import EvalOptions, agent_detector
from sim_runner.nav_env import Observation, SimCamera
from sim_runner.protocol import BENCHMARKS, PRESETS_DIR, PresetError, load_preset
from sim_runner.simulators import SimOptions, SimulatorUnavailable, env_factory

HABITAT_LAB = {
    "sim": "habitat",
    "image_width": 640,
    "image_height": 480,
    "hfov": 79.0,
    "sensor_height": 0.88,
    "min_depth": 0.5,
    "max_depth": 5.0,
    "max_steps": 500,
    "success_distance": 0.1,
    "stop": "policy",
    "episodes": None,
    "scenes_dir": "data/scene_datasets",
}
FIXED = {
    "turn_angle_deg": 30,
    "forward_step_m": 0.25,
    "agent_height_m": 0.88,
    "agent_radius_m": 0.18,
    "allow_sliding": False,
}


def eval_options(*argv: str) -> EvalOptions:
    return options(build_parser().parse_args(["eval", *argv]))


@pytest.mark.parametrize("name", BENCHMARKS)
def test_each_preset_sets_habitat_labs_objectnav_protocol(name: str) -> None:
    o = eval_options("--benchmark", name)
    dataset = name.split("-")[0]
    assert o.sim.sim == "habitat" and o.stop == "policy" and o.max_steps == 500
    assert o.sim.camera == SimCamera(width=640, height=480, hfov_deg=79.0, height_m=0.88)
    assert (o.sim.min_depth, o.sim.max_depth, o.sim.success_distance) == (0.5, 5.0, 0.1)
    assert o.sim.episodes is None  # every episode of the split
    assert o.sim.episodes_file == Path(f"data/datasets/objectnav/{dataset}/v1/val/val.json.gz")
    assert o.sim.scenes_dir == Path("data/scene_datasets")
    # The run's config records every value of the preset, the checked fixed ones too.
    recorded = o.benchmark
    assert recorded["name"] == name and recorded["from_command_line"] == []
    values = {k: v for k, v in recorded["values"].items() if k != "episodes_file"}
    assert values == HABITAT_LAB
    assert recorded["fixed"] == FIXED


def test_options_given_on_the_command_line_win_even_at_their_defaults() -> None:
    o = eval_options(
        "--benchmark", "hm3d-objectnav", "--hfov", "90", "--stop", "oracle",
        "--episodes", "5", "--image-width", "320", "--max-steps", "50",
    )  # fmt: skip
    assert o.sim.hfov == 90.0 and o.stop == "oracle" and o.sim.episodes == 5
    assert o.sim.camera.width == 320 and o.sim.camera.height == 480 and o.max_steps == 50
    assert o.sim.min_depth == 0.5  # what it does not give stays the preset's
    assert o.benchmark["from_command_line"] == [
        "episodes", "hfov", "image_width", "max_steps", "stop",
    ]  # fmt: skip
    assert o.benchmark["values"]["hfov"] == 90.0


def test_without_a_preset_the_embedded_defaults_stand() -> None:
    o = eval_options()
    assert o.benchmark is None and o.sim.sim == "embedded" and o.stop == "oracle"
    assert o.sim.camera == SimCamera() and o.max_steps is None and o.detector is None
    assert (o.sim.min_depth, o.sim.max_depth, o.sim.success_distance) == (None, None, None)


def test_calibrate_takes_the_preset_but_never_stops() -> None:
    from sim_runner.commands.common import benchmark_preset

    args = build_parser().parse_args(["calibrate", "--benchmark", "hm3d-objectnav"])
    recorded = benchmark_preset(args)
    assert recorded["values"]["image_width"] == 640 and args.max_steps == 500


def test_a_preset_the_harness_cannot_follow_is_refused(tmp_path: Path) -> None:
    text = (PRESETS_DIR / "hm3d-objectnav.toml").read_text()
    (tmp_path / "ten-degrees.toml").write_text(
        text.replace("turn_angle_deg = 30", "turn_angle_deg = 10")
    )
    with pytest.raises(PresetError, match="turn_angle_deg = 10"):
        load_preset("ten-degrees", tmp_path)
    (tmp_path / "typo.toml").write_text(text.replace("max_steps", "max_step"))
    with pytest.raises(PresetError, match=r"unknown key task\.max_step"):
        load_preset("typo", tmp_path)
    with pytest.raises(PresetError, match="no benchmark preset"):
        load_preset("gibson-objectnav", tmp_path)


def test_the_embedded_simulator_refuses_habitat_only_camera_options() -> None:
    with pytest.raises(SimulatorUnavailable, match="--image-width/--image-height"):
        env_factory(SimOptions(image_width=64, image_height=48))
    with pytest.raises(SimulatorUnavailable, match="--min-depth"):
        env_factory(SimOptions(min_depth=0.5))


# ---- the detector ------------------------------------------------------------------------------


def boxes(frames: list[np.ndarray]) -> list[list[dict]]:
    """A detector of the test: a couch (COCO's name) in the left half of each frame, a person
    (not a target class) on the right, and a bed as COCO id 65 with a mask of the top row."""
    out = []
    for frame in frames:
        h, w = frame.shape[:2]
        mask = np.zeros((h, w), bool)
        mask[0] = True
        out.append(
            [
                {"category": "couch", "score": 0.9, "bbox": [0, 0, w / 2, h]},
                {"category": "person", "score": 0.99, "bbox": [w / 2, 0, w / 2, h]},
                {"category": 65, "score": np.float32(0.5), "bbox": [0, 0, w, 1], "mask": mask},
            ]
        )
    return out


def frame_with_depth() -> Observation:
    depth = np.full((4, 8), 3.0, np.float32)
    depth[:, :4] = 1.5  # the left half is 1.5 m away
    depth[0] = 2.0  # the top row, 2 m
    empty = np.full((4, 8), -1)
    return Observation(np.zeros((4, 8, 3), np.uint8), depth, empty.astype(np.int16), empty)


def test_a_module_detector_maps_classes_and_takes_distances_from_depth() -> None:
    pytest.importorskip("pycocotools")  # a mask goes through COCO RLE, as videos ingest's
    detector = ModuleDetector(f"{__name__}:boxes")
    found = detector.detect(frame_with_depth(), np.random.default_rng(0))
    assert [(d.category, d.score) for d in found] == [("couch", 0.9), ("bed", 0.5)]
    assert found[0].distance_m == 1.5  # the median depth inside the box
    assert found[1].distance_m == 2.0  # inside the mask
    assert pickle.loads(pickle.dumps(detector)) == detector  # workers get it by name


def test_the_run_says_whether_its_detector_is_privileged() -> None:
    plain = EvalOptions(sim=SimOptions())
    assert isinstance(agent_detector(plain), GroundTruthDetector)
    assert detector_label(agent_detector(plain))["privileged"] is True
    given = eval_options("--detector", f"{__name__}:boxes")
    assert given.detector == f"{__name__}:boxes"
    label = detector_label(agent_detector(given))
    assert label == {"kind": "module", "name": f"{__name__}:boxes", "privileged": False}
