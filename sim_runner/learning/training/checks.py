"""The semantic checks of a freshly trained model, for training's report.

After ``train`` writes its checkpoint it runs the semantic checks on it
(sim_runner.learning.analysis.semantic_checks): views of validation houses where the target is
visible but undetected, the value's change when the target is removed against the other heads'
change, and its change when the walls and floors are painted again. The views come from the
world the tours were made in (the manifest's world and look noise; tours of other simulators
and videos: the classic world, noise-free). The summary goes into report.json under
"semantic_checks", its files (JSON, per-view CSV, plots) into OUT/semantic-checks/. A model of
other classes than the embedded houses' five (a habitat dataset's own) is not checked there.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from client.vocabulary import CATEGORIES
from service.model.checkpoint import read_metadata
from sim_runner.learning.analysis.semantic_checks import CheckSettings, semantic_checks

#: The checks' defaults after training: the views the shipped model's "before" figures used.
AFTER_TRAINING = CheckSettings(points_per_house=24, views_per_house=20)


def check_world(tours: Any) -> tuple[str, float]:
    """(world, look noise) of the embedded houses a tours dataset (or None) was made in."""
    config = {} if tours is None else tours.manifest.get("config", {})
    if config.get("simulator", "embedded") != "embedded" or tours.is_video:
        return "classic", 0.0
    return str(config.get("world", "classic")), float(config.get("look_noise", 0.0))


def checks_after_training(
    checkpoint: Path, tours: Any, houses: int, out: Path, command: str
) -> dict[str, Any]:
    """The semantic checks of checkpoint on the first `houses` val houses of the tours' world:
    the summary (with its verdict and wall time); files in out."""
    classes = read_metadata(checkpoint).classes
    if classes != CATEGORIES:
        why = (
            f"the embedded houses hold {', '.join(CATEGORIES)}; the model has {', '.join(classes)}"
        )
        print(f"semantic checks skipped: {why}")
        return {"verdict": f"skipped: {why}", "skipped": why}
    world, noise = check_world(tours)
    settings = replace(AFTER_TRAINING, houses=houses, look_noise=noise, world=world)
    t0 = time.perf_counter()
    summary = semantic_checks(checkpoint, out, settings, command=command)
    print(
        f"semantic checks ({world} world, {time.perf_counter() - t0:.0f} s): {summary['verdict']}"
    )
    return summary
