"""Typed results of the client's calls."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ValueResult:
    """Scores of N images: values (N, C) = max over actions of q_values (N, C, A)."""

    classes: tuple[str, ...]
    values: np.ndarray
    q_values: np.ndarray

    def for_class(self, category: str) -> np.ndarray:
        """(N,) values of one category."""
        return self.values[:, self.classes.index(category)]


@dataclass(frozen=True)
class PlanResult:
    """A planned path: distance (m), waypoints (N, 2) world metres, next action (or None)."""

    distance_m: float
    path_xy: np.ndarray
    next_action: str | None
    planning_ms: float
    goal_index: int
    reached: bool


@dataclass(frozen=True)
class NextGoal:
    """The high-level policy's answer: "goal" with goals_xy (K, 2), "stop" or "exhausted"."""

    action: str
    goals_xy: np.ndarray
    node: int
    direction: int
    score: float
    status: str
    heap_size: int
    nodes: int
    timings_ms: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ModelInfo:
    """What the server serves (GET /v1/model)."""

    classes: tuple[str, ...]
    actions: tuple[str, ...]
    input_size: tuple[int, int]
    architecture: str
    checkpoint: str
    trained: bool
    runtime: str
    metadata: dict[str, Any] = field(default_factory=dict)
    #: Policy Stop's calibrated stop distances (method -> category -> metres) sessions get
    #: unless they set stop_distance_m, and the file they come from ("defaults" if none).
    stop_distances: dict[str, dict[str, float]] = field(default_factory=dict)
    stop_distances_source: str = "defaults"
    #: With VLV_RUNTIME=auto: the runtime chosen, why, and every candidate's images/s and
    #: agreement with fp32 (None where the server was told which runtime to use).
    runtime_selection: dict[str, Any] | None = None
