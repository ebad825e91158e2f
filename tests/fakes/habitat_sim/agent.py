"""habitat_sim.agent of the test double (see habitat_sim/__init__.py): configuration records."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class ActuationSpec:
    amount: float


@dataclass
class ActionSpec:
    name: str
    actuation: ActuationSpec


@dataclass
class AgentConfiguration:
    height: float = 1.5
    radius: float = 0.1
    sensor_specifications: list[Any] = field(default_factory=list)
    action_space: dict[str, ActionSpec] = field(default_factory=dict)


@dataclass
class AgentState:
    position: Any = None
    rotation: Any = None
