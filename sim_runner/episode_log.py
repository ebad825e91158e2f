"""What one running episode leaves behind: its actions, path, goals, reasoning locations and the
wall time of each stage; its record (``EpisodeRecord``) is made from them at the end.

The controller (``sim_runner.agent.EpisodeController``) decides and acts; this log only keeps
account, so the record's fields are defined in one place.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from sim_runner.episodes import Episode
from sim_runner.metrics import EpisodeRecord, difficulty, path_length, spl


def _timings() -> dict[str, float]:
    return defaultdict(float)


@dataclass
class EpisodeLog:
    """The account of one episode as it runs.

    actions: every action taken (scan turns included); path: the agent's position before the
    first action and after each; goals: the short-term goals pursued; reasoning: one entry per
    semantic-reasoning location (after its scan); timings: seconds per stage, summed.
    """

    episode: Episode
    method: str
    stop: str
    actions: list[str] = field(default_factory=list)
    path: list[tuple[float, float]] = field(default_factory=list)
    goals: list[tuple[float, float]] = field(default_factory=list)
    reasoning: list[dict] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=_timings)

    def add_time(self, stage: str, since: float) -> None:
        """Add the wall time from ``since`` (a ``time.perf_counter()`` reading) to ``stage``."""
        self.timings[stage] += time.perf_counter() - since

    def travelled_m(self) -> float:
        """The length of the path so far (metres)."""
        return path_length(np.asarray(self.path))

    def note_reasoning(self, distance_m: float, detections: list[list[float]]) -> None:
        """A semantic-reasoning location, after its scan: the step, the distance travelled and
        to the goal, and the target's detections as [score, distance_m]."""
        self.reasoning.append(
            {
                "step": len(self.actions),
                "travelled_m": self.travelled_m(),
                "distance_m": distance_m,
                "detections": detections,
            }
        )

    def record(
        self,
        cause: str | None,
        shortest_m: float,
        final_distance_m: float,
        *,
        travelled_m: float | None = None,
        goal_distance_m: float | None = None,
    ) -> EpisodeRecord:
        """The episode's record; cause None is a success, else why it failed. shortest_m: the
        shortest path length success is judged against (the simulator's rule). travelled_m:
        p of SPL where the simulator measures it (habitat-lab's 3-D steps; default the 2-D
        path's length); goal_distance_m: the start's distance to the goal as the simulator
        measured it at reset (default the episode's; the difficulty bin follows it)."""
        e = self.episode
        success = cause is None
        travelled = self.travelled_m() if travelled_m is None else float(travelled_m)
        goal = e.shortest_m if goal_distance_m is None else float(goal_distance_m)
        return EpisodeRecord(
            episode_id=e.episode_id,
            scene_id=e.scene_id,
            category=e.category,
            method=self.method,
            stop=self.stop,
            start=e.start,
            shortest_m=shortest_m,
            difficulty=e.difficulty if goal_distance_m is None else difficulty(goal),
            success=success,
            spl=spl(success, shortest_m, travelled),
            travelled_m=travelled,
            steps=len(self.actions),
            final_distance_m=final_distance_m,
            outcome="success" if success else "failure",
            failure_cause=cause,
            actions=list(self.actions),
            path_xy=[(float(x), float(y)) for x, y in self.path],
            goals_xy=list(self.goals),
            timings_s=dict(self.timings),
            reasoning=self.reasoning,
            goal_distance_m=goal,
        )
