#!/usr/bin/env python3
"""An example ROS 2 node (rclpy) that searches for an object with the VLV server and Nav2.

It subscribes to a colour camera, an aligned depth camera, odometry and the map (and, if given,
a detector's vision_msgs/Detection2DArray); at each place worth a look it turns in place with
Nav2's Spin behaviour, one image every 30 degrees counter-clockwise (the 12-view panorama),
sends the panorama, the detections and the map to the server's ``next_goal``, and drives to the
goal it answers with Nav2's NavigateToPose, telling the server how that went on the next call.
It ends when the server says ``stop`` (the object is near) or ``exhausted``, after
``max_scans`` scans, or on an error it cannot get past; the session is deleted on the way out.

docs/ros2.md says how to install and run it. This file is an example to adapt: it was written
against ROS 2 Humble's APIs but not run on a robot or under ROS here (ROS 2 cannot be installed
on the machines this project is built on); the conversions it calls (client.ros2) are tested.

    python3 examples/ros2/vlv_nav_node.py --ros-args -p category:=toilet
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import Any

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from nav2_msgs.action import NavigateToPose, Spin
from nav_msgs.msg import OccupancyGrid as GridMsg
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.duration import Duration
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import Image
from tf2_ros import Buffer, TransformException, TransformListener

from client import ApiError, Client, OccupancyGrid, TransportError
from client.ros2 import (
    compose,
    depth_from_msg,
    detections_from_msg,
    goal_pose_msg,
    grid_from_msg,
    image_from_msg,
    pose_from_odometry,
    pose_from_transform,
    wrap_angle,
)
from client.vocabulary import DIRECTION_STEP_RAD, DIRECTIONS

#: The client's TransportError is a failure of the connection itself (the server down, a
#: timeout, a broken answer); an ApiError is an answer. Only a TransportError whose code says
#: the request never left is tried again: after a lost answer the server may have taken the
#: call, and sending a panorama twice would add a node twice.
NOT_SENT = "UNREACHABLE"

#: The node's parameters and their defaults (docs/ros2.md describes each).
PARAMETERS: dict[str, Any] = {
    "server_url": "http://127.0.0.1:8000",
    "api_key": "",
    "category": "toilet",
    "method": "vlv",
    "world_frame": "map",
    "camera_topic": "/camera/color/image_raw",
    "depth_topic": "/camera/aligned_depth_to_color/image_raw",
    "odom_topic": "/odom",
    "map_topic": "/map",
    "detections_topic": "",
    "camera_yaw_offset_rad": 0.0,
    "agent_radius_m": 0.2,
    "map_margin_m": 1.0,
    "max_scans": 30,
    "goals_per_answer": 3,
    "goal_timeout_s": 90.0,
    "turn_timeout_s": 15.0,
    "settle_s": 0.5,
    "request_timeout_s": 30.0,
    "retries": 5,
    "retry_wait_s": 2.0,
}


class SearchOver(Exception):
    """The search cannot go on (the reason in the text)."""


def wait_for(future: Any, timeout_s: float) -> Any | None:
    """An rclpy future's result, or None if it is not done within timeout_s (the executor runs
    in another thread, so this thread may block)."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not done.wait(timeout_s):
        return None
    return future.result()


def resample_to(depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Depth brought to the colour image's size (nearest pixel), for boxes drawn on that image."""
    if depth.shape == shape:
        return depth
    rows = np.arange(shape[0]) * depth.shape[0] // shape[0]
    cols = np.arange(shape[1]) * depth.shape[1] // shape[1]
    return depth[rows][:, cols]


class VlvNavNode(Node):
    """The subscriptions and action clients; run() is the search, called from the main thread."""

    def __init__(self) -> None:
        super().__init__("vlv_nav")
        for name, default in PARAMETERS.items():
            self.declare_parameter(name, default)
        self.p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.latest: dict[str, tuple[float, Any]] = {}  # topic kind -> (received at, message)
        group = ReentrantCallbackGroup()
        sensor = qos_profile_sensor_data
        self._subscribe(Image, "camera_topic", "image", sensor, group)
        self._subscribe(Image, "depth_topic", "depth", sensor, group)
        self._subscribe(Odometry, "odom_topic", "odom", 20, group)
        # map_server and slam_toolbox publish the map latched: transient local, reliable.
        latched = QoSProfile(
            depth=1,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self._subscribe(GridMsg, "map_topic", "map", latched, group)
        if self.p["detections_topic"]:
            from vision_msgs.msg import Detection2DArray  # only with a detector

            self._subscribe(Detection2DArray, "detections_topic", "detections", 10, group)
        self.tf = Buffer()
        self.tf_listener = TransformListener(self.tf, self)
        self.navigate = ActionClient(self, NavigateToPose, "navigate_to_pose", callback_group=group)
        self.spin_client = ActionClient(self, Spin, "spin", callback_group=group)
        self.active_goal: Any = None

    def _subscribe(self, kind: Any, parameter: str, key: str, qos: Any, group: Any) -> None:
        def store(msg: Any) -> None:
            self.latest[key] = (time.monotonic(), msg)

        self.create_subscription(kind, self.p[parameter], store, qos, callback_group=group)

    # --- what the robot knows -------------------------------------------------------------------

    def message(self, key: str, after: float = 0.0, timeout_s: float = 10.0) -> Any:
        """The latest message of a kind received after ``after`` (time.monotonic())."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            received, msg = self.latest.get(key, (-1.0, None))
            if msg is not None and received >= after:
                return msg
            time.sleep(0.05)
        raise SearchOver(f"no {key} message on {self.p[key + '_topic']} for {timeout_s:.0f} s")

    def pose(self) -> tuple[float, float, float]:
        """The robot's (x, y, heading) in world_frame now: from an odometry message received
        after this call (not one from before the last move), through TF when its frame is
        another (world_frame <- odom, as AMCL or SLAM publish it)."""
        odom = self.message("odom", after=time.monotonic())
        pose = pose_from_odometry(odom)
        frame = odom.header.frame_id
        if frame == self.p["world_frame"]:
            return pose
        try:
            tf = self.tf.lookup_transform(
                self.p["world_frame"], frame, Time(), timeout=Duration(seconds=2.0)
            )
        except TransformException as exc:
            raise SearchOver(f"no transform {self.p['world_frame']} <- {frame}: {exc}") from exc
        return compose(pose_from_transform(tf), pose)

    def grid(self, pose: tuple[float, float, float]) -> OccupancyGrid:
        """The map in the client's form, cropped to what is known around the robot."""
        msg = self.message("map")
        if msg.header.frame_id and msg.header.frame_id != self.p["world_frame"]:
            raise SearchOver(f"the map is in {msg.header.frame_id}, not {self.p['world_frame']}")
        return grid_from_msg(msg).crop_to_known(self.p["map_margin_m"], include_xy=[pose[:2]])

    # --- moving ---------------------------------------------------------------------------------

    def _run_action(self, client: ActionClient, goal: Any, timeout_s: float) -> int | None:
        """Send an action goal and wait: its GoalStatus, or None after timeout_s (cancelled)."""
        if not client.wait_for_server(timeout_sec=10.0):
            raise SearchOver(f"the Nav2 action server for {type(goal).__name__} is not up")
        handle = wait_for(client.send_goal_async(goal), 10.0)
        if handle is None or not handle.accepted:
            return GoalStatus.STATUS_ABORTED
        self.active_goal = handle
        result = wait_for(handle.get_result_async(), timeout_s)
        self.active_goal = None
        if result is None:
            wait_for(handle.cancel_goal_async(), 5.0)
            return None
        return result.status

    def turn_to(self, heading: float) -> None:
        """Turn in place to a world heading with Nav2's Spin (counter-clockwise is positive)."""
        goal = Spin.Goal()
        goal.target_yaw = float(wrap_angle(heading - self.pose()[2]))
        goal.time_allowance = Duration(seconds=self.p["turn_timeout_s"]).to_msg()
        status = self._run_action(self.spin_client, goal, self.p["turn_timeout_s"] + 5.0)
        if status != GoalStatus.STATUS_SUCCEEDED:
            raise SearchOver(f"the turn to {math.degrees(heading):.0f} deg failed ({status})")

    def pursue(self, goals_xy: np.ndarray) -> str:
        """Drive to the first goal Nav2 reaches: "reached", "timeout" or "infeasible"."""
        for gx, gy in goals_xy[: self.p["goals_per_answer"]]:
            x, y, _ = self.pose()
            heading = math.atan2(gy - y, gx - x)  # arrive facing the way it went
            stamp = self.get_clock().now().to_msg()
            goal = NavigateToPose.Goal()
            goal.pose = goal_pose_msg(
                gx, gy, heading, PoseStamped, frame_id=self.p["world_frame"], stamp=stamp
            )
            status = self._run_action(self.navigate, goal, self.p["goal_timeout_s"])
            if status is None:
                return "timeout"
            if status == GoalStatus.STATUS_SUCCEEDED:
                return "reached"
            self.get_logger().info(f"Nav2 did not reach ({gx:.2f}, {gy:.2f}): status {status}")
        return "infeasible"

    # --- seeing ---------------------------------------------------------------------------------

    def view(self) -> tuple[np.ndarray, list[Any]]:
        """One image (RGB) and its detections, from messages received after the robot settled."""
        after = time.monotonic() + self.p["settle_s"]
        time.sleep(self.p["settle_s"])
        rgb = image_from_msg(self.message("image", after))
        if not self.p["detections_topic"]:
            return rgb, []
        depth = resample_to(depth_from_msg(self.message("depth", after)), rgb.shape[:2])
        return rgb, detections_from_msg(self.message("detections", after), depth)

    def scan(self) -> tuple[tuple[float, float, float], list[np.ndarray], list[list[Any]]]:
        """The panorama: image i faces the start heading + i x 30 degrees (counter-clockwise).
        Answers the pose to send with it (the camera's heading at image 0)."""
        x, y, heading = self.pose()
        images, detections = [], []
        for i in range(DIRECTIONS):
            if i:
                self.turn_to(heading + i * DIRECTION_STEP_RAD)
            rgb, found = self.view()
            images.append(rgb)
            detections.append(found)
        return (x, y, wrap_angle(heading + self.p["camera_yaw_offset_rad"])), images, detections

    # --- the search -----------------------------------------------------------------------------

    def call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        """A client call, tried again while the server cannot be reached or is busy (a 503, which
        leaves a session as it was)."""
        for attempt in range(self.p["retries"] + 1):
            try:
                return fn(*args, **kwargs)
            except TransportError as exc:
                if exc.code != NOT_SENT:
                    raise SearchOver(f"{what}: the answer was lost ({exc})") from exc
                problem = f"the server cannot be reached ({exc})"
            except ApiError as exc:
                if exc.status != 503:
                    raise
                problem = f"the server is busy ({exc.code}: {exc.message})"
            self.get_logger().warning(f"{what}: {problem}; attempt {attempt + 1}")
            time.sleep(self.p["retry_wait_s"])
        raise SearchOver(f"{what}: gave up after {self.p['retries'] + 1} attempts")

    def run(self) -> str:
        """The search, to its end: answers how it ended."""
        p, log = self.p, self.get_logger()
        first = grid_from_msg(self.message("map", timeout_s=60.0))
        key = p["api_key"] or None  # None: the VLV_API_KEY environment variable, if set
        with Client(p["server_url"], api_key=key, timeout=p["request_timeout_s"]) as c:
            sid = self.call(
                "create_session",
                c.create_session,
                p["category"],
                method=p["method"],
                map_resolution_m=first.resolution_m,
                agent_radius_m=p["agent_radius_m"],
            )
            log.info(f"session {sid}: watch it at {c.view_url(sid)}")
            try:
                return self.search(c, sid)
            finally:
                with contextlib.suppress(ApiError, TransportError):
                    c.delete_session(sid)

    def search(self, c: Client, sid: str) -> str:
        log = self.get_logger()
        feedback: str | None = None
        pose, images, detections = self.scan()
        for scans in range(1, self.p["max_scans"] + 1):
            if images is None:
                pose = self.pose()
            answer = self.call(
                "next_goal",
                c.next_goal,
                sid,
                pose,
                images=images,
                detections=detections,
                grid=self.grid(pose),
                feedback=feedback,
            )
            if answer.action in ("stop", "exhausted"):
                log.info(f"{answer.action} after {scans} calls (score {answer.score:.2f})")
                return answer.action
            feedback = self.pursue(answer.goals_xy)
            log.info(f"direction {answer.direction} of node {answer.node}: {feedback}")
            images = detections = None
            if feedback != "infeasible":
                pose, images, detections = self.scan()
        return "budget"


def main() -> None:
    rclpy.init()
    node = VlvNavNode()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        outcome = node.run()
        node.get_logger().info(f"search over: {outcome}")
    except ApiError as exc:  # e.g. 404 SESSION_NOT_FOUND (expired), 422 POSE_OUTSIDE_MAP
        node.get_logger().error(f"the server refused a call: {exc}")
    except (SearchOver, ValueError) as exc:  # client.ros2's MessageError is a ValueError
        node.get_logger().error(f"search over: {exc}")
    except KeyboardInterrupt:
        pass
    finally:
        if node.active_goal is not None:
            node.active_goal.cancel_goal_async()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
