"""The lab's robots through ROS 2: one nav2 ``BasicNavigator`` per robot namespace, behind the executor's
``Navigator`` protocol.

Only API that ROS 2 Humble and Jazzy both have is used (nav2_simple_commander's ``BasicNavigator(node_name,
namespace)``, ``setInitialPose(initial_pose)``, ``waitUntilNav2Active(navigator, localizer)``,
``goToPose(pose, behavior_tree)``, ``isTaskComplete()``, ``getResult()``, ``cancelTask()``, its
``nav_to_pose_client.wait_for_server(timeout_sec)`` and ``TaskResult``; rclpy's ``init``, ``shutdown``,
``spin_once(node, timeout_sec)`` and ``Node.create_subscription``; geometry_msgs' ``PoseStamped`` and
``PoseWithCovarianceStamped``). Each robot's pose and covariance are its ``amcl_pose``: AMCL publishes it on
each filter update (a stopped robot's pose does not change), and its x-y covariance is the uncertainty the
release rule confirms with (``gvdn_lab.geometry.position_sigma``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Any

from gvdn_lab.errors import GvdnError
from gvdn_lab.executor import ACTIVE, FAILED, IDLE, SUCCEEDED
from gvdn_lab.geometry import position_sigma


def import_ros() -> dict[str, Any]:
    """The ROS 2 modules the runner uses; a one-line error where they are not importable."""
    try:
        import rclpy
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
        from nav2_simple_commander.robot_navigator import BasicNavigator, TaskResult
    except ImportError as exc:
        raise GvdnError(f"ROS 2 is not importable here ({exc}): run on the lab's machine after "
                        "'source /opt/ros/<distro>/setup.bash', or use --dry-run") from None
    return {"rclpy": rclpy, "PoseStamped": PoseStamped, "PoseWithCovarianceStamped": PoseWithCovarianceStamped,
            "BasicNavigator": BasicNavigator, "TaskResult": TaskResult}


def pose_stamped(ros: Mapping[str, Any], node: Any, frame: str, x: float, y: float, yaw: float) -> Any:
    """A ``PoseStamped`` at map-frame x, y (m) facing ``yaw`` (rad), stamped now."""
    pose = ros["PoseStamped"]()
    pose.header.frame_id = frame
    pose.header.stamp = node.get_clock().now().to_msg()
    pose.pose.position.x, pose.pose.position.y = float(x), float(y)
    pose.pose.orientation.z, pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return pose


class Nav2Robot:
    """One robot: its ``BasicNavigator`` (node ``gvdn_<robot>`` in its namespace) and its ``amcl_pose``."""

    def __init__(self, ros: Mapping[str, Any], robot: str, namespace: str, frame: str) -> None:
        self.ros, self.robot, self.namespace, self.frame = ros, robot, namespace, frame
        self.nav = ros["BasicNavigator"](node_name=f"gvdn_{robot}", namespace=namespace)
        self.xy_yaw, self.sigma, self.active = (math.nan, math.nan, math.nan), math.inf, False
        self.problem: str | None = None
        self.nav.create_subscription(ros["PoseWithCovarianceStamped"], "amcl_pose", self._on_pose, 10)

    def _on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.xy_yaw = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        self.sigma = position_sigma(msg.pose.covariance)

    def spin(self) -> None:
        """Take the messages that arrived (the pose) without waiting."""
        self.ros["rclpy"].spin_once(self.nav, timeout_sec=0.0)

    def ready(self) -> str | None:
        self.spin()
        if self.problem:
            return self.problem
        if not math.isfinite(self.xy_yaw[0]):
            return f"no pose on /{self.namespace}/amcl_pose yet (is AMCL running and localized?)"
        return None

    def go_to(self, x: float, y: float, yaw: float) -> None:
        self.nav.goToPose(pose_stamped(self.ros, self.nav, self.frame, x, y, yaw))
        self.active = True

    def status(self) -> str:
        if not self.active:
            self.spin()
            return IDLE
        if not self.nav.isTaskComplete():  # spins the node (its pose too) for up to 0.1 s
            return ACTIVE
        self.active = False
        return SUCCEEDED if self.nav.getResult() == self.ros["TaskResult"].SUCCEEDED else FAILED

    def cancel(self) -> None:
        if self.active:
            self.nav.cancelTask()
        self.active = False

    def pose(self) -> tuple[float, float, float]:
        return self.xy_yaw

    def uncertainty(self) -> float:
        return self.sigma


class Ros2Fleet:
    """Every robot of a schedule on ROS 2: ``rclpy.init``, one ``Nav2Robot`` per namespace, each one's nav2 awaited
    (``nav2_timeout`` s; a robot whose nav2 is not active, or has no navigate_to_pose server, is named by the
    preflight), after its start pose is given to AMCL with ``set_initial_pose``."""

    def __init__(self, schedule: Mapping[str, Any], *, nav2_timeout: float = 60.0,
                 set_initial_pose: bool = False) -> None:
        self.ros = import_ros()
        self.ros["rclpy"].init()
        self.robots: dict[str, Nav2Robot] = {}
        try:
            for name, doc in schedule["robots"].items():
                frame = str(doc["start"].get("frame", "map"))  # the robot's map frame, as its waypoints
                robot = self.robots[name] = Nav2Robot(self.ros, name, str(doc["namespace"]), frame)
                if set_initial_pose:
                    start = doc["start"]
                    robot.nav.setInitialPose(pose_stamped(self.ros, robot.nav, frame, float(start["x"]),
                                                          float(start["y"]), float(start["yaw"])))
            for robot in self.robots.values():
                robot.problem = self._await_nav2(robot, nav2_timeout)
        except BaseException:
            self.shutdown()
            raise

    def _await_nav2(self, robot: Nav2Robot, timeout: float) -> str | None:
        """None once the robot's nav2 is active and its navigate_to_pose server answers, else why not."""
        if not robot.nav.nav_to_pose_client.wait_for_server(timeout_sec=min(timeout, 5.0)):
            return f"no navigate_to_pose action server in /{robot.namespace} (is nav2 running there?)"
        waiter = threading.Thread(target=robot.nav.waitUntilNav2Active,
                                  kwargs={"navigator": "bt_navigator", "localizer": "amcl"}, daemon=True)
        waiter.start()
        waiter.join(timeout)
        if waiter.is_alive():
            return f"nav2 in /{robot.namespace} not active within {timeout:g} s"
        return None

    def sleep(self, seconds: float) -> None:
        """Wait between polls, taking the robots' messages meanwhile."""
        end = time.monotonic() + seconds
        for robot in self.robots.values():
            robot.spin()
        left = end - time.monotonic()
        if left > 0:
            time.sleep(left)

    def shutdown(self) -> None:
        """Cancel what is active, destroy the nodes, shut rclpy down (safe to call twice)."""
        for robot in self.robots.values():
            try:
                robot.cancel()
                robot.nav.destroy_node()
            except Exception:
                pass
        self.robots = {}
        rclpy = self.ros["rclpy"]
        if rclpy.ok():
            rclpy.shutdown()
