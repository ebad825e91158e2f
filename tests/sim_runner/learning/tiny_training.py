"""A tiny training run for tests of what `train` does with a trunk file: two 16-step tours of one
house at 32 px, and `train` on them for a few steps with the true actions and rewards."""

from __future__ import annotations

from pathlib import Path

from sim_runner.commands import build_parser
from sim_runner.learning.tours.walker import generate_tours
from sim_runner.nav_env import SimCamera


def tiny_tours(root: Path) -> Path:
    """Write the tours under root; their folder."""
    small = {"houses": 1, "tours_per_house": 2, "max_steps": 16, "progress": False}
    generate_tours(root / "video", split="video", camera=SimCamera(width=32, height=32), **small)
    return root / "video"


def train_tiny(tours: Path, out: Path, *extra: str) -> dict:
    """`train` on tours into out for 20 steps (extra options win: `--steps 30`); its report."""
    from sim_runner.commands.train import train_options
    from sim_runner.learning.training.pipeline import train

    argv = ["train", "--tours", str(tours), "--out", str(out), "--input-size", "32"]
    argv += ["--bn-images", "32", "--true-actions", "--true-rewards", "--steps", "20"]
    argv += ["--log-every", "10", "--threads", "1", "--semantic-checks", "0", *extra]
    return train(train_options(build_parser().parse_args(argv)))
