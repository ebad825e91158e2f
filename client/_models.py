"""Typed results of the client's calls, and how each is read from its JSON answer."""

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


def next_goal_from(data: dict[str, Any]) -> NextGoal:
    """The NextGoal of a JSON answer."""
    return NextGoal(
        action=data["action"],
        goals_xy=np.asarray(data["goals_xy"], dtype=np.float64).reshape(-1, 2),
        node=int(data["node"]),
        direction=int(data["direction"]),
        score=float(data["score"]),
        status=data["status"],
        heap_size=int(data["heap_size"]),
        nodes=int(data["nodes"]),
        timings_ms=dict(data.get("timings_ms", {})),
    )


def value_result_from(data: dict[str, Any]) -> ValueResult:
    """The ValueResult of a JSON answer."""
    return ValueResult(
        classes=tuple(data["classes"]),
        values=np.asarray(data["values"], dtype=np.float32).reshape(-1, len(data["classes"])),
        q_values=np.asarray(data["q_values"], dtype=np.float32),
    )


def plan_result_from(data: dict[str, Any]) -> PlanResult:
    """The PlanResult of a JSON answer."""
    return PlanResult(
        distance_m=float(data["distance_m"]),
        path_xy=np.asarray(data["path_xy"], dtype=np.float64).reshape(-1, 2),
        next_action=data["next_action"],
        planning_ms=float(data["planning_ms"]),
        goal_index=int(data["goal_index"]),
        reached=bool(data["reached"]),
    )


def model_info_from(data: dict[str, Any]) -> ModelInfo:
    """The ModelInfo of a JSON answer."""
    return ModelInfo(
        classes=tuple(data["classes"]),
        actions=tuple(data["actions"]),
        input_size=(int(data["input_size"][0]), int(data["input_size"][1])),
        architecture=data["architecture"],
        checkpoint=data["checkpoint"],
        trained=bool(data["trained"]),
        runtime=data["runtime"],
        metadata=dict(data.get("metadata", {})),
        stop_distances={
            m: {c: float(d) for c, d in per.items()}
            for m, per in data.get("stop_distances", {}).items()
        },
        stop_distances_source=str(data.get("stop_distances_source", "defaults")),
        runtime_selection=data.get("runtime_selection"),
    )
