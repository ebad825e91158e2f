"""ROS 2 messages to the client's types and back, without importing ROS.

Each function reads or writes the fields of the message it names (nav_msgs/OccupancyGrid,
sensor_msgs/Image, nav_msgs/Odometry, geometry_msgs/TransformStamped, geometry_msgs/PoseStamped,
vision_msgs/Detection2DArray), so it takes rclpy's messages and any object with the same fields
alike. Nothing here imports a ROS module: the functions that build a message are given its class
(or any callable that returns a fresh, default-filled one), e.g. ``grid_to_msg(grid,
nav_msgs.msg.OccupancyGrid)``.

Frames: ROS (REP 103) and the server agree. x forward, y left, z up; a heading is the yaw about
+z, counter-clockwise from +x. nav_msgs/OccupancyGrid is row-major with row 0 at the origin's y
and rows growing along +y, as the client's grid is, so cells are copied without a flip. The
client's grid is axis-aligned: a map whose origin is rotated is refused (:class:`MessageError`),
never silently misplaced.

Images come out as the server takes them: (H, W, 3) uint8 RGB (``bgr8`` is reordered, ``mono8``
repeated), and depth as (H, W) float32 z-depth in metres (``16UC1`` millimetres divided by
1000, 0 kept as missing; ``32FC1`` as it is). Row padding (``step``) and ``is_bigendian`` are
honoured.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from client.detections import Detection
from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES

#: A pose as the client sends it: (x, y, heading_rad) in the world frame.
Pose2D = tuple[float, float, float]
#: What builds a message: its class, or any callable answering a fresh default-filled one.
MessageFactory = Callable[[], Any]

#: Colour encodings read, with their channels; 8 bits each.
COLOUR_ENCODINGS: dict[str, int] = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
#: Depth encodings read and written, with their sample type and units per metre.
DEPTH_ENCODINGS: dict[str, tuple[str, float]] = {"16UC1": ("u2", 1000.0), "32FC1": ("f4", 1.0)}
#: A grid origin rotated by more than this (radians) is refused.
ROTATION_TOLERANCE_RAD = 1e-6
#: Detector labels that name a category differently (COCO's and others'); the five category
#: names themselves are always taken.
DEFAULT_LABELS: dict[str, str] = {"dining table": "dining_table", "sofa": "couch"}


class MessageError(ValueError):
    """A message the helpers cannot convert (the reason in its text)."""


# --- angles and poses ---------------------------------------------------------------------------


def wrap_angle(angle: float) -> float:
    """An angle in radians brought into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _unit_quaternion(q: Any) -> tuple[float, float, float, float]:
    x, y, z, w = (float(q.x), float(q.y), float(q.z), float(q.w))
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise MessageError(f"orientation ({x}, {y}, {z}, {w}) is not a rotation")
    return x / norm, y / norm, z / norm, w / norm


def yaw_from_quaternion(q: Any) -> float:
    """The heading (yaw about +z, radians in [-pi, pi]) of a geometry_msgs/Quaternion."""
    x, y, z, w = _unit_quaternion(q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotation_angle(q: Any) -> float:
    """How far (radians, 0 to pi) a quaternion turns, about any axis."""
    x, y, z, w = _unit_quaternion(q)
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def _pose2d(position: Any, orientation: Any) -> Pose2D:
    pose = (float(position.x), float(position.y), yaw_from_quaternion(orientation))
    if not all(math.isfinite(v) for v in pose):
        raise MessageError(f"pose {pose} is not finite")
    return pose


def pose_from_pose(pose: Any) -> Pose2D:
    """(x, y, heading) of a geometry_msgs/Pose (its position and orientation); z is dropped."""
    return _pose2d(pose.position, pose.orientation)


def pose_from_odometry(msg: Any) -> Pose2D:
    """(x, y, heading) of a nav_msgs/Odometry, in its header.frame_id (usually ``odom``)."""
    return pose_from_pose(msg.pose.pose)


def pose_from_transform(msg: Any) -> Pose2D:
    """(x, y, heading) of a geometry_msgs/TransformStamped (or a bare Transform): the child
    frame's pose in the parent frame, as ``tf2_ros.Buffer.lookup_transform(parent, child, t)``
    answers it."""
    transform = getattr(msg, "transform", msg)
    return _pose2d(transform.translation, transform.rotation)


def compose(a: Pose2D, b: Pose2D) -> Pose2D:
    """The pose b, given in the frame whose pose is a, in a's parent frame (a then b)."""
    ax, ay, ah = a
    bx, by, bh = b
    c, s = math.cos(ah), math.sin(ah)
    return ax + c * bx - s * by, ay + s * bx + c * by, wrap_angle(ah + bh)


def _set_header(msg: Any, frame_id: str | None, stamp: Any) -> None:
    if frame_id is not None:
        msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp


def _set_pose(pose: Any, x: float, y: float, heading: float) -> None:
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), 0.0
    q = pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(float(heading))


def goal_pose_msg(
    x: float,
    y: float,
    heading: float,
    factory: MessageFactory,
    *,
    frame_id: str = "map",
    stamp: Any = None,
) -> Any:
    """A geometry_msgs/PoseStamped (from ``factory``) at (x, y) facing heading, for the ``pose``
    of a nav2_msgs/NavigateToPose goal. ``stamp`` None leaves the factory's (zero: "latest")."""
    if not all(math.isfinite(float(v)) for v in (x, y, heading)):
        raise MessageError(f"goal ({x}, {y}, {heading}) is not finite")
    msg = factory()
    _set_header(msg, frame_id, stamp)
    _set_pose(msg.pose, x, y, heading)
    return msg


# --- buffers ------------------------------------------------------------------------------------


def _flat(data: Any, dtype: str) -> np.ndarray:
    """A message's data (bytes, array.array, a list of ints or an ndarray) as a flat array of
    dtype; a buffer of single bytes is reinterpreted without a copy, anything else converted."""
    if isinstance(data, (bytes, bytearray, memoryview)) or (
        isinstance(data, array.array) and data.itemsize == 1
    ):
        return np.frombuffer(data, np.dtype(dtype))
    values = np.asarray(data)
    if values.size == 0:
        return np.zeros(0, np.dtype(dtype))
    if values.dtype.kind not in "iu":
        raise MessageError(f"data must hold integers, got {values.dtype}")
    info = np.iinfo(np.dtype(dtype))
    if values.min() < info.min or values.max() > info.max:
        raise MessageError(f"data values must be {dtype} ({info.min} to {info.max})")
    return values.astype(np.dtype(dtype)).ravel()


# --- occupancy grids ----------------------------------------------------------------------------


def _float32_decimal(value: float) -> float:
    """The shortest decimal that a float32 holding value reads back as (0.05, not
    0.05000000074505806), so a map's resolution matches a session's map_resolution_m."""
    return float(str(np.float32(value)))


def grid_from_msg(msg: Any) -> OccupancyGrid:
    """nav_msgs/OccupancyGrid -> OccupancyGrid, cells copied in order (no flip).

    -1 stays unknown and 0..100 stay occupancy percent; other values, a data length that is
    not width x height, or an origin rotated (or tilted) by more than ROTATION_TOLERANCE_RAD
    raise MessageError. The origin's z is dropped. The resolution, a float32 in the message,
    is read as its shortest decimal.
    """
    info = msg.info
    width, height = int(info.width), int(info.height)
    if width <= 0 or height <= 0:
        raise MessageError(f"map is empty ({width} x {height} cells)")
    origin = info.origin
    turn = rotation_angle(origin.orientation)
    if turn > ROTATION_TOLERANCE_RAD:
        raise MessageError(
            f"the map's origin is rotated by {math.degrees(turn):.3f} degrees; the client's grid "
            "is axis-aligned: publish the map with an unrotated origin"
        )
    cells = _flat(msg.data, "i1")
    if cells.size != width * height:
        raise MessageError(f"map data holds {cells.size} cells, not {width} x {height}")
    bad = (cells < -1) | (cells > 100)
    if bad.any():
        raise MessageError(f"map values must be -1 or 0..100, found {int(cells[bad][0])}")
    resolution = _float32_decimal(float(info.resolution))
    if not (math.isfinite(resolution) and resolution > 0):
        raise MessageError(f"map resolution must be finite and > 0, got {info.resolution}")
    origin_xy = (float(origin.position.x), float(origin.position.y))
    if not all(math.isfinite(v) for v in origin_xy):
        raise MessageError(f"map origin {origin_xy} is not finite")
    return OccupancyGrid(cells.reshape(height, width).copy(), resolution, origin_xy)


def grid_to_msg(
    grid: OccupancyGrid,
    factory: MessageFactory,
    *,
    frame_id: str = "map",
    stamp: Any = None,
) -> Any:
    """OccupancyGrid -> nav_msgs/OccupancyGrid (from ``factory``), unrotated origin at z = 0."""
    msg = factory()
    _set_header(msg, frame_id, stamp)
    height, width = grid.shape
    info = msg.info
    info.resolution = float(grid.resolution_m)
    info.width, info.height = int(width), int(height)
    _set_pose(info.origin, grid.origin_xy[0], grid.origin_xy[1], 0.0)
    msg.data = array.array("b", np.ascontiguousarray(grid.data, np.int8).tobytes())
    return msg


# --- images -------------------------------------------------------------------------------------


def _pixels(msg: Any, channels: int, sample: str) -> np.ndarray:
    """An Image's pixels as (H, W, channels) of the native dtype for ``sample`` ('u1', 'u2',
    'f4'), skipping each row's padding and honouring is_bigendian."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    dtype = np.dtype(sample).newbyteorder(">" if msg.is_bigendian else "<")
    row_bytes = width * channels * dtype.itemsize
    if height <= 0 or width <= 0:
        raise MessageError(f"image is empty ({width} x {height})")
    if step < row_bytes:
        raise MessageError(f"image step {step} is shorter than a row of {row_bytes} bytes")
    raw = _flat(msg.data, "u1")
    if raw.size < step * height:
        raise MessageError(f"image data holds {raw.size} bytes, not step x height {step * height}")
    rows = np.ascontiguousarray(raw[: step * height].reshape(height, step)[:, :row_bytes])
    return rows.view(dtype).reshape(height, width, channels).astype(dtype.newbyteorder("="))


def image_from_msg(msg: Any) -> np.ndarray:
    """sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8) -> (H, W, 3) uint8 RGB.

    BGR is reordered, alpha dropped and grey repeated into the three channels; any other
    encoding raises MessageError (a depth image belongs to depth_from_msg).
    """
    encoding = str(msg.encoding)
    channels = COLOUR_ENCODINGS.get(encoding)
    if channels is None:
        raise MessageError(
            f"image encoding {encoding!r} is not a colour one read here: "
            f"{', '.join(COLOUR_ENCODINGS)}"
        )
    pixels = _pixels(msg, channels, "u1")
    if channels == 1:
        return np.repeat(pixels, 3, axis=2)
    rgb = pixels[:, :, 2::-1] if encoding.startswith("bgr") else pixels[:, :, :3]
    return np.ascontiguousarray(rgb)


def depth_from_msg(msg: Any) -> np.ndarray:
    """sensor_msgs/Image of depth (16UC1 millimetres, 32FC1 metres) -> (H, W) float32 metres.

    Missing depth stays what the sensor contract reads as missing: 0 in 16UC1 is 0, and NaN or
    infinity in 32FC1 stay so. Other encodings raise MessageError.
    """
    encoding = str(msg.encoding)
    if encoding not in DEPTH_ENCODINGS:
        raise MessageError(
            f"depth encoding {encoding!r} is not one read here: {', '.join(DEPTH_ENCODINGS)}"
        )
    sample, per_metre = DEPTH_ENCODINGS[encoding]
    depth = _pixels(msg, 1, sample)[:, :, 0]
    if per_metre == 1.0:
        return np.ascontiguousarray(depth, np.float32)
    # Divided in float64, so 3000 mm is 3.0 m exactly (float32 times 0.001 gives 3.0000002).
    return (depth / per_metre).astype(np.float32)


def _image_msg(
    pixels: np.ndarray, encoding: str, factory: MessageFactory, frame_id: str, stamp: Any
) -> Any:
    msg = factory()
    _set_header(msg, frame_id, stamp)
    height, width = pixels.shape[:2]
    msg.height, msg.width, msg.encoding = int(height), int(width), encoding
    msg.is_bigendian = 0
    msg.step = int(pixels[0].nbytes)
    msg.data = array.array("B", np.ascontiguousarray(pixels).tobytes())
    return msg


def image_to_msg(
    pixels: np.ndarray,
    factory: MessageFactory,
    *,
    encoding: str = "rgb8",
    frame_id: str = "",
    stamp: Any = None,
) -> Any:
    """An image as sensor_msgs/Image (from ``factory``), rows unpadded, little-endian.

    rgb8, bgr8: (H, W, 3) uint8 RGB; mono8: (H, W) grey, or RGB whose channels are equal;
    32FC1, 16UC1: (H, W) depth in metres (16UC1 in millimetres, rounded; depth that is not
    finite, not above 0 or beyond 65.535 m becomes 0, missing).
    """
    if encoding in ("32FC1", "16UC1"):
        raw = _depth_pixels(pixels, encoding)
    else:
        raw = _colour_pixels(pixels, encoding)
    return _image_msg(raw, encoding, factory, frame_id, stamp)


def depth_to_msg(depth_m: np.ndarray, factory: MessageFactory, **options: Any) -> Any:
    """(H, W) depth in metres as sensor_msgs/Image: image_to_msg with encoding 32FC1 unless
    options say 16UC1 (options: encoding, frame_id, stamp)."""
    return image_to_msg(depth_m, factory, **{"encoding": "32FC1", **options})


def _colour_pixels(image: np.ndarray, encoding: str) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"expected uint8 pixels, got {image.dtype}")
    if encoding == "mono8":
        if image.ndim == 3 and image.shape[2] == 3 and (image == image[:, :, :1]).all():
            image = image[:, :, 0]
        if image.ndim != 2:
            raise ValueError(f"mono8 takes (H, W) grey or grey RGB, got shape {image.shape}")
        return image
    if encoding not in ("rgb8", "bgr8"):
        raise ValueError(f"encoding must be rgb8, bgr8, mono8, 32FC1 or 16UC1, got {encoding!r}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected (H, W, 3) RGB, got shape {image.shape}")
    return image[:, :, ::-1] if encoding == "bgr8" else image


def _depth_pixels(depth_m: np.ndarray, encoding: str) -> np.ndarray:
    depth = np.asarray(depth_m, np.float32)
    if depth.ndim != 2:
        raise ValueError(f"expected (H, W) depth, got shape {depth.shape}")
    if encoding == "32FC1":
        return depth.astype("<f4")
    with np.errstate(invalid="ignore"):
        mm = np.rint(depth.astype(np.float64) * 1000.0)
        mm = np.where(np.isfinite(mm) & (mm > 0) & (mm <= 65535), mm, 0)
    return mm.astype("<u2")


# --- detections ---------------------------------------------------------------------------------


def _box_centre(bbox: Any) -> tuple[float, float]:
    """A BoundingBox2D's centre: vision_msgs 4 (Humble on) nests it in center.position, older
    releases have center.x and center.y."""
    centre = bbox.center
    point = getattr(centre, "position", centre)
    return float(point.x), float(point.y)


def _hypotheses(detection: Any) -> list[tuple[str, float]]:
    """(label, score) of each result: results[i].hypothesis.class_id/score (vision_msgs 3 on)
    or results[i].id/score (older)."""
    out = []
    for result in detection.results:
        hypothesis = getattr(result, "hypothesis", result)
        label = getattr(hypothesis, "class_id", getattr(hypothesis, "id", ""))
        out.append((str(label).lower(), float(hypothesis.score)))
    return out


def _median_depth_in(box: Any, depth_m: np.ndarray) -> float | None:
    cx, cy = _box_centre(box)
    half_w, half_h = float(box.size_x) / 2.0, float(box.size_y) / 2.0
    height, width = depth_m.shape
    col0, col1 = max(math.floor(cx - half_w), 0), min(math.ceil(cx + half_w), width)
    row0, row1 = max(math.floor(cy - half_h), 0), min(math.ceil(cy + half_h), height)
    inside = depth_m[row0:row1, col0:col1]
    valid = inside[np.isfinite(inside) & (inside >= 0.05) & (inside <= 20.0)]
    return float(np.median(valid)) if valid.size else None


def detections_from_msg(
    msg: Any,
    depth_m: np.ndarray | None = None,
    *,
    labels: Mapping[str, str] | None = None,
    categories: Sequence[str] = CATEGORIES,
) -> list[Detection]:
    """vision_msgs/Detection2DArray -> the detections of one panorama image.

    Each detection's best hypothesis whose label is one of ``categories`` (default the five;
    a server's model may have others: ``Client.model().classes``), or maps to one through
    ``labels`` (by default DEFAULT_LABELS; labels are matched without case), becomes a
    Detection; the rest are dropped. Its distance is the median depth inside its box, from
    ``depth_m`` aligned with the image the boxes are in (None without depth, or with none
    valid in the box). Scores are clipped to [0, 1].
    """
    names = {c.lower(): c for c in categories}
    names.update({k.lower(): v for k, v in (DEFAULT_LABELS if labels is None else labels).items()})
    out = []
    for detection in msg.detections:
        found = [
            (names[lab.lower()], s) for lab, s in _hypotheses(detection) if lab.lower() in names
        ]
        if not found:
            continue
        category, score = max(found, key=lambda item: item[1])
        distance = None if depth_m is None else _median_depth_in(detection.bbox, depth_m)
        out.append(Detection(category, min(max(score, 0.0), 1.0), distance))
    return out
