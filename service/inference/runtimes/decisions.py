"""Does a runtime make the robot's decisions as fp32 does? Agreement on recorded situations.

What the robot needs from a faster runtime is not the same values to the last hundredth but the
same next goals. A situation is one ``next_goal`` call of a recorded episode: the session's
state before the call (its graph of panoramas, their detections, what it has popped, its map and
pose) and what the call brings. The file that ships beside the default model holds whole
episodes' calls, recorded from val houses (``python -m sim_runner runtime-situations``); they
are replayed here twice per situation:

- with fp32 torch's values for every panorama of the session, as the server would have scored
  them (the reference history: the state before each call is fp32's);
- from that same state, with every node's values and the new panorama's replaced by the
  runtime's.

The runtime agrees on a situation when both pick the same action and, for a goal, the same
(node, direction) of the heap; the goals sampled in it are then the same points. A runtime is
accepted when it agrees on at least ``DECISION_AGREEMENT`` of the situations and its values
keep each panorama's ranking: for at least ``RANKING_AGREEMENT`` of the (panorama, class)
pairs, no direction's value moves by more than ``RELATIVE_TOLERANCE`` of that panorama's
spread (its best minus its worst direction under fp32). A tolerance relative to the spread
keeps a flat panorama from hiding a reordering, and a wide one from failing on an offset that
reorders nothing.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from client.detections import Detection
from client.grid import OccupancyGrid
from service.policy.high_level import Decision, SessionConfig, SessionState

SITUATIONS_FORMAT = "vlv-runtime-situations"
#: Found by path, as the runtime panoramas are: reading it needs no torch.
DEFAULT_SITUATIONS = (
    Path(__file__).resolve().parents[2] / "model" / "default" / "runtime-situations.npz"
)
#: Least share of situations where the runtime's decision is fp32's.
DECISION_AGREEMENT = 0.95
#: Largest change of a direction's value, as a share of its panorama's spread under fp32.
RELATIVE_TOLERANCE = 0.25
#: Least share of (panorama, class) pairs whose values stay within RELATIVE_TOLERANCE.
RANKING_AGREEMENT = 0.95
#: A panorama flatter than this (fp32's best minus worst) has no ranking to keep.
MIN_SPREAD = 1e-6


class SituationsFileError(ValueError):
    """The decision situations file is missing or not one this server reads."""


@dataclass(frozen=True)
class Call:
    """One recorded next_goal call: panorama is an index into the file's panoramas, or -1
    where the call brought none (after an infeasible goal)."""

    pose: tuple[float, float, float]
    panorama: int = -1
    detections: tuple[tuple[Detection, ...], ...] | None = None
    grid: OccupancyGrid | None = None
    feedback: str | None = None


@dataclass(frozen=True)
class RecordedEpisode:
    """One session's calls in order, and the config it was created with."""

    config: SessionConfig
    calls: tuple[Call, ...]


@dataclass(frozen=True)
class Situations:
    """panoramas: (M, 12, h, w, 3) uint8, each used by one call of one episode."""

    panoramas: np.ndarray
    episodes: tuple[RecordedEpisode, ...]
    source: dict[str, Any]

    @property
    def count(self) -> int:
        """How many situations (calls) the episodes hold."""
        return sum(len(e.calls) for e in self.episodes)


def save_situations(path: Path, situations: Situations) -> None:
    """Write situations as an .npz of raw arrays and one JSON manifest (no pickle)."""
    arrays: dict[str, np.ndarray] = {"panoramas": situations.panoramas}
    episodes = []
    grids = 0
    for e in situations.episodes:
        calls = []
        for c in e.calls:
            grid = None
            if c.grid is not None:
                grid = {"array": grids, "resolution_m": c.grid.resolution_m}
                grid["origin_xy"] = list(c.grid.origin_xy)
                arrays[f"grid_{grids}"] = c.grid.data
                grids += 1
            calls.append(
                {
                    "pose": list(c.pose),
                    "panorama": c.panorama,
                    "detections": None
                    if c.detections is None
                    else [[d.to_dict() for d in image] for image in c.detections],
                    "grid": grid,
                    "feedback": c.feedback,
                }
            )
        episodes.append({"config": _config_record(e.config), "calls": calls})
    manifest = {"format": SITUATIONS_FORMAT, "source": situations.source, "episodes": episodes}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        np.savez_compressed(f, manifest=np.array(json.dumps(manifest)), **arrays)


def load_situations(path: Path = DEFAULT_SITUATIONS) -> Situations:
    """The situations a file ``sim_runner runtime-situations`` wrote; SituationsFileError
    where it is missing or malformed."""
    try:
        with np.load(path, allow_pickle=False) as data:
            manifest = json.loads(str(data["manifest"]))
            if manifest.get("format") != SITUATIONS_FORMAT:
                raise SituationsFileError(
                    f"{path}: format {manifest.get('format')!r}, not {SITUATIONS_FORMAT}"
                )
            panoramas = data["panoramas"]
            episodes = tuple(_episode(e, data, len(panoramas)) for e in manifest["episodes"])
    except SituationsFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
        raise SituationsFileError(f"{path}: not a decision situations file ({exc})") from exc
    if panoramas.dtype != np.uint8 or panoramas.ndim != 5 or panoramas.shape[-1] != 3:
        raise SituationsFileError(f"{path}: panoramas of shape {panoramas.shape}")
    return Situations(panoramas, episodes, dict(manifest.get("source") or {}))


def _config_record(config: SessionConfig) -> dict[str, Any]:
    record = asdict(config)
    record["lambdas"] = list(config.lambdas)
    record["distance_range_m"] = list(config.distance_range_m)
    return record


def config_from_record(record: dict[str, Any]) -> SessionConfig:
    """A session's config from its JSON record (what ``GET /v1/sessions/{id}`` answers as
    ``config``); fields this server does not know are left out."""
    known = {f.name for f in fields(SessionConfig)}
    options = {k: v for k, v in record.items() if k in known}
    options["lambdas"] = tuple(options["lambdas"])
    options["distance_range_m"] = tuple(options["distance_range_m"])
    return SessionConfig(**options)


def _episode(record: dict[str, Any], data: Any, panoramas: int) -> RecordedEpisode:
    calls = []
    for c in record["calls"]:
        panorama = int(c["panorama"])
        if not -1 <= panorama < panoramas:
            raise ValueError(f"call names panorama {panorama} of {panoramas}")
        grid = None
        if c["grid"] is not None:
            g = c["grid"]
            grid = OccupancyGrid(
                data[f"grid_{int(g['array'])}"], float(g["resolution_m"]), tuple(g["origin_xy"])
            )
        detections = None
        if c["detections"] is not None:
            detections = tuple(tuple(Detection(**d) for d in image) for image in c["detections"])
        pose = tuple(float(v) for v in c["pose"])
        calls.append(Call(pose, panorama, detections, grid, c["feedback"]))  # type: ignore[arg-type]
    return RecordedEpisode(config_from_record(record["config"]), tuple(calls))


@dataclass(frozen=True)
class DecisionAgreement:
    """How one runtime's decisions and rankings compare with fp32's on the situations."""

    situations: int
    same_decision: float
    ranking: float
    relative_change_p95: float

    def passes(
        self,
        decision_share: float = DECISION_AGREEMENT,
        ranking_share: float = RANKING_AGREEMENT,
    ) -> bool:
        return self.same_decision >= decision_share and self.ranking >= ranking_share

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _key(decision: Decision) -> tuple[str, int, int]:
    return decision.action, decision.node, decision.direction


def decision_agreement(
    situations: Situations,
    classes: Sequence[str],
    reference: np.ndarray,
    values: np.ndarray,
) -> DecisionAgreement:
    """reference and values: (M, 12, C) f of the situations' M panoramas for the C classes
    (the model's, in its order), from fp32 and from the runtime (see the module doc)."""
    if reference.shape != values.shape or reference.shape[:2] != situations.panoramas.shape[:2]:
        raise ValueError(f"values of shape {values.shape}, {reference.shape} for the panoramas")
    same = total = 0
    for episode in situations.episodes:
        column = list(classes).index(episode.config.category)
        state = SessionState(episode.config)
        nodes: list[int] = []  # the panorama of each node, in order
        for call in episode.calls:
            if call.panorama >= 0:
                nodes.append(call.panorama)
            if state.status == "stopped":
                break
            other = copy.deepcopy(state)
            if len(other.graph):
                other.graph.values = values[nodes[: len(other.graph)], :, column].astype(np.float64)
            mine = _step(other, call, values, column)
            ours = _step(state, call, reference, column)
            same += _key(mine) == _key(ours)
            total += 1
    relative = _relative_changes(reference, values)
    return DecisionAgreement(
        situations=total,
        same_decision=same / total if total else 1.0,
        ranking=float((relative <= RELATIVE_TOLERANCE).mean()) if relative.size else 1.0,
        relative_change_p95=float(np.percentile(relative, 95)) if relative.size else 0.0,
    )


def _step(state: SessionState, call: Call, values: np.ndarray, column: int) -> Decision:
    panorama = None if call.panorama < 0 else values[call.panorama, :, column]
    return state.step(
        call.pose,
        panorama_values=panorama,
        detections=call.detections,
        grid=call.grid,
        feedback=call.feedback,  # type: ignore[arg-type]
    )


def _relative_changes(reference: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per (panorama, class): the largest change of a direction's value over fp32's spread;
    flat panoramas (spread under MIN_SPREAD) left out."""
    spread = reference.max(axis=1) - reference.min(axis=1)  # (M, C)
    change = np.abs(values.astype(np.float64) - reference).max(axis=1)
    keep = spread > MIN_SPREAD
    return change[keep] / spread[keep]
