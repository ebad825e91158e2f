"""The ROS 2 helpers (client.ros2) on stand-in messages: grids and images round-trip exactly,
depth units, row padding, byte order, unknown cells, rotated origins, poses and frames, Nav2
goals and detections."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from client import OccupancyGrid, encode_grid
from client.ros2 import (
    MessageError,
    compose,
    depth_from_msg,
    depth_to_msg,
    detections_from_msg,
    goal_pose_msg,
    grid_from_msg,
    grid_to_msg,
    image_from_msg,
    image_to_msg,
    pose_from_odometry,
    pose_from_transform,
    quaternion_from_yaw,
    wrap_angle,
    yaw_from_quaternion,
)
from client.wire import decode_grid
from tests.client import ros2_standins as ros

# --- grids --------------------------------------------------------------------------------------

cells = st.sampled_from([-1, 0, 1, 19, 20, 50, 64, 65, 99, 100])
grids = st.builds(
    OccupancyGrid,
    hnp.arrays(np.int8, hnp.array_shapes(min_dims=2, max_dims=2, max_side=40), elements=cells),
    st.sampled_from([0.01, 0.025, 0.05, 0.1, 0.2, 1.0]),
    st.tuples(*[st.floats(-1e4, 1e4, allow_nan=False)] * 2),
)


def grid_msg(data: np.ndarray, resolution: float = 0.05, origin: tuple = (0.0, 0.0)) -> object:
    msg = ros.OccupancyGrid()
    msg.info.resolution, msg.info.height, msg.info.width = resolution, *data.shape
    msg.info.origin.position.x, msg.info.origin.position.y = origin
    msg.data = list(data.ravel())
    return msg


@settings(max_examples=60, deadline=None)
@given(grids)
def test_a_grid_round_trips_exactly_through_a_message(grid: OccupancyGrid) -> None:
    msg = grid_to_msg(grid, ros.OccupancyGrid, frame_id="map")
    assert msg.header.frame_id == "map" and (msg.info.height, msg.info.width) == grid.shape
    assert (msg.info.origin.orientation.z, msg.info.origin.orientation.w) == (0.0, 1.0)
    back = grid_from_msg(msg)
    np.testing.assert_array_equal(back.data, grid.data)
    assert back.data.dtype == np.int8
    assert (back.resolution_m, back.origin_xy) == (grid.resolution_m, grid.origin_xy)
    again = grid_to_msg(back, ros.OccupancyGrid)
    assert again.data == msg.data and again.info == msg.info


def test_the_float32_resolution_of_a_real_message_reads_back_as_the_decimal() -> None:
    grid = OccupancyGrid.empty((3, 4), 0.05, (1.0, -2.0))
    msg = grid_to_msg(grid, lambda: ros.OccupancyGrid(info=ros.Float32MapMetaData()))
    assert msg.info.resolution != 0.05  # the float32 the message holds
    assert grid_from_msg(msg).resolution_m == 0.05  # what a session's map_resolution_m is


def test_cells_keep_their_row_major_place_and_world_position() -> None:
    """Row i, column j of the message (data[i * width + j]) is the client's cell (i, j), and
    both put its centre at origin + ((j + 0.5) res, (i + 0.5) res): no vertical flip."""
    data = np.zeros((5, 7), np.int8)
    data[1, 4] = 100
    msg = grid_msg(data, 0.1, (2.0, -3.0))
    assert msg.data[1 * 7 + 4] == 100
    grid = grid_from_msg(msg)
    assert np.argwhere(grid.occupied()).tolist() == [[1, 4]]
    x, y = 2.0 + 4.5 * 0.1, -3.0 + 1.5 * 0.1
    assert grid.cell_to_world(1, 4) == pytest.approx((x, y))
    assert grid.world_to_cell(x, y) == (1, 4)


def test_unknown_cells_stay_unknown_in_every_form_of_data() -> None:
    data = np.array([[-1, 0, 100], [50, -1, 19]], np.int8)
    forms = [list(data.ravel()), array.array("b", data.tobytes()), data.tobytes(), data.ravel()]
    for form in forms:
        msg = grid_msg(data)
        msg.data = form
        grid = grid_from_msg(msg)
        np.testing.assert_array_equal(grid.data, data)
        assert grid.unknown().tolist() == [[True, False, False], [True, True, False]]
    # And so on the wire (decoded here without OpenCV, which a robot may not have).
    wire = encode_grid(grid_from_msg(msg), "npy")
    np.testing.assert_array_equal(decode_grid(**wire).data, data)


@pytest.mark.parametrize(
    ("values", "match"),
    [([0, 101], "-1 or 0..100"), ([-2, 0], "-1 or 0..100"), ([0, 300], "-128 to 127")],
)
def test_cell_values_out_of_range_are_refused(values: list[int], match: str) -> None:
    msg = grid_msg(np.zeros((1, 2), np.int8))
    msg.data = values
    with pytest.raises(MessageError, match=match):
        grid_from_msg(msg)


def test_a_grid_of_the_wrong_size_or_empty_is_refused() -> None:
    msg = grid_msg(np.zeros((2, 3), np.int8))
    msg.data = [0] * 5
    with pytest.raises(MessageError, match="5 cells, not 3 x 2"):
        grid_from_msg(msg)
    with pytest.raises(MessageError, match="empty"):
        grid_from_msg(ros.OccupancyGrid())


@pytest.mark.parametrize(
    "quaternion",
    [quaternion_from_yaw(math.pi / 2), quaternion_from_yaw(0.01), (0.01, 0.0, 0.0, 1.0)],
    ids=["yaw 90", "yaw 0.6 deg", "tilted"],
)
def test_a_rotated_map_origin_is_refused(quaternion: tuple[float, ...]) -> None:
    msg = grid_msg(np.zeros((2, 2), np.int8))
    q = msg.info.origin.orientation
    q.x, q.y, q.z, q.w = quaternion
    with pytest.raises(MessageError, match="rotated"):
        grid_from_msg(msg)


def test_an_origin_within_the_tolerance_and_any_z_is_taken() -> None:
    msg = grid_msg(np.zeros((2, 2), np.int8), origin=(1.5, 2.5))
    q = msg.info.origin.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(1e-8)
    msg.info.origin.position.z = 0.3
    assert grid_from_msg(msg).origin_xy == (1.5, 2.5)


# --- images -------------------------------------------------------------------------------------

images = hnp.arrays(np.uint8, st.tuples(st.integers(1, 24), st.integers(1, 24), st.just(3)))


@settings(max_examples=60, deadline=None)
@given(images, st.sampled_from(["rgb8", "bgr8"]))
def test_an_image_round_trips_exactly_through_a_message(rgb: np.ndarray, encoding: str) -> None:
    msg = image_to_msg(rgb, ros.Image, encoding=encoding, frame_id="camera")
    assert (msg.encoding, msg.step, msg.is_bigendian) == (encoding, rgb.shape[1] * 3, 0)
    back = image_from_msg(msg)
    assert back.dtype == np.uint8 and back.flags.c_contiguous
    np.testing.assert_array_equal(back, rgb)
    assert image_to_msg(back, ros.Image, encoding=encoding, frame_id="camera") == msg


def test_bgr8_is_reordered_to_rgb_and_mono8_repeated() -> None:
    bgr = ros.Image(height=1, width=2, encoding="bgr8", step=6, data=bytes([1, 2, 3, 4, 5, 6]))
    assert image_from_msg(bgr).tolist() == [[[3, 2, 1], [6, 5, 4]]]
    mono = ros.Image(height=2, width=1, encoding="mono8", step=1, data=bytes([7, 9]))
    assert image_from_msg(mono).tolist() == [[[7, 7, 7]], [[9, 9, 9]]]
    back = image_to_msg(image_from_msg(mono), ros.Image, encoding="mono8")
    assert (back.encoding, back.step, bytes(back.data)) == ("mono8", 1, mono.data)
    with pytest.raises(ValueError, match="mono8"):
        image_to_msg(image_from_msg(bgr), ros.Image, encoding="mono8")


def test_alpha_is_dropped() -> None:
    bgra = ros.Image(height=1, width=1, encoding="bgra8", step=4, data=bytes([1, 2, 3, 255]))
    rgba = ros.Image(height=1, width=1, encoding="rgba8", step=4, data=bytes([1, 2, 3, 255]))
    assert image_from_msg(bgra).tolist() == [[[3, 2, 1]]]
    assert image_from_msg(rgba).tolist() == [[[1, 2, 3]]]


def test_row_padding_is_skipped() -> None:
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    padded = np.full((2, 12), 0xEE, np.uint8)  # step 12: 9 bytes of pixels, 3 of padding
    padded[:, :9] = rgb.reshape(2, 9)
    msg = ros.Image(height=2, width=3, encoding="rgb8", step=12, data=padded.tobytes())
    np.testing.assert_array_equal(image_from_msg(msg), rgb)
    depth = np.array([[1000, 2000], [3000, 0]], "<u2")
    rows = np.zeros((2, 6), np.uint8)  # step 6: two 2-byte samples, 2 bytes of padding
    rows[:, :4] = depth.view(np.uint8).reshape(2, 4)
    msg = ros.Image(height=2, width=2, encoding="16UC1", step=6, data=rows.tobytes())
    assert depth_from_msg(msg).tolist() == [[1.0, 2.0], [3.0, 0.0]]


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        (ros.Image(height=1, width=2, encoding="rgb8", step=5, data=bytes(6)), "step 5"),
        (ros.Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(11)), "11 bytes"),
        (ros.Image(height=0, width=2, encoding="rgb8", step=6), "empty"),
        (ros.Image(height=1, width=1, encoding="yuv422", step=2, data=bytes(2)), "yuv422"),
        (ros.Image(height=1, width=1, encoding="16UC1", step=2, data=bytes(2)), "16UC1"),
    ],
)
def test_images_that_do_not_read_are_refused(msg: ros.Image, match: str) -> None:
    with pytest.raises(MessageError, match=match):
        image_from_msg(msg)


# --- depth --------------------------------------------------------------------------------------


def test_depth_units_millimetres_and_metres() -> None:
    mm = ros.Image(height=1, width=3, encoding="16UC1", step=6)
    mm.data = array.array("B", np.array([1500, 0, 65535], "<u2").tobytes())
    depth = depth_from_msg(mm)
    assert depth.dtype == np.float32 and depth.shape == (1, 3)
    np.testing.assert_array_equal(depth, np.array([[1.5, 0.0, 65.535]], np.float32))
    metres = ros.Image(height=1, width=3, encoding="32FC1", step=12)
    metres.data = np.array([1.5, np.nan, np.inf], "<f4").tobytes()
    np.testing.assert_array_equal(depth_from_msg(metres), [[1.5, np.nan, np.inf]])
    with pytest.raises(MessageError, match="rgb8"):
        depth_from_msg(ros.Image(height=1, width=1, encoding="rgb8", step=3, data=bytes(3)))


@pytest.mark.parametrize(("encoding", "sample"), [("16UC1", "u2"), ("32FC1", "f4")])
def test_big_endian_depth_is_read(encoding: str, sample: str) -> None:
    values = np.array([[1200, 7], [0, 4000]])
    little = values.astype("<" + sample).tobytes()
    big = values.astype(">" + sample).tobytes()
    assert little != big
    width = 2 * np.dtype(sample).itemsize
    msg = ros.Image(height=2, width=2, encoding=encoding, step=width, data=little)
    expected = depth_from_msg(msg)
    msg.is_bigendian, msg.data = 1, big
    np.testing.assert_array_equal(depth_from_msg(msg), expected)
    assert expected.dtype.isnative


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.uint16, hnp.array_shapes(min_dims=2, max_dims=2, max_side=20)))
def test_millimetre_depth_round_trips_exactly(mm: np.ndarray) -> None:
    height, width = mm.shape
    msg = ros.Image(height=height, width=width, encoding="16UC1", step=2 * width)
    msg.data = array.array("B", mm.astype("<u2").tobytes())
    assert depth_to_msg(depth_from_msg(msg), ros.Image, encoding="16UC1") == msg


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float32, hnp.array_shapes(min_dims=2, max_dims=2, max_side=20)))
def test_metre_depth_round_trips_exactly(depth: np.ndarray) -> None:
    back = depth_from_msg(depth_to_msg(depth, ros.Image))
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back.view(np.uint32), depth.view(np.uint32))  # NaNs too


def test_depth_that_16uc1_cannot_hold_becomes_missing() -> None:
    depth = np.array([[np.nan, np.inf, -1.0, 70.0, 0.0004, 2.0004]], np.float32)
    msg = depth_to_msg(depth, ros.Image, encoding="16UC1")
    assert np.frombuffer(msg.data, "<u2").tolist() == [0, 0, 0, 0, 0, 2000]


# --- poses, frames and goals --------------------------------------------------------------------


def odometry(x: float, y: float, yaw: float, frame: str = "odom") -> ros.Odometry:
    msg = ros.Odometry(header=ros.Header(frame_id=frame), child_frame_id="base_link")
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(yaw)
    return msg


@settings(max_examples=100, deadline=None)
@given(st.floats(-math.pi + 1e-6, math.pi - 1e-6), st.floats(0.1, 10.0))
def test_yaw_and_quaternion_agree(yaw: float, scale: float) -> None:
    x, y, z, w = quaternion_from_yaw(yaw)
    unnormalised = ros.Quaternion(x * scale, y * scale, z * scale, w * scale)
    assert yaw_from_quaternion(unnormalised) == pytest.approx(yaw, abs=1e-9)


def test_the_heading_is_counter_clockwise_from_x() -> None:
    # A quaternion with +z turns x towards y (left): REP 103, the server's heading.
    assert pose_from_odometry(odometry(1.0, 2.0, 0.5)) == pytest.approx((1.0, 2.0, 0.5))
    half = math.sqrt(0.5)
    assert yaw_from_quaternion(ros.Quaternion(0.0, 0.0, half, half)) == pytest.approx(math.pi / 2)
    tilted = ros.Quaternion(*quaternion_from_yaw(0.0))
    tilted.x, tilted.w = math.sin(0.05), math.cos(0.05)  # rolled 0.1 rad, facing +x
    assert yaw_from_quaternion(tilted) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(MessageError, match="not a rotation"):
        yaw_from_quaternion(ros.Quaternion(0.0, 0.0, 0.0, 0.0))


def test_odometry_in_the_map_frame_goes_through_the_map_to_odom_transform() -> None:
    tf = ros.TransformStamped(header=ros.Header(frame_id="map"), child_frame_id="odom")
    tf.transform.translation.x, tf.transform.translation.y = 1.0, 2.0
    q = tf.transform.rotation
    q.x, q.y, q.z, q.w = quaternion_from_yaw(math.pi / 2)
    map_from_odom = pose_from_transform(tf)
    assert pose_from_transform(tf.transform) == map_from_odom
    pose = compose(map_from_odom, pose_from_odometry(odometry(1.0, 0.0, math.pi / 2)))
    # 1 m along odom's x is 1 m along map's y; the headings add, wrapped to [-pi, pi).
    assert pose == pytest.approx((1.0, 3.0, -math.pi))
    assert compose((0.0, 0.0, 0.0), (4.0, 5.0, 0.25)) == (4.0, 5.0, 0.25)


def test_wrap_angle() -> None:
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(0.25) == pytest.approx(0.25)


def test_a_goal_pose_for_nav2() -> None:
    stamp = ros.Time(sec=12, nanosec=5)
    goal = goal_pose_msg(1.5, -2.0, math.pi / 3, ros.PoseStamped, frame_id="map", stamp=stamp)
    assert goal.header == ros.Header(stamp=stamp, frame_id="map")
    assert (goal.pose.position.x, goal.pose.position.y, goal.pose.position.z) == (1.5, -2.0, 0.0)
    assert yaw_from_quaternion(goal.pose.orientation) == pytest.approx(math.pi / 3)
    with pytest.raises(MessageError, match="not finite"):
        goal_pose_msg(math.nan, 0.0, 0.0, ros.PoseStamped)


# --- detections ---------------------------------------------------------------------------------


def box(cx: float, cy: float, w: float, h: float, old: bool = False) -> ros.BoundingBox2D:
    centre = ros.GeometryPose2D(cx, cy) if old else ros.VisionPose2D(ros.Point2D(cx, cy))
    return ros.BoundingBox2D(center=centre, size_x=w, size_y=h)


def hypothesis(label: str, score: float, old: bool = False) -> object:
    if old:
        return ros.OldObjectHypothesisWithPose(id=label, score=score)
    return ros.ObjectHypothesisWithPose(ros.ObjectHypothesis(class_id=label, score=score))


@pytest.mark.parametrize("old", [False, True], ids=["vision_msgs 4", "vision_msgs 2"])
def test_detections_from_boxes_with_their_median_depth(old: bool) -> None:
    depth = np.full((10, 10), 4.0, np.float32)
    depth[2:6, 2:6] = 1.5
    depth[2, 2] = np.nan
    msg = ros.Detection2DArray(
        detections=[
            ros.Detection2D(
                results=[hypothesis("person", 0.99, old), hypothesis("Dining Table", 0.7, old)],
                bbox=box(4.0, 4.0, 4.0, 4.0, old),
            ),
            ros.Detection2D(results=[hypothesis("toilet", 1.2, old)], bbox=box(9, 9, 6, 6, old)),
            ros.Detection2D(results=[hypothesis("person", 0.9, old)], bbox=box(5, 5, 2, 2, old)),
        ]
    )
    found = detections_from_msg(msg, depth)
    assert [(d.category, d.score, d.distance_m) for d in found] == [
        ("dining_table", 0.7, 1.5),  # the person is no category: the table's hypothesis counts
        ("toilet", 1.0, 4.0),  # score clipped; the box clipped to the image
    ]
    assert [d.distance_m for d in detections_from_msg(msg)] == [None, None]
    mine = detections_from_msg(msg, depth, labels={"person": "chair"})
    assert [d.category for d in mine] == ["chair", "toilet", "chair"]


def test_detections_of_a_models_own_classes() -> None:
    """A server whose model has other classes (HM3D's six): its class names are taken."""
    msg = ros.Detection2DArray(
        detections=[
            ros.Detection2D(results=[hypothesis("Plant", 0.8)], bbox=box(4, 4, 2, 2)),
            ros.Detection2D(results=[hypothesis("toilet", 0.6)], bbox=box(4, 4, 2, 2)),
            ros.Detection2D(results=[hypothesis("tv_monitor", 0.9)], bbox=box(4, 4, 2, 2)),
        ]
    )
    assert [d.category for d in detections_from_msg(msg)] == ["toilet"]  # the five by default
    six = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
    found = detections_from_msg(msg, categories=six, labels={})
    assert [(d.category, d.score) for d in found] == [
        ("plant", 0.8),
        ("toilet", 0.6),
        ("tv_monitor", 0.9),
    ]
