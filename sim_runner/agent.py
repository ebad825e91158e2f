"""The navigating agent: an ordinary client of the server, driving one episode in a simulator.

At each semantic-reasoning location it scans (12 turns of 30 degrees), sends the panorama, the
detections and its map to ``next_goal``, and pursues the first feasible short-term goal with
``/v1/plan`` (the low-level policy of S1.2): control returns on reached, on the step budget
estimated from the first plan (ceil(2 d / 0.25 + 6)), or when the goal turns out infeasible or
much farther than planned. Between plans the agent follows the last plan's path with the
planner's own rule (turn toward the next waypoint until within half a turn of it, then move
forward where the inflated map lets it) and plans again when it must: after a collision, after
``replan_every`` actions, off the path, near its end, or when the map ahead stops being
traversible. The map is built from depth with ``client.mapping`` at every step; a blocked
forward move marks obstacle cells ahead. In a scene of several floors the map and the server
session are those of the floor the agent stands on (``sim_runner.floor_maps``).
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from client import ApiError, Client, PlanResult
from client.detections import Detection
from client.grid import OccupancyGrid
from client.mapping import (
    COLLISION_MIN_ADVANCE_M,
    MapperConfig,
    OccupancyMapper,
)
from client.vocabulary import DIRECTIONS, FORWARD_STEP_M, METHOD_LAMBDAS, TURN_RAD
from service.planning import segment_is_traversible, traversible_mask
from sim_runner.detector import GroundTruthDetector, ModuleDetector
from sim_runner.episode_log import EpisodeLog
from sim_runner.episodes import Episode, start_state
from sim_runner.floor_maps import FloorMaps, FloorSessions
from sim_runner.metrics import EpisodeRecord
from sim_runner.nav_env import NavEnv, Observation
from sim_runner.value_controls import control_values

_INFEASIBLE = ("NO_VALID_PATH", "GOAL_OCCUPIED", "GOAL_OUTSIDE_MAP", "START_OCCUPIED")
_OPPOSITE = {"turn_left": "turn_right", "turn_right": "turn_left"}


@dataclass(frozen=True)
class AgentConfig:
    """How the agent runs an episode."""

    method: str = "vlv"  # the records' label
    preset: str | None = None  # the server's scoring preset (None: method)
    stop: Literal["oracle", "policy", "none"] = "oracle"
    # Actions per episode, scan turns included; None: the simulator's (env.success.max_steps).
    max_steps: int | None = None
    plan_radius_m: float = 0.15  # obstacle inflation for planning (the body is 0.18 m)
    goal_tolerance_m: float = 0.25
    map_size_m: float = 40.0
    map_margin_m: float = 1.0  # uploads are cropped to the known area plus this
    # d_c per category for Policy Stop (from `calibrate`); missing: the server's default.
    stop_distances_m: dict[str, float] = field(default_factory=dict)
    # The ground-truth detector (the default), a module:function one, or None (no detections).
    detector: GroundTruthDetector | ModuleDetector | None = field(
        default_factory=GroundTruthDetector
    )
    image_format: str = "png"
    # Between plans the last plan's path is followed for at most this many actions (1: plan
    # after every action); sooner when off it by more than off_path_m, or within
    # waypoint_radius_m of its end.
    replan_every: int = 10
    off_path_m: float = 0.3
    waypoint_radius_m: float = FORWARD_STEP_M
    # Print the live view's address of this episode's session (eval --view); None: no episode.
    view_episode: str | None = None
    # A value control (sim_runner.value_controls): the agent scores each panorama with /v1/value
    # and sends the control's 12 values instead of the images; None: it sends the images.
    value_control: str | None = None
    # Where /v1/value is asked under a control (the untrained control's server); None: the
    # server the sessions run on.
    value_server: str | None = None
    # A method that weighs the value by zero (the two baselines) sends 12 zero values instead
    # of its images, so the server runs no model for it: its decisions are the same either
    # way. True: it sends the images all the same (the server scores them for nothing but the
    # live view's thumbnails). The watched episode (view_episode) always sends its images.
    images_for_baselines: bool = False


class EpisodeOver(Exception):
    """The episode ended: cause None is a success, else why it failed."""

    def __init__(self, cause: str | None) -> None:
        self.cause = cause  # None: success


@dataclass
class _Route:
    """The last plan's path, followed between plans.

    path_xy: (N, 2) world metres from the plan's start; radius_m: the obstacle inflation it was
    planned with; target: index of the next waypoint; actions: actions taken since the plan.
    """

    path_xy: np.ndarray
    radius_m: float
    target: int = 1
    actions: int = 0


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point p to the segment a-b (all (2,) world metres)."""
    ab = b - a
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0.0 else min(max(float((p - a) @ ab) / length2, 0.0), 1.0)
    return float(np.hypot(*(p - (a + t * ab))))


def episode_seed(episode: Episode, seed: int) -> int:
    """A per-episode seed that depends on the episode and the run seed, not on the worker."""
    digest = hashlib.sha256(f"{episode.episode_id}/{episode.scene_id}/{seed}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


class EpisodeController:
    """The agent's decisions and actions in one running episode: scan, ask the server for a
    goal, pursue it, follow plans; its account is kept in ``self.log`` (an EpisodeLog)."""

    def __init__(
        self,
        env: NavEnv,
        client: Client,
        config: AgentConfig,
        episode: Episode,
        seed: int,
        value_client: Client | None = None,
    ) -> None:
        """The episode started in env: loaded, reset to its start and mapped from there.
        client: the server the session runs on; value_client: where /v1/value is asked under
        a value control (None: client); seed: the run's (each episode derives its own)."""
        self.env = env
        self.client = client
        self.value_client = value_client or client
        self.cfg = config
        self.max_steps = config.max_steps or env.success.max_steps
        self.episode = episode
        self.seed = episode_seed(episode, seed)
        self.rng = np.random.default_rng(self.seed)
        # Its own stream: a control's draws leave the detector's noise as without it.
        self.control_rng = np.random.default_rng((self.seed, 1))
        self.log = EpisodeLog(episode, self.cfg.method, self.cfg.stop)
        t0 = time.perf_counter()
        self.env.load(episode.scene_id)
        if hasattr(self.env, "set_episode_target"):  # a world control of the embedded houses
            self.env.set_episode_target(episode.category)
        self.obs = self.env.reset(start_state(episode))
        self.log.add_time("render", t0)
        state = self.env.state
        self.log.path.append(state.xy)
        mapper_config = MapperConfig(
            camera_height_m=env.camera.height_m,
            size_m=config.map_size_m,
            agent_radius_m=env.agent_radius_m,
        )
        heights = env.floor_heights() if hasattr(env, "floor_heights") else []
        self.floors = FloorMaps(
            heights, lambda xy: OccupancyMapper(env.camera.intrinsics, mapper_config, center_xy=xy)
        )
        self.floors.select(state.floor_height_m, state.xy)
        self._integrate(self.obs)
        self.mapper.mark_visited(*state.xy)

    # --- acting -----------------------------------------------------------------------------

    def act(self, action: str) -> bool:
        """Execute one action, update the map and check for the end of the episode.

        Returns whether it was a forward move that collided."""
        if len(self.log.actions) >= self.max_steps:
            raise EpisodeOver("step_budget")
        before = self.env.state
        t0 = time.perf_counter()
        result = self.env.step(action)
        self.log.add_time("render", t0)
        self.log.actions.append(action)
        state = result.state
        self.log.path.append(state.xy)
        self.obs = result.observation
        t0 = time.perf_counter()
        self.floors.select(state.floor_height_m, state.xy)  # a level change switches maps
        collided = action == "move_forward" and result.moved_m < COLLISION_MIN_ADVANCE_M
        self.mapper.mark_visited(*state.xy)
        if collided:  # where the move stopped, facing as it was
            self.mapper.mark_collision(state.x, state.y, before.heading_rad)
        self._integrate(self.obs)
        self.log.add_time("mapping", t0)
        if self.cfg.stop == "oracle" and self.distance_to_goal() < self.env.success.distance_m:
            raise EpisodeOver(None)
        return collided

    @property
    def mapper(self) -> OccupancyMapper:
        """The map of the floor the agent stands on (sim_runner.floor_maps)."""
        return self.floors.mapper

    def _integrate(self, obs: Observation) -> None:
        s = self.env.state
        self.mapper.integrate(obs.depth, (s.x, s.y, s.heading_rad))

    def distance_to_goal(self) -> float:
        return self.env.geodesic_distance(self.env.state.xy, self.episode.category)

    def grid(self, *extra_xy: tuple[float, float]) -> OccupancyGrid:
        """The map cropped to what is known, keeping the agent and extra_xy on it."""
        t0 = time.perf_counter()
        g = self.mapper.crop_to_known(
            self.cfg.map_margin_m, include_xy=[self.env.state.xy, *extra_xy]
        )
        self.log.add_time("mapping", t0)
        return g

    # --- high level -------------------------------------------------------------------------

    def search(self) -> None:
        """Scan, ask for a goal, pursue it; until the episode ends."""
        cfg = self.cfg
        # A value control's label (vlv+shuffled) is not a server method: its sessions are vlv's.
        method = cfg.preset or ("vlv" if cfg.value_control else cfg.method)
        options = {"method": method, "policy_stop": cfg.stop == "policy"}
        if self.episode.category in cfg.stop_distances_m:
            options["stop_distance_m"] = cfg.stop_distances_m[self.episode.category]
        self.sessions = FloorSessions(
            lambda: self.client.create_session(
                self.episode.category, seed=self.seed, agent_radius_m=cfg.plan_radius_m, **options
            ),
            self.client.delete_session,
        )
        try:
            self.session = ""
            self.floor_session()
            feedback: str | None = None
            images, detections = self.scan()
            while True:
                state = self.env.state
                if self.floor_session():
                    feedback = None  # it was about the other floor's goal
                grid = self.grid()  # timed as mapping
                panorama = self.panorama(images)
                t0 = time.perf_counter()
                answer = self.client.next_goal(
                    self.session,
                    (state.x, state.y, state.heading_rad),
                    **panorama,
                    detections=detections,
                    grid=grid,
                    feedback=feedback,
                )
                self.log.add_time("http_next_goal", t0)
                # Inside it, on the server: decoding the map and images, the model, the policy.
                self.log.timings["model"] += answer.timings_ms.get("model", 0.0) / 1e3
                for stage in ("decode", "policy"):
                    self.log.timings[f"server_{stage}"] += answer.timings_ms.get(stage, 0.0) / 1e3
                if answer.action == "stop":
                    ok = self.distance_to_goal() < self.env.success.distance_m
                    raise EpisodeOver(None if ok else "stopped_too_far")
                if answer.action == "exhausted":
                    return
                feedback = self.pursue(answer.goals_xy)
                if feedback == "infeasible":
                    images = detections = None
                else:
                    images, detections = self.scan()
        finally:
            self.sessions.delete_all()

    def floor_session(self) -> bool:
        """Make self.session the one of the floor the agent stands on (sim_runner.floor_maps;
        made on first arrival); whether it changed."""
        session, made = self.sessions.session(self.floors.current)
        if made and self.cfg.view_episode == self.episode.episode_id:
            url = self.client.view_url(session)
            print(f"\nwatch episode {self.episode.episode_id}: {url}#follow", file=sys.stderr)
        changed, self.session = session != self.session, session
        return changed

    def panorama(self, images: list[np.ndarray] | None) -> dict[str, Any]:
        """next_goal's panorama: the images; under a value control its 12 values; for a
        method that weighs the value by zero, 12 zeros (AgentConfig.images_for_baselines)."""
        control = self.cfg.value_control
        if images is not None and control is None and self.value_unused():
            return {"values": [0.0] * DIRECTIONS}
        if images is None or control is None:
            return {"images": images}
        t0 = time.perf_counter()
        result = self.value_client.value(images)
        self.log.add_time("http_value", t0)
        values = control_values(control, result, self.episode.category, self.control_rng)
        return {"values": values.tolist()}

    def value_unused(self) -> bool:
        """Whether this episode's sessions weigh the value by zero and need no images scored."""
        cfg = self.cfg
        if cfg.images_for_baselines or cfg.view_episode == self.episode.episode_id:
            return False
        preset = cfg.preset or cfg.method
        return preset in METHOD_LAMBDAS and METHOD_LAMBDAS[preset][0] == 0.0

    def scan(self) -> tuple[list[np.ndarray], list[list[Detection]]]:
        """12 images at heading + i * 30 degrees (turning left), back to the start heading."""
        images, detections = [], []
        for i in range(DIRECTIONS):
            images.append(self.obs.rgb)
            detections.append(self.detect(self.obs))
            if i < DIRECTIONS - 1:
                self.act("turn_left")
        self.act("turn_left")  # the 12th turn faces the first direction again
        target = [
            [d.score, d.distance_m]
            for image in detections
            for d in image
            if d.category == self.episode.category
        ]
        self.log.note_reasoning(self.distance_to_goal(), target)
        return images, detections

    def detect(self, obs: Observation) -> list[Detection]:
        if self.cfg.detector is None:
            return []
        return self.cfg.detector.detect(obs, self.rng)

    # --- low level --------------------------------------------------------------------------

    def plan(self, goal: tuple[float, float], radius: float) -> PlanResult:
        s = self.env.state
        grid = self.grid(goal)  # timed as mapping
        t0 = time.perf_counter()
        try:
            return self.client.plan(
                grid,
                (s.x, s.y, s.heading_rad),
                goal,
                agent_radius_m=radius,
                goal_tolerance_m=self.cfg.goal_tolerance_m,
                unknown="free",
            )
        finally:
            self.log.add_time("http_plan", t0)

    def plan_or_none(self, goal: tuple[float, float]) -> tuple[PlanResult, float] | None:
        """A plan and its inflation radius, retried without inflation when the agent brushes an
        obstacle; None if there is none."""
        for radius in (self.cfg.plan_radius_m, 0.0):
            try:
                return self.plan(goal, radius), radius
            except ApiError as exc:
                if exc.code == "START_OCCUPIED" and radius > 0:
                    continue
                if exc.code in _INFEASIBLE:
                    return None
                raise
        return None

    def pursue(self, goals_xy: np.ndarray) -> str:
        """Drive to the first feasible goal: "reached", "timeout" or "infeasible".

        Every plan decides reached, infeasible and farther; between plans follow() acts."""
        for gx, gy in goals_xy:
            goal = (float(gx), float(gy))
            planned = self.plan_or_none(goal)
            if planned is not None:
                break
        else:
            return "infeasible"
        self.log.goals.append(goal)
        plan, radius = planned
        d0 = plan.distance_m
        budget = math.ceil(2 * d0 / FORWARD_STEP_M + 6)
        action: str | None = None
        for i in range(budget):
            if action is None:  # a fresh plan decides
                if plan.reached or plan.next_action == "stop":
                    return "reached"
                action = plan.next_action
                route = _Route(plan.path_xy, radius)
            collided = self.act(action)
            route.actions += 1
            # The last action of the budget is always followed by a plan: it says reached.
            action = None if i == budget - 1 else self.follow(route, collided)
            if action is None:
                planned = self.plan_or_none(goal)
                if planned is None or planned[0].distance_m > max(2.0 * d0, d0 + 1.0):
                    return "infeasible"  # blocked, or much farther than planned
                plan, radius = planned
        return "reached" if plan.reached else "timeout"

    def follow(self, route: _Route, collided: bool) -> str | None:
        """The next action along the route, or None when it is time to plan again.

        The planner's choice in open space: turn toward the next waypoint until the heading is
        within half a turn of it, then move forward, provided the forward segment and the rest
        of the route stay traversible on the current map inflated by the plan's radius. Plan
        again after a collision, after replan_every actions, more than off_path_m from the
        route, within waypoint_radius_m of its end, or rather than undo the last turn (a near
        tie, which the planner's field breaks; no left-right dithering).
        """
        cfg = self.cfg
        if collided or route.actions >= cfg.replan_every:
            return None
        t0 = time.perf_counter()
        try:
            s = self.env.state
            here = np.array(s.xy)
            path = route.path_xy
            while np.hypot(*(path[route.target] - here)) <= cfg.waypoint_radius_m:
                if route.target == len(path) - 1:
                    return None  # near the end: the planner says whether it is reached
                route.target += 1
            waypoint = path[route.target]
            if _segment_distance(here, path[route.target - 1], waypoint) > cfg.off_path_m:
                return None
            dx, dy = waypoint - here
            turn = math.atan2(dy, dx) - s.heading_rad
            turn = math.atan2(math.sin(turn), math.cos(turn))  # wrap to (-pi, pi]
            corners = [here, *path[route.target :]]
            segments = list(zip(corners[:-1], corners[1:]))
            if abs(turn) <= TURN_RAD / 2 + 1e-9:
                action = "move_forward"
                step = FORWARD_STEP_M * np.array([math.cos(s.heading_rad), math.sin(s.heading_rad)])
                segments.append((here, here + step))
            else:
                action = "turn_left" if turn > 0 else "turn_right"
                if _OPPOSITE[action] == self.log.actions[-1]:
                    return None  # undoing the last turn: near a tie, where the planner decides
            return action if self.traversible(segments, route.radius_m) else None
        finally:
            self.log.add_time("follow", t0)

    def traversible(self, segments: list[tuple[np.ndarray, np.ndarray]], radius_m: float) -> bool:
        """Whether every segment (world metres) stays on cells the planner counts traversible
        on the current map (obstacles inflated by radius_m, unknown free)."""
        res = self.mapper.config.resolution_m
        ox, oy = self.mapper.origin_xy
        xy = np.array([p for seg in segments for p in seg])
        # Obstacles up to the inflation's reach beyond the segments matter.
        k = math.ceil(radius_m / res + 0.5) + 2
        c0, r0 = np.floor((xy.min(axis=0) - (ox, oy)) / res).astype(int) - k
        c1, r1 = np.floor((xy.max(axis=0) - (ox, oy)) / res).astype(int) + k + 1
        try:
            window = self.mapper.window(r0, r1, c0, c1)
        except ValueError:  # entirely off the map
            return False
        free = traversible_mask(window, radius_m, "free")
        wx, wy = window.origin_xy
        return all(
            segment_is_traversible(
                free, ((a[1] - wy) / res, (a[0] - wx) / res), ((b[1] - wy) / res, (b[0] - wx) / res)
            )
            for a, b in segments
        )

    # --- the record -------------------------------------------------------------------------

    def record(self, cause: str | None) -> EpisodeRecord:
        """The episode's record, ended by cause (None: success). A simulator that measures
        habitat-lab's SPL itself (``protocol_measures``: l at reset, p in 3-D) gives l and p;
        where its l is not finite (no goal reachable from the start) the episode's is kept."""
        final = float(self.distance_to_goal())
        measures = getattr(self.env, "protocol_measures", None)
        if measures is not None:
            l_m, p_m = measures(self.episode.category)
            if math.isfinite(l_m):
                return self.log.record(cause, l_m, final, travelled_m=p_m, goal_distance_m=l_m)
        shortest = self.env.success.shortest_path_m(self.episode.shortest_m)
        return self.log.record(cause, shortest, final)
