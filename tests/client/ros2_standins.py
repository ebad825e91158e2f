"""Stand-ins for the ROS 2 messages client.ros2 reads and writes: dataclasses with the messages'
field names and nesting (as rosidl generates them, every field default-filled), so the helpers
are tested without ROS. The vision_msgs ones come in two layouts, the current one (vision_msgs 4,
Humble on) and Foxy's (vision_msgs 2).
"""

from __future__ import annotations

import array
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Time:
    sec: int = 0
    nanosec: int = 0


@dataclass
class Header:
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Point:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass
class Quaternion:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


@dataclass
class Pose:
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class MapMetaData:
    map_load_time: Time = field(default_factory=Time)
    resolution: float = 0.0
    width: int = 0
    height: int = 0
    origin: Pose = field(default_factory=Pose)


class Float32MapMetaData(MapMetaData):
    """MapMetaData whose resolution is stored as a float32, as in a real message."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "resolution":
            value = float(np.float32(value))
        super().__setattr__(name, value)


@dataclass
class OccupancyGrid:
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: Any = field(default_factory=lambda: array.array("b"))


@dataclass
class Image:
    header: Header = field(default_factory=Header)
    height: int = 0
    width: int = 0
    encoding: str = ""
    is_bigendian: int = 0
    step: int = 0
    data: Any = field(default_factory=lambda: array.array("B"))


@dataclass
class PoseWithCovariance:
    pose: Pose = field(default_factory=Pose)
    covariance: list[float] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry:
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


#: geometry_msgs/Vector3 has Point's fields.
Vector3 = Point


@dataclass
class Transform:
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped:
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class PoseStamped:
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


# vision_msgs 4 (Humble on)


@dataclass
class Point2D:
    x: float = 0.0
    y: float = 0.0


@dataclass
class VisionPose2D:
    position: Point2D = field(default_factory=Point2D)
    theta: float = 0.0


@dataclass
class BoundingBox2D:
    center: Any = field(default_factory=VisionPose2D)
    size_x: float = 0.0
    size_y: float = 0.0


@dataclass
class ObjectHypothesis:
    class_id: str = ""
    score: float = 0.0


@dataclass
class ObjectHypothesisWithPose:
    hypothesis: ObjectHypothesis = field(default_factory=ObjectHypothesis)


@dataclass
class Detection2D:
    header: Header = field(default_factory=Header)
    results: list[Any] = field(default_factory=list)
    bbox: BoundingBox2D = field(default_factory=BoundingBox2D)
    id: str = ""


@dataclass
class Detection2DArray:
    header: Header = field(default_factory=Header)
    detections: list[Detection2D] = field(default_factory=list)


# Foxy's layout (vision_msgs 2: a geometry_msgs/Pose2D centre, id and score inline)


@dataclass
class GeometryPose2D:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0


@dataclass
class OldObjectHypothesisWithPose:
    id: str = ""
    score: float = 0.0
