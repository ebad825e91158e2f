"""EmbeddedEnv: the NavEnv of procedural houses, raycast sensors and a disk-shaped agent.

Scenes are "embedded/<split>/<index>", the index-th house seed of the split (split_seeds), or
"embedded/seed/<seed>", any house by its seed (the split "seeds:START:COUNT").
Forward moves are swept in sub-steps against the ground-truth grid and stop at the last point
where the agent's disk touches nothing; geodesic distances come from one fast-marching field
per (scene, category) over the cells the agent's centre may occupy.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import cv2
import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import ACTIONS, CATEGORIES, FORWARD_STEP_M, TURN_RAD
from service.planning import distance_field, inflation_kernel, sample_field, traversible_mask
from sim_runner import nav_env
from sim_runner.embedded.generate import generate_house
from sim_runner.embedded.house import SPLIT_BASES, TARGET_MARGIN_M, House
from sim_runner.embedded.looks import DEFAULT_WORLD, check_world
from sim_runner.embedded.render import render
from sim_runner.embedded.world_controls import (
    apply_world_control,
    check_paint_draw,
    check_world_control,
    recolour_target,
)
from sim_runner.nav_env import AgentState, ObjectInstance, Observation, SimCamera, StepResult

DEFAULT_HOUSES_PER_SPLIT = {"train": 40, "val": 20, "test": 20, "video": 120}
# Forward moves are checked every centimetre, then the contact point is found by bisection.
_SUBSTEP_M = 0.01
_BISECTIONS = 8
# Farthest a target's "next to it" ring may widen when furniture hems it in, metres.
_MAX_RING_M = 1.0


class _Scene:
    """A loaded house with what the agent needs from it: obstacles, navigable cells, fields."""

    def __init__(self, scene_id: str, house: House, agent_radius_m: float):
        self.scene_id = scene_id
        self.house = self.base_house = house  # base_house: before a per-episode control
        self.res = house.resolution_m
        self.agent_radius_m = agent_radius_m
        self.occupied = house.height > 0
        grid = house.occupancy_grid()
        reachable = traversible_mask(grid, agent_radius_m) & (house.room >= 0)
        # Keep the largest 4-connected piece: every navigable cell reaches every other.
        n, labels = cv2.connectedComponents(reachable.astype(np.uint8), connectivity=4)
        if n > 2:
            sizes = np.bincount(labels.ravel())[1:]
            reachable = labels == 1 + int(np.argmax(sizes))
        self.navigable = reachable
        self.navigable_cells = np.argwhere(reachable)
        self._fields: dict[str, np.ndarray] = {}

    def field(self, category: str) -> np.ndarray:
        """(H, W) geodesic metres to the nearest instance of category (cached)."""
        if category not in self._fields:
            sources = self._sources(category)
            if len(sources) == 0:
                self._fields[category] = np.full(self.navigable.shape, np.inf)
            else:
                self._fields[category] = distance_field(self.navigable, sources, self.res)
        return self._fields[category]

    def _sources(self, category: str) -> np.ndarray:
        """(K, 2) continuous (row, col) centres of the navigable cells next to each instance:
        within TARGET_MARGIN_M + agent radius of its footprint, wider when that ring is empty."""
        house, res = self.house, self.res
        h, w = self.navigable.shape
        cells = []
        for obj in house.objects:
            if obj.category != category:
                continue
            r0, c0, r1, c1 = obj.bbox_rc
            footprint = house.instance[r0:r1, c0:c1] == obj.id
            radius = self.agent_radius_m + TARGET_MARGIN_M
            while radius <= _MAX_RING_M + 1e-9:
                kernel = inflation_kernel(radius / res)
                k = kernel.shape[0] // 2
                i0, j0 = max(r0 - k, 0), max(c0 - k, 0)
                i1, j1 = min(r1 + k, h), min(c1 + k, w)
                mask = np.zeros((i1 - i0, j1 - j0), np.uint8)
                mask[r0 - i0 : r1 - i0, c0 - j0 : c1 - j0] = footprint
                near = cv2.dilate(mask, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
                ring = np.argwhere(near.astype(bool) & self.navigable[i0:i1, j0:j1])
                if len(ring):
                    cells.append(ring + np.array([i0, j0]))
                    break
                radius += 0.1
        if not cells:
            return np.zeros((0, 2))
        return np.unique(np.concatenate(cells), axis=0) + 0.5

    def disk_free(self, points_rc: np.ndarray) -> np.ndarray:
        """(P,) bool: whether the agent's disk at each continuous (row, col) point touches no
        occupied cell (and lies on the grid)."""
        r = self.agent_radius_m / self.res
        h, w = self.occupied.shape
        i0 = max(math.floor(points_rc[:, 0].min() - r) - 1, 0)
        j0 = max(math.floor(points_rc[:, 1].min() - r) - 1, 0)
        i1 = min(math.ceil(points_rc[:, 0].max() + r) + 2, h)
        j1 = min(math.ceil(points_rc[:, 1].max() + r) + 2, w)
        on_grid = (
            (points_rc[:, 0] - r >= 0)
            & (points_rc[:, 1] - r >= 0)
            & (points_rc[:, 0] + r <= h)
            & (points_rc[:, 1] + r <= w)
        )
        bi, bj = np.nonzero(self.occupied[i0:i1, j0:j1])
        if bi.size == 0:
            return on_grid
        # Distance from each point to each occupied cell's square [i, i+1) x [j, j+1).
        ci, cj = bi + i0 + 0.5, bj + j0 + 0.5
        gi = np.maximum(np.abs(points_rc[:, 0, None] - ci[None, :]) - 0.5, 0.0)
        gj = np.maximum(np.abs(points_rc[:, 1, None] - cj[None, :]) - 0.5, 0.0)
        clear = np.hypot(gi, gj).min(axis=1) >= r - 1e-9
        return clear & on_grid


class EmbeddedEnv:
    """NavEnv over procedural houses (sim_runner.embedded.house), raycast sensors.

    camera: the sensor; agent_radius_m: the disk that collides and the inflation of the
    geodesic fields; resolution_m: house grid cell size; houses_per_split: overrides of
    DEFAULT_HOUSES_PER_SPLIT; cache_houses: scenes kept loaded (least recently used dropped);
    look_noise: the probability that a room looks like a random room type (generate_house);
    world: which looks the houses have, one of WORLDS ("classic": each room type its own paint,
    "contents": rooms told by their furniture; generate_house); world_control: one of
    sim_runner.embedded.world_controls.WORLD_CONTROLS, or None; paint_draw: which repaint
    ``paint-swap`` draws (0: the evaluation's; others: the repainted twins' further paints).
    """

    name = "embedded"
    #: Within 1 m (geodesic) of the nearest navigable point beside an instance.
    success = nav_env.SuccessCriterion()

    def __init__(
        self,
        camera: SimCamera | None = None,
        agent_radius_m: float = 0.18,
        resolution_m: float = 0.05,
        houses_per_split: dict[str, int] | None = None,
        cache_houses: int = 8,
        look_noise: float = 0.0,
        world: str = DEFAULT_WORLD,
        world_control: str | None = None,
        paint_draw: int = 0,
    ):
        if not (math.isfinite(agent_radius_m) and agent_radius_m > 0):
            raise ValueError(f"agent_radius_m must be > 0, got {agent_radius_m}")
        self.camera = camera or SimCamera()
        self.agent_radius_m = agent_radius_m
        self.resolution_m = resolution_m
        self.houses_per_split = dict(DEFAULT_HOUSES_PER_SPLIT)
        for split, count in (houses_per_split or {}).items():
            if split not in SPLIT_BASES:
                raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_BASES)}")
            self.houses_per_split[split] = int(count)
        if not (0.0 <= look_noise <= 1.0):
            raise ValueError(f"look_noise must be in [0, 1], got {look_noise}")
        self.look_noise = float(look_noise)
        self.world = check_world(world)
        if world != "classic" and look_noise > 0:
            raise ValueError("look_noise applies to the classic world only")
        self.world_control = check_world_control(world_control)
        self.paint_draw = check_paint_draw(paint_draw)
        if self.paint_draw and self.world_control != "paint-swap":
            raise ValueError("paint_draw chooses a repaint: it needs world_control 'paint-swap'")
        self.cache_houses = max(1, int(cache_houses))
        self._cache: OrderedDict[str, _Scene] = OrderedDict()
        self._scene: _Scene | None = None
        self._x = self._y = self._heading0 = 0.0
        self._turns = 0
        self._placed = False

    # -- scenes ------------------------------------------------------------------------------

    def scenes(self, split: str) -> list[str]:
        """Scene ids of a split: "embedded/<split>/<index>" for a named one ("train", "val",
        "test", "video"), "embedded/seed/<seed>" for "seeds:START:COUNT"."""
        seeds = nav_env.seed_range(split)
        if seeds is not None:
            return [f"embedded/seed/{s}" for s in seeds]
        if split not in self.houses_per_split:
            raise ValueError(
                f"unknown split {split!r}; expected one of {sorted(SPLIT_BASES)} "
                "or seeds:START:COUNT"
            )
        return [f"embedded/{split}/{i:04d}" for i in range(self.houses_per_split[split])]

    @staticmethod
    def scene_seed(scene_id: str) -> int:
        """The house seed of a scene id."""
        parts = scene_id.split("/")
        named = len(parts) == 3 and parts[1] in (*SPLIT_BASES, "seed")
        if not named or parts[0] != "embedded" or not parts[2].isdigit():
            raise ValueError(f"not an embedded scene id: {scene_id!r}")
        if parts[1] == "seed":
            if not 0 <= int(parts[2]) < 2**31:
                raise ValueError(f"house seed out of range: {scene_id!r}")
            return int(parts[2])
        index = int(parts[2])
        if not 0 <= index < 1_000_000:
            raise ValueError(f"scene index out of range: {scene_id!r}")
        return SPLIT_BASES[parts[1]] + index

    def load(self, scene_id: str) -> None:
        """Make scene_id current, generating its house unless it is cached."""
        if self._scene is not None and self._scene.scene_id == scene_id:
            return
        scene = self._cache.pop(scene_id, None)
        if scene is None:
            seed = self.scene_seed(scene_id)
            house = generate_house(seed, self.resolution_m, self.look_noise, self.world)
            house = apply_world_control(house, self.world_control, self.paint_draw)
            scene = _Scene(scene_id, house, self.agent_radius_m)
        self._remember(scene)

    def load_house(self, house: House, scene_id: str = "embedded/custom") -> None:
        """Make a given house current (tests, hand-made rooms); replaces a cached scene_id."""
        self._cache.pop(scene_id, None)
        house = apply_world_control(house, self.world_control, self.paint_draw)
        self._remember(_Scene(scene_id, house, self.agent_radius_m))

    def set_episode_target(self, category: str) -> None:
        """Under ``recolour-target``: draw the current house's objects of category in another
        kind's looks until the next call (the agent calls it at each episode's start); under
        any other world control, nothing."""
        if self.world_control == "recolour-target":
            scene = self._current()
            scene.house = recolour_target(scene.base_house, category)

    def _remember(self, scene: _Scene) -> None:
        self._cache[scene.scene_id] = scene
        while len(self._cache) > self.cache_houses:
            self._cache.popitem(last=False)
        self._scene = scene
        self._placed = False

    @property
    def house(self) -> House:
        """The current scene's house."""
        return self._current().house

    def _current(self) -> _Scene:
        if self._scene is None:
            raise RuntimeError("no scene loaded: call load() first")
        return self._scene

    # -- the agent ---------------------------------------------------------------------------

    @property
    def state(self) -> AgentState:
        """The agent's pose; (0, 0, 0) until the first reset (it must not raise: a Protocol
        isinstance check reads it)."""
        return AgentState(self._x, self._y, self._heading())

    def _heading(self) -> float:
        # Turns are counted, not accumulated, so 12 turns bring the heading back exactly.
        return math.remainder(self._heading0 + self._turns * TURN_RAD, 2.0 * math.pi)

    def _to_rc(self, x: float, y: float) -> tuple[float, float]:
        ox, oy = self._current().house.origin_xy
        return (y - oy) / self.resolution_m, (x - ox) / self.resolution_m

    def reset(self, start: AgentState) -> Observation:
        """Place the agent at start; ValueError if its disk would touch an obstacle there."""
        scene = self._current()
        rc = np.array([self._to_rc(start.x, start.y)])
        if not scene.disk_free(rc)[0]:
            raise ValueError(
                f"start ({start.x:.3f}, {start.y:.3f}) is not free for an agent of radius "
                f"{self.agent_radius_m} m"
            )
        self._x, self._y = float(start.x), float(start.y)
        self._heading0, self._turns = float(start.heading_rad), 0
        self._placed = True
        return self.observe()

    def observe(self) -> Observation:
        """The current frame (as the last reset or step returned it)."""
        if not self._placed:
            raise RuntimeError("the agent is not placed: call reset() first")
        s = self.state
        return render(self._current().house, s.x, s.y, s.heading_rad, self.camera)

    def step(self, action: str) -> StepResult:
        """One action: move_forward 0.25 m (stopping at contact), turn 30 degrees, or stop."""
        if action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")
        if not self._placed:
            raise RuntimeError("the agent is not placed: call reset() first")
        collided, moved = False, 0.0
        if action == "turn_left":
            self._turns += 1
        elif action == "turn_right":
            self._turns -= 1
        elif action == "move_forward":
            moved, collided = self._forward(FORWARD_STEP_M)
        return StepResult(self.observe(), self.state, collided, moved)

    def _forward(self, distance_m: float) -> tuple[float, bool]:
        """Sweep the disk forward; move to the last free point. (metres moved, collided)."""
        heading = self._heading()
        moved = self.reach((self._x, self._y), heading, distance_m)
        self._x += moved * math.cos(heading)
        self._y += moved * math.sin(heading)
        return moved, moved < distance_m

    def reach(self, xy: tuple[float, float], angle_rad: float, distance_m: float) -> float:
        """Metres the agent's disk can travel from xy (metres) along angle_rad (CCW from +x),
        up to distance_m: swept in 1 cm sub-steps, then bisected to the contact point. The
        collision check of every forward move; planners may probe with it too."""
        scene = self._current()
        start = np.array(self._to_rc(*xy))
        step = np.array([math.sin(angle_rad), math.cos(angle_rad)]) * distance_m
        step /= self.resolution_m
        n = max(1, math.ceil(distance_m / _SUBSTEP_M))
        fractions = np.arange(1, n + 1) / n
        free = scene.disk_free(start + fractions[:, None] * step)
        if free.all():
            return distance_m
        first_blocked = int(np.argmin(free))
        lo = fractions[first_blocked - 1] if first_blocked > 0 else 0.0
        hi = fractions[first_blocked]
        for _ in range(_BISECTIONS):
            m = 0.5 * (lo + hi)
            if scene.disk_free((start + m * step)[None, :])[0]:
                lo = m
            else:
                hi = m
        return float(lo) * distance_m

    # -- ground truth ------------------------------------------------------------------------

    def objects(self) -> list[ObjectInstance]:
        """The current scene's target objects (ids as in the instance image)."""
        return [
            ObjectInstance(o.id, o.category, o.center_xy)
            for o in self._current().house.objects
            if o.category is not None
        ]

    def geodesic_distance(self, xy: tuple[float, float], category: str) -> float:
        """Shortest navigable path (m) from xy to the nearest navigable point next to an
        instance of category; inf when none is reachable or category is absent."""
        if category not in CATEGORIES:
            raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
        scene = self._current()
        field = scene.field(category)
        r, c = self._to_rc(*xy)
        value = sample_field(field, (r, c))
        if math.isfinite(value):
            return value
        # A point whose own cell is not navigable (the disk is free but the cell centre is too
        # close to a wall): the best neighbouring navigable cell plus the step to it.
        h, w = field.shape
        i, j = math.floor(r), math.floor(c)
        i0, i1, j0, j1 = max(i - 2, 0), min(i + 3, h), max(j - 2, 0), min(j + 3, w)
        if i1 <= i0 or j1 <= j0:
            return math.inf
        ii, jj = np.mgrid[i0:i1, j0:j1]
        gaps = np.hypot(ii + 0.5 - r, jj + 0.5 - c) * self.resolution_m
        return float(np.min(field[i0:i1, j0:j1] + gaps))

    def geodesic_field(self, category: str) -> np.ndarray:
        """(H, W) float64 geodesic metres from each navigable cell centre to the nearest
        instance of category (inf off the navigable cells), on the house grid (cached)."""
        if category not in CATEGORIES:
            raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
        return self._current().field(category)

    def sample_navigable(self, rng: np.random.Generator) -> tuple[float, float]:
        """A uniformly random navigable point (the agent's disk is free there)."""
        scene = self._current()
        cells = scene.navigable_cells
        if len(cells) == 0:
            raise RuntimeError(f"scene {scene.scene_id} has no navigable cell")
        i, j = cells[int(rng.integers(len(cells)))]
        r, c = i + rng.uniform(0.0, 1.0), j + rng.uniform(0.0, 1.0)
        if not scene.disk_free(np.array([[r, c]]))[0]:
            r, c = i + 0.5, j + 0.5
        ox, oy = scene.house.origin_xy
        return (ox + c * self.resolution_m, oy + r * self.resolution_m)

    def mask_origin_xy(self) -> tuple[float, float]:
        """World (x, y) metres of the corner of navigable_mask's cell (0, 0)."""
        return self._current().house.origin_xy

    def view(self, xy: tuple[float, float], heading_rad: float) -> Observation:
        """The frame at a pose, the agent left where it was."""
        return render(self._current().house, xy[0], xy[1], heading_rad, self.camera)

    def navigable_mask(self) -> np.ndarray:
        """(H, W) bool: cells the agent's centre may occupy, all reachable from each other."""
        return self._current().navigable

    def top_down_map(self) -> OccupancyGrid:
        """Ground-truth occupancy: 100 where anything stands (height > 0), 0 elsewhere."""
        return self._current().house.occupancy_grid()

    def close(self) -> None:
        self._cache.clear()
        self._scene = None
        self._placed = False
