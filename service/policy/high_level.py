"""A session of the high-level policy: graph, map and pose in; short-term goals or stop out.

``SessionState.step`` is one ``next_goal`` call (seed S1.1 and S1.3): at a semantic-reasoning
location it stores a node with the panorama's 12 values and stops if Policy Stop fires; then it
re-scores every open direction from one distance field computed from the agent's position
(cut at the 10 m horizon of the spatial term), pops the best, samples k goals in that direction
1-2 m from its node, and returns those the map does not show infeasible. A popped direction
whose goals are all infeasible is dropped and the next one popped, until goals are found or the
heap is empty ("exhausted").

The state serialises to bytes (``to_bytes`` / ``from_bytes``: JSON and raw arrays in an .npz,
no pickle) so any store, in memory or shared, keeps it between calls. Pure: no web imports.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from client.errors import CodedError
from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES, DIRECTIONS, is_category_name
from service.planning import distance_field, traversible_mask
from service.policy.calibration import StopDistances
from service.policy.categories import check_category
from service.policy.state_format import (
    StateUnreadable,
    check_arrays,
    check_format,
    check_record,
    reading,
    written_format,
)
from service.policy.state_thumbnails import thumbnail_arrays, thumbnails_from
from service.policy.stopping import (
    DEFAULT_STOP_DISTANCES_M,
    STOP_SCORE_THRESHOLD,
    Detection,
    max_scores,
    should_stop,
)
from service.policy.topological_graph import (
    METHOD_LAMBDAS,
    ScoreWeights,
    TopologicalGraph,
    near_visited,
    sample_goals,
)

Feedback = Literal["reached", "infeasible", "timeout"]


#: The codes of PolicyInputError: the session has stopped, or the call is malformed for it.
POLICY_INPUT_CODES = (
    "SESSION_STOPPED",
    "INVALID_POSE",
    "INVALID_PANORAMA",
    "INVALID_DETECTIONS",
    "PANORAMA_REQUIRED",
    "MAP_RESOLUTION_MISMATCH",
    "POSE_OUTSIDE_MAP",
)


class PolicyInputError(CodedError, ValueError):
    """A call the session cannot take; ``code`` is one of POLICY_INPUT_CODES."""


@dataclass(frozen=True)
class SessionConfig:
    """Everything fixed when a session is created."""

    category: str
    method: str = "vlv"
    lambdas: tuple[float, float, float] = METHOD_LAMBDAS["vlv"]
    policy_stop: bool = True
    stop_distance_m: float = DEFAULT_STOP_DISTANCES_M["bed"]
    stop_score_threshold: float = STOP_SCORE_THRESHOLD
    map_resolution_m: float = 0.05
    agent_radius_m: float = 0.1
    unknown: Literal["free", "occupied"] = "free"
    k: int = 100
    angle_range_deg: float = 7.0
    distance_range_m: tuple[float, float] = (1.0, 2.0)
    backtrack_rejection: bool = True
    backtrack_radius_m: float = 0.9
    seed: int = 0

    def __post_init__(self) -> None:
        if not is_category_name(self.category):
            raise ValueError(f"category {self.category!r} is no class name")
        lo, hi = self.distance_range_m
        if not 0 < lo <= hi:
            raise ValueError(f"distance_range_m must satisfy 0 < min <= max, got {lo}, {hi}")

    @classmethod
    def create(
        cls,
        category: str,
        method: str | None = None,
        lambdas: Sequence[float] | None = None,
        stop_distances: StopDistances | None = None,
        categories: Sequence[str] = CATEGORIES,
        **kw: Any,
    ) -> SessionConfig:
        """A config from a preset name and/or explicit lambdas (explicit lambdas win), for one
        of categories (the served model's classes; UnknownCategory for another).

        Without a stop_distance_m, the session gets the calibrated one of its method and
        category from stop_distances (a preset's name; custom lambdas: the defaults).
        """
        check_category(category, categories)
        if method is not None and method not in METHOD_LAMBDAS:
            raise ValueError(f"unknown method {method!r}; one of {', '.join(METHOD_LAMBDAS)}")
        if lambdas is not None:
            lam = tuple(float(v) for v in lambdas)
            name = method if method is not None and METHOD_LAMBDAS[method] == lam else "custom"
        else:
            name = method or "vlv"
            lam = METHOD_LAMBDAS[name]
        if "stop_distance_m" not in kw or kw["stop_distance_m"] is None:
            kw["stop_distance_m"] = (stop_distances or StopDistances()).for_session(name, category)
        return cls(category=category, method=name, lambdas=lam, **kw)  # type: ignore[arg-type]

    def weights(self) -> ScoreWeights:
        return ScoreWeights(*self.lambdas)


@dataclass(frozen=True)
class Decision:
    """What next_goal answers. node/direction are -1 and score 0 when exhausted."""

    action: Literal["goal", "stop", "exhausted"]
    goals_xy: np.ndarray  # (K, 2) world metres, in sampling order
    node: int
    direction: int
    score: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "action": self.action,
            "goals_xy": self.goals_xy.tolist(),
            "node": self.node,
            "direction": self.direction,
            "score": self.score,
        }


@dataclass
class SessionState:
    """One robot's search: its config, graph, latest map and pose, visited positions, RNG."""

    config: SessionConfig
    graph: TopologicalGraph = field(default_factory=TopologicalGraph)
    grid: OccupancyGrid | None = None
    pose: tuple[float, float, float] | None = None
    visited_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    status: Literal["active", "stopped", "exhausted"] = "active"
    calls: int = 0
    pops: int = 0
    last_popped_node: int = -1
    last: Decision | None = None
    rng: np.random.Generator | None = None
    thumbnails: list[bytes] = field(default_factory=list)  # JPEGs of thumbnails_node's images
    thumbnails_node: int = -1

    def __post_init__(self) -> None:
        if self.rng is None:
            self.rng = np.random.default_rng(self.config.seed)

    # --- the policy -----------------------------------------------------------------------

    def validate(
        self,
        pose: tuple[float, float, float],
        panorama_values: np.ndarray | None,
        detections: Sequence[Sequence[Detection]] | None,
        grid: OccupancyGrid | None,
        feedback: Feedback | None,
    ) -> None:
        """Raise PolicyInputError for a call the session cannot take; changes nothing."""
        if self.status == "stopped":
            raise PolicyInputError("SESSION_STOPPED", "the session has already stopped")
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise PolicyInputError("INVALID_POSE", f"pose must be 3 finite numbers: {pose}")
        if panorama_values is not None and (
            panorama_values.shape != (DIRECTIONS,) or not np.isfinite(panorama_values).all()
        ):
            raise PolicyInputError(
                "INVALID_PANORAMA",
                f"a panorama has {DIRECTIONS} finite values, got shape {panorama_values.shape}",
            )
        if detections is not None and len(detections) != DIRECTIONS:
            raise PolicyInputError(
                "INVALID_DETECTIONS",
                f"detections must hold one list per panorama image ({DIRECTIONS}), "
                f"got {len(detections)}",
            )
        if detections is not None and panorama_values is None:
            raise PolicyInputError(
                "PANORAMA_REQUIRED", "detections come with the panorama they belong to"
            )
        if panorama_values is None and (len(self.graph) == 0 or feedback in ("reached", "timeout")):
            why = "the first call" if len(self.graph) == 0 else f"feedback {feedback!r}"
            raise PolicyInputError(
                "PANORAMA_REQUIRED",
                f"{why} needs a panorama of the agent's location",
            )
        if grid is not None and not math.isclose(
            grid.resolution_m, self.config.map_resolution_m, rel_tol=1e-6
        ):
            raise PolicyInputError(
                "MAP_RESOLUTION_MISMATCH",
                f"map resolution {grid.resolution_m} m differs from the session's "
                f"{self.config.map_resolution_m} m",
                {"resolution_m": grid.resolution_m, "session": self.config.map_resolution_m},
            )
        current = grid if grid is not None else self.grid
        if current is not None and not current.contains(pose[0], pose[1]):
            raise PolicyInputError(
                "POSE_OUTSIDE_MAP",
                f"pose ({pose[0]:.3f}, {pose[1]:.3f}) lies outside the map",
            )

    def step(
        self,
        pose: tuple[float, float, float],
        *,
        panorama_values: np.ndarray | None = None,
        detections: Sequence[Sequence[Detection]] | None = None,
        grid: OccupancyGrid | None = None,
        feedback: Feedback | None = None,
        thumbnails: Sequence[bytes] = (),
    ) -> Decision:
        """One next_goal call: maybe add a node and stop; else pop a direction and return goals.

        panorama_values: (12,) f(I, c) of the images facing heading + i * 2pi/12, given at a
        semantic-reasoning location; detections: 12 lists, one per image; thumbnails: their
        small JPEGs, kept for the live view (the newest node's only).
        """
        if panorama_values is not None:
            panorama_values = np.asarray(panorama_values, np.float64).reshape(-1)
        self.validate(pose, panorama_values, detections, grid, feedback)
        self.calls += 1
        if grid is not None:
            self.grid = grid
        self.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.visited_xy = np.vstack([self.visited_xy, [self.pose[:2]]])
        cfg = self.config

        if panorama_values is not None:
            det = detections or [[] for _ in range(DIRECTIONS)]
            parent = self.last_popped_node if self.last_popped_node >= 0 else len(self.graph) - 1
            node = self.graph.add_node(
                self.pose[:2], self.pose[2], panorama_values, max_scores(det, cfg.category), parent
            )
            self.thumbnails, self.thumbnails_node = list(thumbnails), node
            if self.status == "exhausted":
                self.status = "active"
            hit = should_stop(det, cfg.category, cfg.stop_distance_m, cfg.stop_score_threshold)
            if cfg.policy_stop and hit is not None:
                self.status = "stopped"
                return self._decide(Decision("stop", np.zeros((0, 2)), node, hit[0], hit[1].score))

        planner = _Feasibility(self.grid, self.pose, cfg)
        scores = self._scores(planner)
        while (popped := self.graph.pop(scores)) is not None:
            node, direction, score = popped
            self.pops += 1
            self.last_popped_node = node
            goals = sample_goals(
                self.graph.xy[node],
                self.graph.direction_heading(node, direction),
                self.rng,
                cfg.k,
                math.radians(cfg.angle_range_deg),
                cfg.distance_range_m,
            )
            keep = planner.feasible(goals)
            if cfg.backtrack_rejection:
                keep &= ~near_visited(goals, self.visited_xy, cfg.backtrack_radius_m)
            if keep.any():
                return self._decide(Decision("goal", goals[keep], node, direction, score))
        self.status = "exhausted"
        return self._decide(Decision("exhausted", np.zeros((0, 2)), -1, -1, 0.0))

    def _decide(self, decision: Decision) -> Decision:
        self.last = decision
        return decision

    def current_scores(self) -> np.ndarray:
        """(N, 12) f_comb of every entry from the current pose and map (-inf where popped)."""
        if self.pose is None or len(self.graph) == 0:
            return np.zeros((len(self.graph), DIRECTIONS))
        return self._scores(_Feasibility(self.grid, self.pose, self.config))

    def current_terms(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The f_comb terms of every entry from the current pose and map (see
        :meth:`TopologicalGraph.score_terms`), and the (N, 12) distances they used (inf where
        unknown or unreachable)."""
        if self.pose is None or len(self.graph) == 0:
            zeros = np.zeros((len(self.graph), DIRECTIONS))
            return {"value": zeros, "detection": zeros, "spatial": zeros}, zeros + np.inf
        distances = self._distances(_Feasibility(self.grid, self.pose, self.config))
        return self.graph.score_terms(self.config.weights(), distances), distances

    def _scores(self, planner: _Feasibility) -> np.ndarray:
        """f_comb of every entry, d as :meth:`_distances` measures it."""
        return self.graph.scores(self.config.weights(), self._distances(planner))

    def _distances(self, planner: _Feasibility) -> np.ndarray:
        """(N, 12) distance to each entry's point mid-way through the goal range."""
        proposals = self.graph.proposal_points(float(np.mean(self.config.distance_range_m)))
        return planner.distances(proposals)

    # --- serialisation --------------------------------------------------------------------

    def to_bytes(self) -> bytes:
        """The whole state as an .npz of raw arrays plus one JSON record (no pickle)."""
        g = self.graph
        meta = {
            "format": written_format(),
            "config": asdict(self.config),
            "pose": self.pose,
            "status": self.status,
            "calls": self.calls,
            "pops": self.pops,
            "last_popped_node": self.last_popped_node,
            "last": None if self.last is None else {**self.last.to_dict(), "goals_xy": None},
            "rng": self.rng.bit_generator.state,  # type: ignore[union-attr]
            "grid": None
            if self.grid is None
            else {"resolution_m": self.grid.resolution_m, "origin_xy": list(self.grid.origin_xy)},
        }
        arrays = {
            "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8),
            "xy": g.xy,
            "heading0": g.heading0,
            "values": g.values,
            "detections": g.detections,
            "open": g.open,
            "parent": g.parent,
            "visited_xy": self.visited_xy,
            "last_goals_xy": self.last.goals_xy if self.last is not None else np.zeros((0, 2)),
            **thumbnail_arrays(self.thumbnails, self.thumbnails_node),
        }
        if self.grid is not None:
            arrays["grid"] = self.grid.data
        out = io.BytesIO()
        np.savez(out, **arrays)
        return out.getvalue()

    @staticmethod
    def summary(data: bytes) -> dict[str, Any]:
        """category, method, status, nodes and calls of a to_bytes state, reading only its
        small parts (not the map): what a list of sessions shows. Raises StateUnreadable (or
        its StateFormatUnknown) for a state this server cannot read."""
        with reading():
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                meta = check_format(json.loads(z["meta"].tobytes()))
                nodes = len(z["xy"])
            check_record(meta, _CONFIG_FIELDS, nodes)
            config = meta["config"]
            return {
                "category": config["category"],
                "method": config["method"],
                "status": meta["status"],
                "nodes": nodes,
                "calls": meta["calls"],
            }

    @classmethod
    def from_bytes(cls, data: bytes) -> SessionState:
        """Inverse of to_bytes. Raises StateUnreadable for bytes that do not decode into a
        consistent state, and its StateFormatUnknown for a version this server does not read."""
        with reading():
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                meta = check_format(json.loads(z["meta"].tobytes()))
                arrays = {name: z[name] for name in z.files}
            check_arrays(arrays)
            check_record(meta, _CONFIG_FIELDS, len(arrays["xy"]))
            if (meta["grid"] is None) != ("grid" not in arrays):
                raise StateUnreadable("the state's map and its record disagree")
            return cls._from_parts(meta, arrays)

    @classmethod
    def _from_parts(cls, meta: dict[str, Any], z: dict[str, np.ndarray]) -> SessionState:
        c = meta["config"]
        c["lambdas"] = tuple(c["lambdas"])
        c["distance_range_m"] = tuple(c["distance_range_m"])
        graph = TopologicalGraph()
        graph.xy, graph.heading0 = z["xy"], z["heading0"]
        graph.values, graph.detections = z["values"], z["detections"]
        graph.open, graph.parent = z["open"].copy(), z["parent"]
        grid = None
        if meta["grid"] is not None:
            grid = OccupancyGrid(
                z["grid"], meta["grid"]["resolution_m"], tuple(meta["grid"]["origin_xy"])
            )
        last = None
        if meta["last"] is not None:
            last = Decision(**{**meta["last"], "goals_xy": z["last_goals_xy"]})
        rng = np.random.default_rng()
        rng.bit_generator.state = meta["rng"]
        return cls(
            config=SessionConfig(**c),
            graph=graph,
            grid=grid,
            pose=None if meta["pose"] is None else tuple(meta["pose"]),
            visited_xy=z["visited_xy"],
            status=meta["status"],
            calls=meta["calls"],
            pops=meta["pops"],
            last_popped_node=meta["last_popped_node"],
            last=last,
            rng=rng,
            **thumbnails_from(z),
        )


#: SessionConfig's fields and their defaults ("" for the category, which has none): what a
#: stored config must hold.
_CONFIG_FIELDS = {
    f.name: "" if f.default is dataclasses.MISSING else f.default
    for f in dataclasses.fields(SessionConfig)
}


class _Feasibility:
    """Geodesic distances from the agent on the current map, computed once per call.

    The band field (cut at the spatial horizon) scores every entry. A goal beyond the band is
    reachable when it lies in the agent's 4-connected component of traversible cells (the cells
    fast marching reaches, with its 4-neighbour stencil), found by one connected-components
    pass instead of a full-grid march. Without a map, distances are straight lines and every
    goal is feasible.
    """

    def __init__(
        self, grid: OccupancyGrid | None, pose: tuple[float, float, float], cfg: SessionConfig
    ) -> None:
        self.grid = grid
        self.agent_xy = np.asarray(pose[:2], np.float64)
        self._component: np.ndarray | None = None
        if grid is None:
            return
        trav = traversible_mask(grid, cfg.agent_radius_m, cfg.unknown)
        # The agent stands where it is, so its footprint is free whatever the map says (a
        # robot brushing a wall would otherwise start inside the inflated band).
        r, c = grid.world_to_cell_float(*self.agent_xy)
        rad = cfg.agent_radius_m / grid.resolution_m + 0.5
        r0, c0 = max(int(r - rad) - 1, 0), max(int(c - rad) - 1, 0)
        rr, cc = np.ogrid[r0 : int(r + rad) + 2, c0 : int(c + rad) + 2]
        window = trav[r0 : r0 + rr.shape[0], c0 : c0 + cc.shape[1]]
        disk = ((rr + 0.5 - r) ** 2 + (cc + 0.5 - c) ** 2) <= rad * rad
        window[disk[: window.shape[0], : window.shape[1]]] = True
        self.traversible = trav
        self.agent_rc = np.array([[r, c]])
        self.band = distance_field(
            trav, self.agent_rc, grid.resolution_m, max_distance_m=cfg.weights().spatial_horizon_m
        )

    def _cells(self, points_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = self.grid
        assert g is not None
        rows = np.floor((points_xy[..., 1] - g.origin_xy[1]) / g.resolution_m).astype(np.int64)
        cols = np.floor((points_xy[..., 0] - g.origin_xy[0]) / g.resolution_m).astype(np.int64)
        inside = (rows >= 0) & (rows < g.shape[0]) & (cols >= 0) & (cols < g.shape[1])
        return np.where(inside, rows, 0), np.where(inside, cols, 0), inside

    def distances(self, points_xy: np.ndarray) -> np.ndarray:
        """(...,) metres from the agent to each point (inf beyond the band or unreachable)."""
        if self.grid is None:
            return np.linalg.norm(points_xy - self.agent_xy, axis=-1)
        rows, cols, inside = self._cells(points_xy)
        return np.where(inside, self.band[rows, cols], np.inf)

    def feasible(self, goals_xy: np.ndarray) -> np.ndarray:
        """(K,) bool: on the map, not in an (inflated) obstacle, and reachable from the agent."""
        if self.grid is None:
            return np.ones(len(goals_xy), bool)
        rows, cols, inside = self._cells(goals_xy)
        ok = inside & self.traversible[rows, cols]
        reach = np.isfinite(self.band[rows, cols])
        if (ok & ~reach).any():
            if self._component is None:
                _, labels = cv2.connectedComponents(self.traversible.view(np.uint8), connectivity=4)
                ar, ac = (int(v) for v in np.floor(self.agent_rc[0]))
                self._component = labels == labels[ar, ac]
            reach = self._component[rows, cols]
        return ok & reach
