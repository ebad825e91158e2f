"""The situations a server checks its runtimes' decisions on, recorded from val episodes.

A server started with ``VLV_RUNTIME=auto`` accepts a faster runtime only if it makes the same
decisions as fp32 (service.inference.runtimes.decisions): the goal it picks, situation by
situation, replaying recorded episodes. This module records them: it runs episodes as
``eval`` does (the agent, Oracle Stop, a spawned server on the default or given model) with a
client that keeps every ``next_goal`` call it makes and the config of every session it opens.

    python -m sim_runner runtime-situations --split val --episodes 16 --max-calls 5 \\
        --out service/model/default/runtime-situations.npz
"""

from __future__ import annotations

import contextlib
import dataclasses
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from client import Client
from client.detections import Detection
from client.grid import OccupancyGrid
from service.inference.runtimes.decisions import (
    Call,
    RecordedEpisode,
    Situations,
    config_from_record,
)
from sim_runner.agent import AgentConfig
from sim_runner.episodes import Episode
from sim_runner.launcher import spawn_server
from sim_runner.nav_env import NavEnv
from sim_runner.runner import EpisodeRunner


class Enough(Exception):
    """A session has made max_calls calls: the episode need not go on."""


class RecordingClient(Client):
    """A Client that keeps what a robot sends: each session's config (as the server made it)
    and each next_goal call, in order; panoramas as (12, h, w, 3) uint8. With max_calls, the
    call after a session's max_calls-th raises Enough instead of being sent."""

    def __init__(self, *args: Any, max_calls: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.max_calls = max_calls
        self.configs: dict[str, dict[str, Any]] = {}
        self.calls: dict[str, list[tuple[Call, np.ndarray | None]]] = {}

    def create_session(self, category: str, **options: Any) -> str:
        session_id = super().create_session(category, **options)
        self.configs[session_id] = self.session(session_id)["config"]
        self.calls[session_id] = []
        return session_id

    def next_goal(self, session_id: str, pose: Sequence[float], **kwargs: Any) -> Any:
        calls = self.calls.get(session_id)
        if calls is not None:
            if self.max_calls is not None and len(calls) >= self.max_calls:
                raise Enough(session_id)
            calls.append(_call(pose, **kwargs))
        return super().next_goal(session_id, pose, **kwargs)

    def take(self) -> list[tuple[dict[str, Any], list[tuple[Call, np.ndarray | None]]]]:
        """The sessions recorded since the last take: (config, calls) each, and forget them."""
        out = [(self.configs[s], self.calls[s]) for s in self.configs if self.calls[s]]
        self.configs, self.calls = {}, {}
        return out


def _call(
    pose: Sequence[float],
    images: Sequence[np.ndarray] | None = None,
    values: Sequence[float] | None = None,
    detections: Sequence[Sequence[Detection]] | None = None,
    grid: OccupancyGrid | None = None,
    feedback: str | None = None,
    **_: Any,
) -> tuple[Call, np.ndarray | None]:
    if values is not None:
        raise ValueError("a value control's calls carry no images to check a runtime on")
    panorama = None if images is None else np.stack([np.asarray(i, np.uint8) for i in images])
    dets = None
    if detections is not None:
        dets = tuple(tuple(image) for image in detections)
    pose3 = (float(pose[0]), float(pose[1]), float(pose[2]))
    return Call(pose3, -1, dets, grid, feedback), panorama


def record_situations(
    env: NavEnv,
    episodes: Sequence[Episode],
    checkpoint: Path | None = None,
    max_calls: int = 8,
    seed: int = 0,
    source: dict[str, Any] | None = None,
    progress: bool = False,
) -> Situations:
    """Run the episodes against a spawned fp32 server (checkpoint; None: the default model)
    and keep the first max_calls next_goal calls of each session (an episode ends there)."""
    server_env = {"VLV_LOG_LEVEL": "warning", "VLV_RUNTIME": "torch"}
    if checkpoint is not None:
        server_env["VLV_CHECKPOINT"] = str(checkpoint)
    panoramas: list[np.ndarray] = []
    recorded: list[RecordedEpisode] = []
    with (
        tempfile.TemporaryDirectory() as logs,
        spawn_server(Path(logs), server_env) as server,
        RecordingClient(server.url, timeout=120, max_calls=max_calls) as client,
    ):
        runner = EpisodeRunner(env, client, AgentConfig(stop="oracle"))
        for episode in tqdm(episodes, desc="situations", unit="ep", disable=not progress):
            with contextlib.suppress(Enough):
                runner.run(episode, seed)
            for config, calls in client.take():
                kept = []
                for call, panorama in calls:
                    index = -1
                    if panorama is not None:
                        index = len(panoramas)
                        panoramas.append(panorama)
                    kept.append(dataclasses.replace(call, panorama=index))
                recorded.append(RecordedEpisode(config_from_record(config), tuple(kept)))
    if not panoramas:
        raise RuntimeError("the episodes made no next_goal call with a panorama")
    return Situations(np.stack(panoramas), tuple(recorded), dict(source or {}))
