"""Tune the Policy Stop distance d_c per category (seed S1.3) by replaying recorded searches.

Calibration episodes run with no stopping at all (``stop="none"``); every semantic-reasoning
step records the target's detections (score, median depth) and the agent's true geodesic
distance. Policy Stop with a given d_c would have stopped at the first step with a detection
scoring above tau and closer than d_c, and succeeded if the agent was then within the
simulator's success distance (1 m in the embedded one): that replay is exact, since stopping
only cuts the same trajectory short. For each category the d_c with the best mean SPL wins
(the smallest on ties).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from client.vocabulary import STOP_SCORE_THRESHOLD
from sim_runner.metrics import EpisodeRecord, spl

#: The embedded simulator's success distance (its ``success.distance_m``).
SUCCESS_DISTANCE_M = 1.0
CANDIDATES_M = tuple(np.round(np.arange(0.3, 3.01, 0.05), 2).tolist())


def replay(
    record: EpisodeRecord,
    d_c: float,
    tau: float = STOP_SCORE_THRESHOLD,
    success_distance_m: float = SUCCESS_DISTANCE_M,
) -> tuple[bool, float]:
    """(success, SPL) the episode would have had under Policy Stop with d_c.

    success_distance_m: the simulator's success distance (``env.success.distance_m``).
    """
    for step in record.reasoning:
        if any(s > tau and d is not None and d < d_c for s, d in step["detections"]):
            success = step["distance_m"] < success_distance_m
            return success, spl(success, record.shortest_m, step["travelled_m"])
    return False, 0.0


def calibrate(
    records: Sequence[EpisodeRecord],
    candidates: Sequence[float] = CANDIDATES_M,
    tau: float = STOP_SCORE_THRESHOLD,
    success_distance_m: float = SUCCESS_DISTANCE_M,
) -> dict[str, dict[str, float]]:
    """Per category: the best d_c and its mean SPL and success rate over the records."""
    out: dict[str, dict[str, float]] = {}
    for category in sorted({r.category for r in records}):
        group = [r for r in records if r.category == category]
        best = None
        for d_c in candidates:
            outcomes = [replay(r, d_c, tau, success_distance_m) for r in group]
            mean_spl = float(np.mean([s for _, s in outcomes]))
            if best is None or mean_spl > best["spl"] + 1e-12:
                success = float(np.mean([ok for ok, _ in outcomes]))
                best = {"d_c": float(d_c), "spl": mean_spl, "success": success, "n": len(group)}
        assert best is not None
        out[category] = best
    return out
