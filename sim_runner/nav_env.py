"""The environment interface the agent drives: one seam, two simulators (embedded, Habitat).

Frames: world metres, x and y on the floor, heading radians CCW from +x (REP 103), as the
server's (docs/sensor-contract.md).
The camera sits at the agent's (x, y), ``camera.height_m`` above the floor, looking along the
heading with zero pitch. Depth is z-depth along the optical axis in metres (what Habitat's depth
sensor and RGB-D cameras give), 0 where nothing is within range.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from client.grid import OccupancyGrid
from client.mapping import CameraIntrinsics
from client.vocabulary import CATEGORIES

#: The scene splits every simulator serves, disjoint: training houses, validation houses (for
#: tuning anything), test houses (the reported tables only), and the houses the video tours
#: are rendered in.
SPLITS: tuple[str, ...] = ("train", "val", "test", "video")
#: A split of houses addressed by seed: "seeds:START:COUNT" (embedded simulator only).
SEED_SPLIT_PREFIX = "seeds:"
#: What --split takes, in words for --help.
SPLIT_HELP = (
    "train, val (tune on these), test (report on these), video, or seeds:START:COUNT "
    "(COUNT houses from seed START; seeds from 5000000 on belong to no split)"
)


def seed_range(split: str) -> range | None:
    """The house seeds of a "seeds:START:COUNT" split, None for a named split; ValueError
    for a malformed one."""
    if not split.startswith(SEED_SPLIT_PREFIX):
        return None
    parts = split[len(SEED_SPLIT_PREFIX) :].split(":")
    try:
        start, count = (int(v) for v in parts)
    except ValueError:
        raise ValueError(f"expected seeds:START:COUNT with whole numbers, got {split!r}") from None
    if not (0 <= start < 2**31 and 1 <= count <= 100_000 and start + count <= 2**31):
        raise ValueError(
            f"seeds:START:COUNT needs 0 <= START, 1 <= COUNT <= 100000 and "
            f"START + COUNT <= 2^31, got {split!r}"
        )
    return range(start, start + count)


def split_arg(text: str) -> str:
    """argparse type of --split: one of SPLITS, or "seeds:START:COUNT"."""
    if text in SPLITS:
        return text
    try:
        if seed_range(text) is not None:
            return text
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    raise argparse.ArgumentTypeError(
        f"unknown split {text!r}: expected one of {', '.join(SPLITS)} or seeds:START:COUNT"
    )


@dataclass(frozen=True)
class SimCamera:
    """The simulated robot's camera: image size, field of view and height above the floor.

    Its field of view is in degrees, as simulators take it (habitat-sim's ``hfov``); the
    pinhole model the mapper uses, in radians, is :attr:`intrinsics`.
    """

    width: int = 128
    height: int = 128
    hfov_deg: float = 90.0
    height_m: float = 0.88

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The same camera as the mapper's pinhole model (HFOV in radians)."""
        return CameraIntrinsics(self.width, self.height, math.radians(self.hfov_deg))

    @property
    def focal_px(self) -> float:
        """(W / 2) / tan(HFOV / 2), square pixels."""
        return self.intrinsics.focal_px


@dataclass(frozen=True)
class AgentState:
    """A pose on the floor: x, y metres, heading radians CCW from +x.

    floor_height_m: the height of the floor it stands on in the simulator's own frame, where a
    scene has several storeys (None: the simulator chooses, e.g. its lowest floor there).
    """

    x: float
    y: float
    heading_rad: float
    floor_height_m: float | None = None

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)


class Observation:
    """One egocentric frame.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres (z-depth, 0 = no return); semantic (H, W)
    int16 index into CATEGORIES of the target object seen at each pixel, -1 elsewhere;
    instance (H, W) int32 object-instance id at each pixel, -1 where no target object.

    A simulator may give ``rgb`` as a function of no arguments that makes the image: it is then
    made on first read, once, and the frame is the same as if it had been made at once. (Most
    steps of an episode read only the depth, and colour is most of the embedded simulator's
    cost of a frame.) Until then a deferred frame holds what its image is made from, about 7x
    the made frame's memory: code that keeps many frames keeps :meth:`made` ones. A frame is
    read-only; pickling it makes its image first.
    """

    __slots__ = ("_rgb", "depth", "instance", "semantic")

    def __init__(
        self,
        rgb: np.ndarray | Callable[[], np.ndarray],
        depth: np.ndarray,
        semantic: np.ndarray,
        instance: np.ndarray,
    ) -> None:
        set_ = object.__setattr__  # the frame is read-only: __setattr__ refuses
        set_(self, "_rgb", rgb)
        set_(self, "depth", depth)
        set_(self, "semantic", semantic)
        set_(self, "instance", instance)

    @property
    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8, made now if the simulator deferred it."""
        rgb = self._rgb
        if callable(rgb):
            rgb = rgb()
            object.__setattr__(self, "_rgb", rgb)
        return rgb

    def made(self) -> Observation:
        """This frame, its image made now if it was deferred (for a frame that is kept)."""
        _ = self.rgb
        return self

    @property
    def rgb_made(self) -> bool:
        """Whether the image exists yet (a deferred one is made on the first read of rgb)."""
        return not callable(self._rgb)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"an Observation is read-only (tried to set {name!r})")

    def __reduce__(self) -> tuple[type, tuple[np.ndarray, ...]]:
        return (Observation, (self.rgb, self.depth, self.semantic, self.instance))

    def __repr__(self) -> str:
        shape = self.depth.shape
        return f"Observation({shape[1]}x{shape[0]}, rgb {'made' if self.rgb_made else 'deferred'})"


@dataclass(frozen=True)
class SuccessCriterion:
    """How an episode is judged: success within ``distance_m`` (geodesic) of the goal, measured
    to ``measured_to``, within ``max_steps`` actions (scan turns included).

    The embedded simulator measures to the nearest navigable point beside an instance, 1 m;
    habitat-lab's ObjectNav measures to the goals' view points, 0.1 m, 500 steps.
    """

    distance_m: float = 1.0
    max_steps: int = 500
    measured_to: str = "instance"

    def shortest_path_m(self, goal_distance_m: float) -> float:
        """l of SPL: the start's geodesic distance to the success region, from its distance to
        the goal (what ``measured_to`` names).

        Measured to an instance, the region is every point within ``distance_m`` of it, so l is
        goal_distance_m - distance_m (at least 0): a shortest path to the goal enters the region
        there, and no point of the region is nearer. Habitat-lab's view points already are the
        places from which an object counts as found: there l is the dataset's distance to them,
        as habitat-lab's own SPL takes it.
        """
        if not goal_distance_m >= 0:
            raise ValueError(f"goal distance must be >= 0 m, got {goal_distance_m}")
        if self.measured_to == "view_points":
            return float(goal_distance_m)
        return max(float(goal_distance_m) - self.distance_m, 0.0)

    def to_dict(self) -> dict[str, float | int | str]:
        return {
            "success_distance_m": self.distance_m,
            "max_steps": self.max_steps,
            "measured_to": self.measured_to,
            "spl_shortest_path": "to_view_points"
            if self.measured_to == "view_points"
            else "to_success_region",
        }


@dataclass(frozen=True)
class StepResult:
    """The outcome of one action: the new frame and state, and whether a move was blocked."""

    observation: Observation
    state: AgentState
    collided: bool
    moved_m: float


@dataclass(frozen=True)
class ObjectInstance:
    """A target object in a scene: its id, category and footprint centre (metres)."""

    instance_id: int
    category: str
    center_xy: tuple[float, float]


@runtime_checkable
class NavEnv(Protocol):
    """A simulator of one scene at a time, with an agent of 4 discrete actions."""

    name: str
    camera: SimCamera
    agent_radius_m: float
    success: SuccessCriterion

    def scenes(self, split: str) -> list[str]:
        """Scene ids of a split (one of SPLITS); the splits are disjoint."""
        ...

    def load(self, scene_id: str) -> None:
        """Make scene_id current (cheap if it already is)."""
        ...

    def reset(self, start: AgentState) -> Observation:
        """Place the agent (on a navigable point) and return its first frame."""
        ...

    def step(self, action: str) -> StepResult:
        """Execute one of client.vocabulary.ACTIONS; every forward move is collision-checked."""
        ...

    @property
    def state(self) -> AgentState: ...

    def objects(self) -> list[ObjectInstance]:
        """The current scene's target objects."""
        ...

    def geodesic_distance(self, xy: tuple[float, float], category: str) -> float:
        """Shortest navigable path length (m) from xy to the nearest instance of category.

        "To an instance" means to the nearest navigable point next to its footprint, the
        success criterion's reference; inf when none is reachable.
        """
        ...

    def sample_navigable(self, rng: np.random.Generator) -> tuple[float, float]:
        """A random navigable point of the current scene."""
        ...

    def top_down_map(self) -> OccupancyGrid:
        """The scene's ground-truth occupancy (0 free, 100 obstacle) for plots and checks."""
        ...

    def close(self) -> None: ...


def category_index(category: str) -> int:
    """Index of a category in CATEGORIES (the semantic image's values)."""
    return CATEGORIES.index(category)
