"""Policy Stop's stop distances (the seed's d_c: metres of a detection's depth under which the
agent stops) per method and category: calibrated ones, or the defaults.

``python -m sim_runner calibrate`` writes a calibration as JSON, ``{method: {category:
metres}}``; the shipped default model carries its own (``service/model/default/
stop_distances.json``). The server serves the calibration named by ``VLV_STOP_DISTANCES``, else
the ``stop_distances.json`` beside the served checkpoint, else the defaults; a session that
sets ``stop_distance_m`` itself keeps it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from client.vocabulary import CATEGORIES
from service.policy.stopping import DEFAULT_STOP_DISTANCES_M

#: The file a calibration has beside its checkpoint.
CALIBRATION_FILE = "stop_distances.json"
#: A stop distance a robot can mean (metres).
MAX_STOP_DISTANCE_M = 10.0


@dataclass(frozen=True)
class StopDistances:
    """The calibrated stop distances (method -> category -> metres) and where they came from."""

    table: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = "defaults"

    def for_session(self, method: str, category: str) -> float:
        """The calibrated distance of (method, category), else the category's default."""
        calibrated = self.table.get(method, {}).get(category)
        return calibrated if calibrated is not None else DEFAULT_STOP_DISTANCES_M.get(category, 1.0)


def read_stop_distances(path: Path, categories: Sequence[str] = CATEGORIES) -> StopDistances:
    """A calibration file of some of categories (the served model's classes); ValueError naming
    the file and what is wrong with it."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"stop distances {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"stop distances {path}: expected {{method: {{category: metres}}}}")
    table: dict[str, dict[str, float]] = {}
    for method, per_category in data.items():
        if not isinstance(per_category, dict):
            raise ValueError(f"stop distances {path}: {method!r} is not an object of categories")
        for category, metres in per_category.items():
            if category not in categories:
                raise ValueError(
                    f"stop distances {path}: unknown category {category!r} under {method!r}"
                )
            ok = isinstance(metres, (int, float)) and not isinstance(metres, bool)
            if not ok or not (math.isfinite(metres) and 0 < metres <= MAX_STOP_DISTANCE_M):
                raise ValueError(
                    f"stop distances {path}: {method}/{category} must be metres in "
                    f"(0, {MAX_STOP_DISTANCE_M:g}], got {metres!r}"
                )
            table.setdefault(str(method), {})[category] = float(metres)
    return StopDistances(table, str(path))


def served_stop_distances(
    checkpoint: Path | None,
    override: Path | None = None,
    categories: Sequence[str] = CATEGORIES,
) -> StopDistances:
    """override if given; else the calibration beside checkpoint if there is one; else the
    defaults (also for an untrained network: checkpoint None). categories: the served model's
    classes, the only ones a calibration may name."""
    if override is not None:
        return read_stop_distances(override, categories)
    if checkpoint is not None:
        beside = Path(checkpoint).parent / CALIBRATION_FILE
        if beside.is_file():
            return read_stop_distances(beside, categories)
    return StopDistances()
