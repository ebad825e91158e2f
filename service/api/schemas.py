"""Request and response bodies of the HTTP contract (API.md), as pydantic models."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, model_validator

Action = Literal["move_forward", "turn_left", "turn_right", "stop"]
Point = Annotated[list[FiniteFloat], Field(min_length=2, max_length=2, examples=[[1.0, 2.0]])]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Pose(_Strict):
    """World pose: metres, heading in radians counter-clockwise from +x (REP 103)."""

    x: FiniteFloat
    y: FiniteFloat
    heading_rad: FiniteFloat


class Position(_Strict):
    """World position without a heading."""

    x: FiniteFloat
    y: FiniteFloat


class Grid(_Strict):
    """An occupancy grid (nav_msgs/OccupancyGrid semantics) as PNG or .npy, base64."""

    encoding: Literal["png", "npy"]
    data: str = Field(description="base64 of an 8-bit grey PNG (255 unknown) or an int8 .npy")
    resolution_m: FiniteFloat = Field(gt=0, le=10, examples=[0.05])
    origin_xy: Point = Field(description="world (x, y) of the outer corner of cell (0, 0)")


# --- /v1/value ----------------------------------------------------------------------------------


class ValueRequest(_Strict):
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
    metadata: dict = Field(description="everything the checkpoint records")


class Status(BaseModel):
    status: str
