"""The high-level policy: the topological graph, its heap of directions, and Policy Stop."""

from service.policy.high_level import (
    Decision,
    PolicyInputError,
    SessionConfig,
    SessionState,
)
from service.policy.state_format import StateFormatUnknown, StateUnreadable
from service.policy.stopping import (
    DEFAULT_STOP_DISTANCES_M,
    STOP_SCORE_THRESHOLD,
    Detection,
    should_stop,
)
from service.policy.topological_graph import (
    METHOD_LAMBDAS,
    ScoreWeights,
    TopologicalGraph,
    sample_goals,
)

__all__ = [
    "DEFAULT_STOP_DISTANCES_M",
    "METHOD_LAMBDAS",
    "STOP_SCORE_THRESHOLD",
    "Decision",
    "Detection",
    "PolicyInputError",
    "ScoreWeights",
    "SessionConfig",
    "SessionState",
    "StateFormatUnknown",
    "StateUnreadable",
    "TopologicalGraph",
    "sample_goals",
    "should_stop",
]
