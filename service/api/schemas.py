"""Request and response bodies of the HTTP contract (docs/http-api.md), as pydantic models."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    FiniteFloat,
    Tag,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from client.grid import OccupancyGrid
from client.vocabulary import ACTIONS, DIRECTIONS
from client.wire import decode_grid

Action = Literal[ACTIONS]  # type: ignore[valid-type]
# Physical bounds: every quantity within a range a robot can mean, so that the cell-space sizes
# the algorithms derive from them (kernels, windows, pictures) stay within a stated cost.
#: World coordinates, metres: a building, not a continent.
MAX_COORD_M = 10_000.0
#: Map cells, metres: 1 mm to 10 m.
MIN_RESOLUTION_M, MAX_RESOLUTION_M = 0.001, 10.0
#: The obstacle inflation's radius, in cells: its kernel is (2k+1)^2, and inflating a map costs
#: about its cells times the kernel's side.
MAX_INFLATION_CELLS = 50
#: The goal tolerance, in cells: the window searched for a free cell near a blocked goal.
MAX_TOLERANCE_CELLS = 200
#: Headings, radians (an unwrapped odometry heading is fine; 1e300 is not).
MAX_HEADING_RAD = 10_000.0
#: Panorama values and lambdas: finite after any product in the score.
MAX_VALUE = 1e6

Coordinate = Annotated[FiniteFloat, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Heading = Annotated[FiniteFloat, Field(ge=-MAX_HEADING_RAD, le=MAX_HEADING_RAD)]
Resolution = Annotated[FiniteFloat, Field(ge=MIN_RESOLUTION_M, le=MAX_RESOLUTION_M)]
#: Base64 text (the standard alphabet, padded): all a thumbnail's text may hold.
BASE64_PATTERN = r"^[A-Za-z0-9+/]*={0,2}$"
Point = Annotated[list[Coordinate], Field(min_length=2, max_length=2, examples=[[1.0, 2.0]])]


def check_cells(what: str, metres: float, resolution_m: float, most: int) -> None:
    """422 RESOLUTION_TOO_FINE when metres / resolution_m exceeds ``most`` cells."""
    cells = metres / resolution_m
    if cells > most:
        raise PydanticCustomError(
            "resolution_too_fine",
            "{what} of {metres} m is {cells} cells at {resolution} m, more than {most}: use a "
            "coarser map (resolution_m >= {coarsest}) or a smaller {what}",
            {
                "what": what,
                "metres": metres,
                "cells": round(cells),
                "resolution": f"{resolution_m:g}",
                "most": most,
                "coarsest": f"{metres / most:.3g}",
            },
        )


class _Strict(BaseModel):
    """A request body's part: no unknown field, and no conversion between JSON types (``true``
    is no number, ``1`` no boolean, ``"5"`` no number, ``2.0`` no integer; an integer is a
    number)."""

    model_config = ConfigDict(extra="forbid", strict=True)


# Worked examples for /docs ("Try it out" sends them as they are) and for the fuzz tests, which
# start from them: a 2 x 2 m room (40 x 40 cells of 5 cm) with a wall at x = 1 m and its east
# strip unexplored, as an 8-bit PNG; an 8 x 8 RGB image.
EXAMPLE_GRID = {
    "encoding": "png",
    "data": "iVBORw0KGgoAAAANSUhEUgAAACgAAAAoCAAAAACpleexAAAAS0lEQVQ4EWNMYSAOsDDMIaTwP0hB"
    "KhMhZTD5UYWwkMBKYw0ebLGFVSE2I0cVYgsVuNho8MCDAhtjyAYPtnJryHpmkMUMI7YCCZsbAbNaBBm0O0OL"
    "AAAAAElFTkSuQmCC",
    "resolution_m": 0.05,
    "origin_xy": [0.0, 0.0],
}
EXAMPLE_IMAGE = (
    "iVBORw0KGgoAAAANSUhEUgAAAAgAAAAICAIAAABLbSncAAAAHklEQVQIHWNkqGDACpiwigIFSZdgOYHDLNKNwqkDALH4"
    "AVKKmHNLAAAAAElFTkSuQmCC"
)
EXAMPLE_VALUES = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2]


class Pose(_Strict):
    """World pose: metres, heading in radians counter-clockwise from +x (REP 103)."""

    x: Coordinate
    y: Coordinate
    heading_rad: Heading


class Position(_Strict):
    """World position without a heading."""

    x: Coordinate
    y: Coordinate


class Grid(_Strict):
    """An occupancy grid (nav_msgs/OccupancyGrid semantics) as PNG or .npy, base64."""

    model_config = ConfigDict(json_schema_extra={"examples": [EXAMPLE_GRID]})

    encoding: Literal["png", "npy"]
    data: str = Field(description="base64 of an 8-bit grey PNG (255 unknown) or an int8 .npy")
    resolution_m: Resolution = Field(examples=[0.05])
    origin_xy: Point = Field(description="world (x, y) of the outer corner of cell (0, 0)")

    def decode(self, max_cells: int) -> OccupancyGrid:
        """The grid itself; raises WireError (INVALID_MAP, GRID_TOO_LARGE, INVALID_BASE64)."""
        origin = (self.origin_xy[0], self.origin_xy[1])
        return decode_grid(self.encoding, self.data, self.resolution_m, origin, max_cells=max_cells)


# --- /v1/value ----------------------------------------------------------------------------------


class ValueRequest(_Strict):
    model_config = ConfigDict(json_schema_extra={"examples": [{"images": [EXAMPLE_IMAGE] * 2}]})

    images: list[str] = Field(
        min_length=1, description="base64 PNG or JPEG images (a data-URL prefix is accepted)"
    )


class ValueResponse(BaseModel):
    classes: list[str]
    values: list[list[float]] = Field(description="one row per image: max over actions, per class")
    q_values: list[list[list[float]]] = Field(
        description="one (classes x actions) table per image; actions forward, left, right"
    )


# --- /v1/plan -----------------------------------------------------------------------------------


class PlanRequest(_Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "map": EXAMPLE_GRID,
                    "start": {"x": 0.3, "y": 0.3, "heading_rad": 0.0},
                    "goal_xy": [1.6, 1.6],
                }
            ]
        }
    )

    map: Grid
    start: Pose | Position
    goal_xy: Point | None = None
    goals_xy: list[Point] | None = Field(None, min_length=1, max_length=1024)
    agent_radius_m: FiniteFloat = Field(0.1, ge=0, le=2.0)
    goal_tolerance_m: FiniteFloat = Field(0.25, ge=0, le=10.0)
    unknown: Literal["free", "occupied"] = "free"

    @model_validator(mode="after")
    def _one_goal_field(self) -> PlanRequest:
        if (self.goal_xy is None) == (self.goals_xy is None):
            raise ValueError("give exactly one of goal_xy or goals_xy")
        res = self.map.resolution_m
        check_cells("agent_radius_m", self.agent_radius_m, res, MAX_INFLATION_CELLS)
        check_cells("goal_tolerance_m", self.goal_tolerance_m, res, MAX_TOLERANCE_CELLS)
        return self

    def goals(self) -> list[list[float]]:
        return [self.goal_xy] if self.goal_xy is not None else list(self.goals_xy or [])


class PlanResponse(BaseModel):
    distance_m: float = Field(description="geodesic distance start -> nearest goal, metres")
    path_xy: list[list[float]] = Field(description="waypoints from the start to the goal")
    next_action: Action | None = Field(
        description="next discrete action for the start heading; null without a heading"
    )
    planning_ms: float
    goal_index: int = Field(description="index of the goal the path leads to")
    reached: bool = Field(description="the start is already within goal_tolerance_m of the goal")


# --- /v1/model, health --------------------------------------------------------------------------


class ModelInfo(BaseModel):
    classes: list[str]
    actions: list[str]
    input_size: list[int] = Field(description="[height, width] the images are resized to")
    architecture: str
    checkpoint: str
    trained: bool
    runtime: str
    runtime_selection: dict | None = Field(
        None,
        description="with VLV_RUNTIME=auto: the runtime chosen and why, the acceptance bars, "
        "each candidate's images/s, decisions against fp32's on the recorded situations, value "
        "agreement and navigation verdict, and the CPU; null where a runtime was named",
    )
    metadata: dict = Field(description="everything the checkpoint records")
    stop_distances: dict[str, dict[str, float]] = Field(
        description="Policy Stop's calibrated stop distances, method -> category -> metres, "
        "that sessions without their own stop_distance_m get (others: the defaults)"
    )
    stop_distances_source: str = Field(
        description="the calibration file they come from, or 'defaults'"
    )


class Status(BaseModel):
    status: str


# --- /v1/sessions -------------------------------------------------------------------------------

Method = Literal["vlv", "detection_seeker", "topological_exploration"]
Feedback = Literal["reached", "infeasible", "timeout"]


class SessionCreate(_Strict):
    """A search for one category; every field but the category has the seed's default."""

    category: str = Field(
        examples=["toilet"],
        description="one of the served model's classes (GET /v1/model's classes)",
    )
    method: Method | None = Field(None, description="lambda preset; default vlv")
    lambdas: list[Annotated[FiniteFloat, Field(ge=-MAX_VALUE, le=MAX_VALUE)]] | None = Field(
        None, min_length=3, max_length=3, description="(l1, l2, l3) of f_comb; overrides method"
    )
    policy_stop: bool = Field(True, description="stop on a close confident detection (S1.3)")
    stop_distance_m: FiniteFloat | None = Field(
        None, gt=0, le=20, description="d_c for the category; default per category"
    )
    stop_score_threshold: FiniteFloat = Field(0.75, ge=0, le=1, description="tau_c")
    map_resolution_m: Resolution = Field(0.05, description="maps must have this")
    agent_radius_m: FiniteFloat = Field(0.1, ge=0, le=2)
    unknown: Literal["free", "occupied"] = "free"
    k: int = Field(100, ge=1, le=1000, description="goals sampled per pop")
    angle_range_deg: FiniteFloat = Field(7.0, ge=0, le=180, description="+- around the direction")
    distance_range_m: Point = Field([1.0, 2.0], description="[min, max] from the node")
    backtrack_rejection: bool = Field(True, description="drop goals near visited positions")
    backtrack_radius_m: FiniteFloat = Field(0.9, ge=0, le=10)
    seed: int = Field(0, ge=0, le=2**63 - 1, description="goal sampling is deterministic per seed")

    @model_validator(mode="after")
    def _cells_within_bounds(self) -> SessionCreate:
        res = self.map_resolution_m
        check_cells("agent_radius_m", self.agent_radius_m, res, MAX_INFLATION_CELLS)
        return self


class SessionCreated(BaseModel):
    session_id: str
    config: dict = Field(description="the session's full configuration")


# The count is checked by a validator of our own, so that a wrong one is 422 INVALID_PANORAMA
# (a code robots rely on) rather than a generic length error; the document states it as well.
_TWELVE = {"minItems": DIRECTIONS, "maxItems": DIRECTIONS}


def _panorama_size(items: list) -> list:
    if len(items) != DIRECTIONS:
        raise PydanticCustomError(
            "panorama_size",
            "a panorama has {expected} images or values, got {count}",
            {"expected": DIRECTIONS, "count": len(items)},
        )
    return items


class PanoramaImages(_Strict):
    images: list[str] = Field(
        description="12 base64 images; image i faces heading + i * 30 deg",
        json_schema_extra=_TWELVE,
    )
    _twelve = field_validator("images")(_panorama_size)


class PanoramaValues(_Strict):
    values: list[Annotated[FiniteFloat, Field(ge=-MAX_VALUE, le=MAX_VALUE)]] = Field(
        description="12 values f(I, c), scored by the robot", json_schema_extra=_TWELVE
    )
    _twelve = field_validator("values")(_panorama_size)


def _panorama_kind(value: object) -> str | None:
    """Which panorama a body holds, so a malformed one reports only its own errors.

    None (pydantic's "no tag" error) for a body with both kinds.
    """
    if isinstance(value, dict):
        kinds = [k for k in ("images", "values") if k in value]
        return kinds[0] if len(kinds) == 1 else None if kinds else "values"
    return "images" if isinstance(value, PanoramaImages) else "values"


Panorama = Annotated[
    Annotated[PanoramaImages, Tag("images")] | Annotated[PanoramaValues, Tag("values")],
    Discriminator(
        _panorama_kind,
        custom_error_type="panorama_kind",
        custom_error_message="a panorama holds either 'images' or 'values', not both",
    ),
]


class DetectionIn(_Strict):
    category: str
    score: FiniteFloat = Field(ge=0, le=1)
    distance_m: FiniteFloat | None = Field(
        None, ge=0, le=1000, description="median depth in the mask"
    )


class NextGoalRequest(_Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "pose": {"x": 0.5, "y": 1.0, "heading_rad": 0.0},
                    "panorama": {"values": EXAMPLE_VALUES},
                    "map": EXAMPLE_GRID,
                }
            ]
        }
    )

    pose: Pose
    panorama: Panorama | None = None
    detections: list[list[DetectionIn]] | None = Field(
        None, description="one list per panorama image (12), with the panorama"
    )
    map: Grid | None = Field(None, description="replaces the session's map")
    feedback: Feedback | None = Field(None, description="outcome of the previous goal")


class NextGoalResponse(BaseModel):
    action: Literal["goal", "stop", "exhausted"]
    goals_xy: list[list[float]] = Field(description="feasible short-term goals, in order")
    node: int = Field(description="node of the popped direction (-1 when exhausted)")
    direction: int = Field(description="0-11 (-1 when exhausted)")
    score: float = Field(description="f_comb of the popped direction (detection score on stop)")
    status: Literal["active", "stopped", "exhausted"]
    heap_size: int
    nodes: int
    timings_ms: dict[str, float] = Field(description="decode, model, policy: server time split")


class NodeView(BaseModel):
    id: int
    xy: list[float]
    heading_rad: float = Field(description="heading of direction 0")
    values: list[float]
    detections: list[float]
    scores: list[float | None] = Field(description="current f_comb; null once popped")
    open: list[bool]
    parent: int


class SessionView(BaseModel):
    session_id: str
    status: Literal["active", "stopped", "exhausted"]
    config: dict
    nodes: list[NodeView]
    edges: list[list[int]]
    heap_size: int
    pops: int
    calls: int
    pose: Pose | None
    last: dict | None = Field(description="the last answer: action, goals_xy, node, direction")
    map: dict | None = Field(description="shape, resolution_m, origin_xy of the current map")


# --- the live view (GET /v1/sessions, /v1/sessions/{id}/live) ---------------------------------


class SessionSummary(BaseModel):
    session_id: str
    category: str
    method: str
    status: Literal["active", "stopped", "exhausted"]
    nodes: int
    calls: int
    created: float = Field(description="Unix time, seconds")
    last_used: float = Field(description="Unix time of the last load or save, seconds")


class SessionList(BaseModel):
    sessions: list[SessionSummary] = Field(description="most recently used first")
    count: int = Field(description="how many of the caller's sessions are live in all")


class LiveDirection(BaseModel):
    node: int
    direction: int
    heading_rad: float
    open: bool = Field(description="still in the heap")
    score: float | None = Field(description="the score the heap ranks by; null once popped")
    value: float = Field(description="lambda1 x the value of the direction's image")
    detection: float = Field(description="lambda2 x the detector term")
    spatial: float = Field(description="lambda3 x 0.05 x max(10 - distance_m, 0)")
    distance_m: float | None = Field(description="geodesic distance to tip_xy; null: unknown")
    tip_xy: list[float] = Field(description="the direction's proposed goal, where it is scored")


class LiveNode(BaseModel):
    id: int
    xy: list[float]
    heading_rad: float = Field(description="heading of direction 0")
    parent: int


class LiveMapImage(BaseModel):
    png: str = Field(description="base64 grey PNG; row 0 is the map's lowest y")
    width_px: int
    height_px: int
    pixel_m: float = Field(description="metres per image pixel (a large map is subsampled)")


class LiveMap(BaseModel):
    version: str = Field(description="changes when the map does; send it as ?map_version=")
    shape: list[int]
    resolution_m: float
    origin_xy: list[float]
    image: LiveMapImage | None = Field(description="null when map_version named this map")


class LivePanorama(BaseModel):
    node: int = Field(description="the newest node, whose panorama this is")
    values: list[float] = Field(description="the value of each of its 12 images for the class")
    detections: list[float] = Field(description="the detector's best score in each image")
    jpegs: list[Annotated[str, Field(pattern=BASE64_PATTERN)]] = Field(
        description="base64 JPEG thumbnails of its 12 images, direction 0 first (at most 64 "
        "pixels a side); empty when the robot sent values instead of images"
    )


class LiveView(BaseModel):
    session_id: str
    version: str = Field(description="the ETag: changes whenever the session does")
    status: Literal["active", "stopped", "exhausted"]
    category: str
    method: str
    lambdas: list[float]
    calls: int
    pops: int
    travelled_m: float = Field(description="length of the trail: the poses reported, in order")
    created: float | None = Field(description="Unix time the session was created, seconds")
    last_used: float | None = Field(description="Unix time of its last call, seconds")
    panorama: LivePanorama | None = Field(description="what the robot saw at its newest node")
    heap_size: int
    nodes: list[LiveNode]
    edges: list[list[int]]
    directions: list[LiveDirection] = Field(description="every node's 12, open or popped")
    pose: list[float] | None = Field(description="x, y, heading_rad")
    trail: list[list[float]] = Field(description="every pose reported, oldest first")
    goals: list[list[float]] = Field(description="the last answer's short-term goals")
    path: list[list[float]] = Field(description="fast-marching path from the pose to them")
    path_note: str | None = Field(description="why there is no path, if there is none")
    last: dict | None = Field(description="the last answer: action, goals_xy, node, direction")
    config: dict
    map: LiveMap | None
