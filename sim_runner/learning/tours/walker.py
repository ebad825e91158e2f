"""Synthetic tours (seed S2.3): shortest-path walks with random actions, 4-view panoramas.

A tour joins two random navigable points of a house whose ground-truth geodesic distance lies
in [min_dist_m, max_dist_m]. The agent starts at the first with a random heading and follows
the shortest path to the second with the 4-action body: at each step the planner's action, or
with probability random_action_prob a uniformly random one of the 3 body actions; the next
step replans from wherever the agent is. The planner is service.planning.next_action (the
action-sequence search of the agent's low-level policy) on one fast-marching field per tour
toward the goal, over the house's navigable cells less the slivers no 30-degree heading can
follow (planning_mask); where a bump leaves the agent off that mask, the same search runs on
the env's own collision sweep (planner_action). Every step records the panorama (front, left,
back, right) and the ground truth beside it: detections, visible fractions, geodesic
distances. With random_action_prob 0.5 in E_train houses the same generator gives the active
frames, with their true actions, for the inverse model.

Here: the walker (planner_action, walk_tour), each step's records (panorama, view_distances,
detections), the generation (generate_tours, write_tours of a TourConfig; a job per house).
Files and load_tours: sim_runner.learning.tours.data; the command: sim_runner.commands.tours."""

from __future__ import annotations

import functools
import math
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from client.vocabulary import CATEGORIES, FORWARD_STEP_M, MOVE_ACTIONS, TURN_RAD
from service.planning import distance_field, next_action, sample_field
from sim_runner.detector import GroundTruthDetector
from sim_runner.embedded import EmbeddedEnv
from sim_runner.learning.house_views import HouseViews
from sim_runner.learning.tours.data import (
    VIEWS,
    clear_dataset,
    concat_steps,
    shard_layout,
    shard_name,
    write_manifest,
    write_shard,
)
from sim_runner.learning.tours.worlds import TourWorld, world_classes
from sim_runner.nav_env import AgentState, Observation, SimCamera

DEFAULT_CAMERA = SimCamera()
GOAL_RADIUS_M = 0.5  # a tour ends when the goal is this close (geodesic)
VIEW_REACH_M = 1.5  # geodesic_view looks this far along each view direction
_SNAP_CELLS = 6  # how far off the planning mask the agent may stray, in cells
_MAX_TURNS = 6  # the action search's longest turn sequence (next_action's default)
_PLAN_OPENING = 5  # cells: navigable slivers narrower than this are not planned through


@dataclass(frozen=True)
class TourConfig(HouseViews):
    """Every option of a generation run (recorded in manifest["config"]): the houses (HouseViews;
    look_noise, world, world_control, paint_draw: the embedded houses'), then the tours' own."""

    split: str = "video"
    tours_per_house: int = 4
    min_dist_m: float = 3.0
    max_dist_m: float = 10.0
    max_steps: int = 80
    random_action_prob: float = 0.2
    camera: SimCamera = DEFAULT_CAMERA
    goal_radius_m: float = GOAL_RADIUS_M
    max_pair_tries: int = 100
    world_control: str | None = None
    paint_draw: int = 0


# ---- one tour ---------------------------------------------------------------------------------


@dataclass
class TourWalk:
    """One tour's poses and actions, T steps: xy (T, 2) float64 metres, heading (T,) float64
    radians, action (T,) int8 into MOVE_ACTIONS (-1 on the last step), random_action (T,)
    bool, frames the T front views; reached: it ended within goal_radius_m of the goal."""

    xy: np.ndarray
    heading: np.ndarray
    action: np.ndarray
    random_action: np.ndarray
    frames: list[Observation]
    reached: bool


def _to_rc(env: TourWorld, xy: tuple[float, float]) -> tuple[float, float]:
    ox, oy = env.mask_origin_xy()
    return (xy[1] - oy) / env.resolution_m, (xy[0] - ox) / env.resolution_m


def straight_reach(
    env: TourWorld, xy: tuple[float, float], angle: float, dist_m: float = FORWARD_STEP_M
) -> float:
    """Metres the agent's disk can travel from xy along angle (radians CCW from +x), up to
    dist_m: the env's own forward-move sweep (EmbeddedEnv.reach; habitat's step filter)."""
    return env.reach(xy, angle, dist_m)


def planning_mask(env: TourWorld) -> np.ndarray:
    """(H, W) bool: the current house's navigable cells less the slivers narrower than
    _PLAN_OPENING cells, where the ground-truth grid lets the disk's centre squeeze between
    two pieces of furniture along one row but no 30-degree heading can follow."""
    nav = env.navigable_mask().astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_PLAN_OPENING, _PLAN_OPENING))
    return cv2.morphologyEx(nav, cv2.MORPH_OPEN, kernel).astype(bool)


def _on(mask: np.ndarray, rc: tuple[float, float]) -> bool:
    i, j = math.floor(rc[0]), math.floor(rc[1])
    return 0 <= i < mask.shape[0] and 0 <= j < mask.shape[1] and bool(mask[i, j])


def sample_endpoints(
    env: TourWorld, mask: np.ndarray, rng: np.random.Generator, config: TourConfig
) -> tuple[tuple[float, float], tuple[float, float], np.ndarray] | None:
    """Uniform random (start, goal) navigable points of the current house on mask (the
    planning_mask) with the geodesic between them over mask in [min_dist_m, max_dist_m], by
    rejection (max_pair_tries pairs), and the (H, W) field of metres to the goal; None when no
    pair qualified."""
    for _ in range(config.max_pair_tries):
        start, goal = env.sample_navigable(rng), env.sample_navigable(rng)
        start_rc, goal_rc = _to_rc(env, start), _to_rc(env, goal)
        if not (_on(mask, start_rc) and _on(mask, goal_rc)):
            continue
        field = distance_field(mask, np.array([goal_rc]), env.resolution_m)
        if config.min_dist_m <= sample_field(field, start_rc) <= config.max_dist_m:
            return start, goal, field
    return None


def _planning_point(mask: np.ndarray, rc: tuple[float, float]) -> tuple[tuple[float, float], float]:
    """The point the planner searches from, and its gap to rc (cells): rc itself on the
    planning mask, else the nearest cell centre of the mask (a bump or a random move can leave
    the disk's centre just off it, where the field is undefined)."""
    if _on(mask, rc):
        return rc, 0.0
    i, j, k = math.floor(rc[0]), math.floor(rc[1]), _SNAP_CELLS
    i0, j0 = max(i - k, 0), max(j - k, 0)
    ii, jj = np.nonzero(mask[i0 : i + k + 1, j0 : j + k + 1])
    if ii.size == 0:
        return rc, 0.0
    rows, cols = ii + i0 + 0.5, jj + j0 + 0.5
    gaps = np.hypot(rows - rc[0], cols - rc[1])
    best = int(np.argmin(gaps))
    return (float(rows[best]), float(cols[best])), float(gaps[best])


def _to_goal(env: TourWorld, mask: np.ndarray, field: np.ndarray, xy: tuple[float, float]) -> float:
    """Metres from xy to the goal: the field at the planning point plus the gap to it."""
    point, gap = _planning_point(mask, _to_rc(env, xy))
    return sample_field(field, point) + gap * env.resolution_m


def planner_action(
    env: TourWorld,
    mask: np.ndarray,
    field: np.ndarray,
    xy: tuple[float, float],
    heading: float,
) -> int:
    """The planner's body action (index into MOVE_ACTIONS) at pose (xy metres, heading rad).

    On the mask: service.planning.next_action on field and mask. Off it (a bump or a random
    move left the disk's centre against furniture), or when the disk could not carry the
    planned forward move half way: the same search with the env's collision sweep from the
    true pose as the validity test, each reached point scored by _to_goal; when no sequence
    gets closer, the first action toward the longest free sweep.
    """
    point, gap = _planning_point(mask, _to_rc(env, xy))
    if gap == 0.0:
        step_cells = FORWARD_STEP_M / env.resolution_m
        name = next_action(field, mask, point, heading, step_cells, TURN_RAD)
        if name != "move_forward" or straight_reach(env, xy, heading) >= 0.5 * FORWARD_STEP_M:
            return MOVE_ACTIONS.index(name)
    best_score, best, longest, longest_reach = _to_goal(env, mask, field, xy), None, 0, -1.0
    for turns in range(_MAX_TURNS + 1):
        for sign, action in ((1, 1), (-1, 2)):
            if turns == 0 and sign < 0:
                continue
            angle = heading + sign * turns * TURN_RAD
            reach = straight_reach(env, xy, angle)
            first = 0 if turns == 0 else action
            if reach > longest_reach:
                longest, longest_reach = first, reach
            if reach < 0.5 * FORWARD_STEP_M:
                continue
            end = (xy[0] + reach * math.cos(angle), xy[1] + reach * math.sin(angle))
            score = _to_goal(env, mask, field, end)
            if score < best_score:
                best_score, best = score, first
    return longest if best is None else best


def walk_tour(
    env: TourWorld,
    mask: np.ndarray,
    start_xy: tuple[float, float],
    field: np.ndarray,
    rng: np.random.Generator,
    config: TourConfig,
) -> TourWalk:
    """Drive from start_xy (metres, random heading) down field (metres to the goal over mask,
    the planning_mask of the current house): planner actions, each replaced with probability
    random_action_prob by a uniformly random body action. Ends within goal_radius_m of the
    goal or after max_steps steps."""
    obs = env.reset(AgentState(*start_xy, float(rng.uniform(-math.pi, math.pi))))
    xy, heading, actions, randoms, frames = [], [], [], [], []
    reached = False
    for t in range(config.max_steps):
        s = env.state
        xy.append(s.xy)
        heading.append(s.heading_rad)
        frames.append(obs.made())  # kept for the whole walk: its image now, not its recipe
        reached = _to_goal(env, mask, field, s.xy) <= config.goal_radius_m
        if reached or t == config.max_steps - 1:
            actions.append(-1)
            randoms.append(False)
            break
        is_random = bool(rng.random() < config.random_action_prob)
        if is_random:
            action = int(rng.integers(len(MOVE_ACTIONS)))
        else:
            action = planner_action(env, mask, field, s.xy, s.heading_rad)
        actions.append(action)
        randoms.append(is_random)
        obs = env.step(MOVE_ACTIONS[action]).observation
    return TourWalk(
        xy=np.asarray(xy, np.float64).reshape(-1, 2),
        heading=np.asarray(heading, np.float64),
        action=np.asarray(actions, np.int8),
        random_action=np.asarray(randoms, bool),
        frames=frames,
        reached=reached,
    )


# ---- what each step records -------------------------------------------------------------------


def _geodesics(env: TourWorld, xy: tuple[float, float]) -> np.ndarray:
    """(C,) ground-truth geodesic metres from xy to each of the world's classes (inf if none)."""
    return np.array([env.geodesic_distance(xy, c) for c in world_classes(env)])


def view_distances(env: TourWorld, xy: tuple[float, float], heading: float) -> np.ndarray:
    """(V, C) value distance of each view direction: |p_v - xy| + geodesic(p_v, c), p_v the
    farthest point within VIEW_REACH_M along heading + v * 90 deg that the disk reaches."""
    out = np.empty((VIEWS, len(world_classes(env))))
    for v in range(VIEWS):
        angle = heading + v * math.pi / 2
        reach = straight_reach(env, xy, angle, VIEW_REACH_M)
        p = (xy[0] + reach * math.cos(angle), xy[1] + reach * math.sin(angle))
        out[v] = reach + _geodesics(env, p)
    return out


def visible_fractions(obs: Observation, count: int = len(CATEGORIES)) -> np.ndarray:
    """(count,) fraction of the view's pixels showing each of count classes (noise-free)."""
    sem = obs.semantic[obs.semantic >= 0].astype(np.intp)
    return np.bincount(sem, minlength=count)[:count] / obs.semantic.size


def detector_scores(
    detector: GroundTruthDetector, obs: Observation, rng: np.random.Generator
) -> np.ndarray:
    """(C,) the detector's max score per class (its classes) in the view, 0 where none."""
    scores = np.zeros(len(detector.classes))
    for d in detector.detect(obs, rng):
        k = detector.classes.index(d.category)
        scores[k] = max(scores[k], d.score)
    return scores


def panorama(
    env: TourWorld, front: Observation, xy: tuple[float, float], heading: float
) -> list[Observation]:
    """The V views at a pose, front first (the frame the env already rendered)."""
    return [front, *(env.view(xy, heading + v * math.pi / 2) for v in range(1, VIEWS))]


# ---- one house, one shard ---------------------------------------------------------------------


@dataclass(frozen=True)
class _HouseJob:
    position: int  # index into the run's scene list: the shard number and the seed's key
    scene_id: str
    path: str
    config: TourConfig


_env: TourWorld | None = None


def embedded_world(config: TourConfig) -> Callable[[], TourWorld]:
    """The default world: the embedded houses of config's split (picklable, for workers)."""
    counts = {config.split: config.houses} if config.houses is not None else None
    return functools.partial(
        EmbeddedEnv,
        camera=config.camera,
        houses_per_split=counts,
        cache_houses=1,
        look_noise=config.look_noise,
        world=config.world,
        world_control=config.world_control,
        paint_draw=config.paint_draw,
    )


def _init_worker(make_world: Callable[[], TourWorld]) -> None:
    global _env
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _env = make_world()


def house_tours(env: TourWorld, job: _HouseJob) -> tuple[dict[str, np.ndarray], int]:
    """All tours of one house: the shard's arrays (N steps, as shard_layout lists them) and how
    many tours reached their goal."""
    config = job.config
    walk_seed, det_seed = np.random.SeedSequence([config.seed, job.position]).spawn(2)
    rng, det_rng = np.random.default_rng(walk_seed), np.random.default_rng(det_seed)
    classes = world_classes(env)
    detector = GroundTruthDetector(classes=classes)
    env.load(job.scene_id)
    mask = planning_mask(env)
    layout = shard_layout(config.camera, classes)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in layout}
    reached = 0
    for k in range(config.tours_per_house):
        endpoints = sample_endpoints(env, mask, rng, config)
        if endpoints is None:
            continue
        start, _, field = endpoints
        walk = walk_tour(env, mask, start, field, rng, config)
        reached += walk.reached
        n = len(walk.action)
        rgb = np.empty((n, VIEWS, config.camera.height, config.camera.width, 3), np.uint8)
        det = np.empty((n, VIEWS, len(classes)), np.float32)
        visible = np.empty_like(det)
        poses = [(float(x), float(y)) for x, y in walk.xy]
        for t, (xy, h) in enumerate(zip(poses, walk.heading.tolist())):
            for v, obs in enumerate(panorama(env, walk.frames[t], xy, h)):
                rgb[t, v] = obs.rgb
                det[t, v] = detector_scores(detector, obs, det_rng)
                visible[t, v] = visible_fractions(obs, len(classes))
        parts["rgb"].append(rgb)
        parts["tour"].append(np.full(n, job.position * config.tours_per_house + k, np.int32))
        parts["t"].append(np.arange(n, dtype=np.int16))
        parts["xy"].append(walk.xy)
        parts["heading"].append(walk.heading)
        parts["action"].append(walk.action)
        parts["random_action"].append(walk.random_action)
        parts["det_score"].append(det)
        parts["visible"].append(visible)
        parts["geodesic"].append(np.stack([_geodesics(env, p) for p in poses]))
        parts["geodesic_view"].append(
            np.stack([view_distances(env, p, h) for p, h in zip(poses, walk.heading)])
        )
    return {k: concat_steps(v, *layout[k]) for k, v in parts.items()}, reached


def _run_house(job: _HouseJob) -> dict[str, Any]:
    """Generate and write one shard (in the worker's world); its manifest entry."""
    assert _env is not None, "the worker's world is made by _init_worker"
    arrays, reached = house_tours(_env, job)
    return write_shard(job.path, job.scene_id, arrays, reached)


# ---- every house, then the manifest -----------------------------------------------------------


def generate_tours(
    out_dir: str | Path,
    split: str = "video",
    houses: int | None = None,
    tours_per_house: int = 4,
    min_dist_m: float = 3.0,
    max_dist_m: float = 10.0,
    max_steps: int = 80,
    random_action_prob: float = 0.2,
    camera: SimCamera = DEFAULT_CAMERA,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    world: Callable[[], TourWorld] | None = None,
    world_info: dict[str, Any] | None = None,
    look_noise: float = 0.0,
    house_world: str = "classic",
) -> dict[str, Any]:
    """Write a tours dataset for the first `houses` scenes of split (all by default) to out_dir
    and return its manifest. The same arguments give the same arrays for any `workers`
    (per-house seeds from (seed, house position)); one spawn-context process per worker.

    world: a picklable factory of the simulator to walk in (default: the embedded houses);
    world_info: what to record of it in the manifest's config (its "simulator" and data);
    look_noise, house_world: the embedded houses' look noise and world (generate_house).
    """
    config = TourConfig(
        split=split,
        houses=houses,
        tours_per_house=tours_per_house,
        min_dist_m=min_dist_m,
        max_dist_m=max_dist_m,
        max_steps=max_steps,
        random_action_prob=random_action_prob,
        camera=camera,
        seed=seed,
        look_noise=look_noise,
        world=house_world,
    )
    return write_tours(out_dir, config, workers, progress, world, world_info)


def write_tours(
    out_dir: str | Path,
    config: TourConfig,
    workers: int = 1,
    progress: bool = True,
    world: Callable[[], TourWorld] | None = None,
    world_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """generate_tours with its options in a TourConfig (as the ``tours`` command reads them)."""
    if not 0.0 <= config.random_action_prob <= 1.0:
        raise ValueError(f"random_action_prob must be in [0, 1], got {config.random_action_prob}")
    if not 0.0 <= config.min_dist_m <= config.max_dist_m:
        raise ValueError(
            f"need 0 <= min_dist_m <= max_dist_m, got {config.min_dist_m}, {config.max_dist_m}"
        )
    houses = config.houses
    if config.max_steps < 1 or config.tours_per_house < 0 or (houses or 0) < 0:
        raise ValueError("max_steps must be >= 1, tours_per_house and houses >= 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # A rerun replaces the dataset: drop the old one's files first, the manifest last written.
    clear_dataset(out)
    make_world = world or embedded_world(config)
    lister = make_world()
    scenes, classes = lister.scenes(config.split)[:houses], world_classes(lister)
    lister.close()
    jobs = [_HouseJob(i, s, str(out / shard_name(i)), config) for i, s in enumerate(scenes)]
    t0 = time.perf_counter()
    shards = _run_jobs(jobs, workers, progress, make_world)
    info = world_info or {"simulator": "embedded"}
    run_config = {**asdict(config), **info, "workers": workers}
    wall_s = time.perf_counter() - t0
    return write_manifest(
        out, config.split, scenes, config.camera, run_config, config.seed, shards, wall_s, classes
    )


def _run_jobs(
    jobs: list[_HouseJob],
    workers: int,
    progress: bool,
    make_world: Callable[[], TourWorld],
) -> list[dict[str, Any]]:
    """Manifest entries of the jobs in job order; tqdm over houses, steps/s in the postfix."""
    bar = tqdm(total=len(jobs), desc="tours", unit="house", disable=not progress)
    entries: dict[int, dict[str, Any]] = {}
    t0 = time.perf_counter()

    def done(position: int, entry: dict[str, Any]) -> None:
        entries[position] = entry
        steps = sum(e["steps"] for e in entries.values())
        bar.update(1)
        bar.set_postfix(steps=steps, steps_per_s=f"{steps / (time.perf_counter() - t0):.1f}")

    try:
        if workers <= 1:
            global _env
            _init_worker(make_world)
            for job in jobs:
                done(job.position, _run_house(job))
            _env = None
        else:
            # spawn, not fork: the parent may hold threads (the progress bar) a fork would copy.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                max_workers=workers,
                mp_context=context,
                initializer=_init_worker,
                initargs=(make_world,),
            ) as pool:
                futures = {pool.submit(_run_house, job): job.position for job in jobs}
                for future in as_completed(futures):
                    done(futures[future], future.result())
    finally:
        bar.close()
    return [entries[j.position] for j in jobs]
