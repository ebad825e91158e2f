"""The topological graph of the high-level policy and its heap of open directions (seed S1.1).

Each semantic-reasoning location is a node holding the 12 directions of its panorama, with the
value f(I, c) and the detector confidence D of each image. Every (node, direction) not yet
pursued is an open entry; the policy pops the best by

    f_comb = l1 f(I, c) + l2 1[D >= 0.5] (1 + D) + 0.05 l3 max(10 - d, 0)

where d is the geodesic distance, on the current map, from the agent's current position to the
entry's proposed short-term goal. Because d changes whenever the agent moves, every open entry's
priority changes between pops; the heap is therefore an array of entries with an open mask and
"pop" is an argmax over freshly computed priorities (exactly what a binary heap rebuilt at every
pop would return, in O(12N) vectorised work instead of O(12N log 12N)).

Pure numpy; no web or torch imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from client.vocabulary import DIRECTION_STEP_RAD, DIRECTIONS
from client.vocabulary import METHOD_LAMBDAS as VOCABULARY_LAMBDAS


@dataclass(frozen=True)
class ScoreWeights:
    """(l1, l2, l3) of f_comb and the constants of its detector and spatial terms."""

    l1: float = 1.0
    l2: float = 1.0
    l3: float = 1.0
    detection_threshold: float = 0.5  # 1[D >= 0.5]
    spatial_weight: float = 0.05
    spatial_horizon_m: float = 10.0  # max(10 - d, 0) is zero beyond this


#: The seed's methods (S2.4 item 1) as lambda presets: the shared vocabulary's.
METHOD_LAMBDAS: dict[str, tuple[float, float, float]] = VOCABULARY_LAMBDAS


class TopologicalGraph:
    """Nodes at semantic-reasoning locations and the open (node, direction) entries.

    Arrays (N = number of nodes):
      xy (N, 2) world metres; heading0 (N,) radians of direction 0 (direction i faces
      heading0 + i * 2pi/12); values (N, 12) f(I, c); detections (N, 12) D in [0, 1];
      open (N, 12) bool, True while the entry is in the heap; parent (N,) int, -1 for a root.
    """

    def __init__(self) -> None:
        self.xy = np.zeros((0, 2), np.float64)
        self.heading0 = np.zeros((0,), np.float64)
        self.values = np.zeros((0, DIRECTIONS), np.float64)
        self.detections = np.zeros((0, DIRECTIONS), np.float64)
        self.open = np.zeros((0, DIRECTIONS), bool)
        self.parent = np.zeros((0,), np.int64)

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def heap_size(self) -> int:
        """Open entries: 12N minus the pops so far."""
        return int(self.open.sum())

    def edges(self) -> list[tuple[int, int]]:
        """(parent, child) pairs."""
        return [(int(p), c) for c, p in enumerate(self.parent) if p >= 0]

    def add_node(
        self,
        xy: tuple[float, float],
        heading0_rad: float,
        values: np.ndarray,
        detections: np.ndarray | None = None,
        parent: int = -1,
    ) -> int:
        """Store a node with its 12 direction values (and detector maxima); returns its index."""
        values = np.asarray(values, np.float64).reshape(-1)
        if values.shape != (DIRECTIONS,) or not np.isfinite(values).all():
            raise ValueError(f"need {DIRECTIONS} finite values, got {values.shape}")
        if detections is None:
            detections = np.zeros(DIRECTIONS)
        detections = np.asarray(detections, np.float64).reshape(-1)
        if detections.shape != (DIRECTIONS,):
            raise ValueError(f"need {DIRECTIONS} detection scores, got {detections.shape}")
        if not -1 <= parent < len(self):
            raise ValueError(f"parent {parent} is not a node")
        self.xy = np.vstack([self.xy, np.asarray(xy, np.float64).reshape(1, 2)])
        self.heading0 = np.append(self.heading0, float(heading0_rad))
        self.values = np.vstack([self.values, values])
        self.detections = np.vstack([self.detections, detections])
        self.open = np.vstack([self.open, np.ones((1, DIRECTIONS), bool)])
        self.parent = np.append(self.parent, int(parent))
        return len(self) - 1

    def direction_heading(self, node: int, direction: int) -> float:
        """World heading (radians) of a node's direction."""
        return float(self.heading0[node] + direction * DIRECTION_STEP_RAD)

    def proposal_points(self, radius_m: float) -> np.ndarray:
        """(N, 12, 2) the point radius_m along each direction: the entry's proposed goal."""
        angles = self.heading0[:, None] + np.arange(DIRECTIONS)[None, :] * DIRECTION_STEP_RAD
        offsets = np.stack([np.cos(angles), np.sin(angles)], axis=-1) * radius_m
        return self.xy[:, None, :] + offsets

    def scores(self, weights: ScoreWeights, distances_m: np.ndarray) -> np.ndarray:
        """(N, 12) f_comb of every entry, -inf where closed.

        distances_m: (N, 12) estimated geodesic distance from the agent to each entry's
        proposed goal (inf where unknown or unreachable, which zeroes the spatial term).
        """
        terms = self.score_terms(weights, distances_m)
        f = terms["value"] + terms["detection"] + terms["spatial"]
        return np.where(self.open, f, -np.inf)

    def score_terms(self, weights: ScoreWeights, distances_m: np.ndarray) -> dict[str, np.ndarray]:
        """The three weighted terms of f_comb, each (N, 12), open or not; f_comb is their sum.

        value: l1 * f(I, c); detection: l2 * 1[D >= 0.5] * (1 + D); spatial:
        l3 * 0.05 * max(10 - d, 0), d as in :meth:`scores`.
        """
        d = np.where(np.isfinite(distances_m), distances_m, np.inf)
        detector = (self.detections >= weights.detection_threshold) * (1.0 + self.detections)
        spatial = np.maximum(weights.spatial_horizon_m - d, 0.0)
        return {
            "value": weights.l1 * self.values,
            "detection": weights.l2 * detector,
            "spatial": weights.spatial_weight * weights.l3 * spatial,
        }

    def pop(self, scores: np.ndarray) -> tuple[int, int, float] | None:
        """Take the best open entry out of the heap: (node, direction, score), None if empty.

        Ties go to the lowest (node, direction), so a run is deterministic.
        """
        if not self.open.any():
            return None
        flat = int(np.argmax(np.where(self.open, scores, -np.inf)))
        node, direction = divmod(flat, DIRECTIONS)
        self.open[node, direction] = False
        return node, direction, float(scores[node, direction])


def sample_goals(
    node_xy: tuple[float, float] | np.ndarray,
    heading_rad: float,
    rng: np.random.Generator,
    k: int = 100,
    angle_range_rad: float = math.radians(7.0),
    distance_range_m: tuple[float, float] = (1.0, 2.0),
) -> np.ndarray:
    """(k, 2) short-term goals: heading +- angle_range_rad, distance_range_m from the node."""
    angles = heading_rad + rng.uniform(-angle_range_rad, angle_range_rad, size=k)
    radii = rng.uniform(distance_range_m[0], distance_range_m[1], size=k)
    node = np.asarray(node_xy, np.float64).reshape(1, 2)
    return node + np.stack([np.cos(angles), np.sin(angles)], axis=1) * radii[:, None]


def near_visited(points_xy: np.ndarray, visited_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """(K,) bool: points within radius_m of any visited position (backtrack rejection)."""
    if len(visited_xy) == 0 or len(points_xy) == 0:
        return np.zeros(len(points_xy), bool)
    diff = points_xy[:, None, :] - np.asarray(visited_xy)[None, :, :]
    return (np.einsum("kvi,kvi->kv", diff, diff) < radius_m * radius_m).any(axis=1)
