"""The lab's robots through ROS 2: one nav2 ``BasicNavigator`` per robot namespace, behind the executor's
``Navigator`` protocol.

API that ROS 2 Humble (nav2 1.1.10 or later) and Jazzy both have: nav2_simple_commander's
``BasicNavigator(node_name, namespace)``, ``setInitialPose``, ``goToPose`` (False: rejected),
``isTaskComplete``, ``getResult``, ``cancelTask``, its ``nav_to_pose_client.wait_for_server(timeout_sec)`` and
``TaskResult``; rclpy's ``init(signal_handler_options=)``, ``ok``, ``shutdown``, ``spin_once(node,
timeout_sec=)``, ``spin_until_future_complete``, ``Node.create_subscription`` and ``Node.create_client``, and
``QoSProfile``; lifecycle_msgs' ``GetState``, std_srvs' ``Empty``, geometry_msgs' ``PoseStamped`` and
``PoseWithCovarianceStamped``. Why not more of nav2_simple_commander:

- ``waitUntilNav2Active`` waits without a timeout and, with no pose yet, republishes the origin as AMCL's
  initial pose; instead each robot's ``bt_navigator`` and ``amcl`` lifecycle states are asked
  (``<ns>/<node>/get_state``) under a deadline.
- rclpy's own SIGINT handler would shut the context down before the runner could cancel the goals: it is
  not installed, and Ctrl-C reaches the runner, which cancels every goal.

Each robot's pose and covariance are its ``amcl_pose``, latched (transient local, depth 1, as AMCL publishes
it). AMCL publishes only on a filter update (0.25 m or 0.2 rad of motion), so once a goal succeeds the runner
asks for a no-motion update (``<ns>/request_nomotion_update``): a stopped robot's pose is fresh, and a moving
leaver's stale pose only errs towards the cell it leaves. The x-y covariance is the uncertainty the release
rule confirms with (``gvdn_lab.geometry.position_sigma``).
"""

from __future__ import annotations

import math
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
        from lifecycle_msgs.srv import GetState
        from nav2_simple_commander.robot_navigator import BasicNavigator, TaskResult
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import Empty
    except ImportError as exc:
        raise GvdnError(f"ROS 2 is not importable here ({exc}): run on the lab's machine after "
                        "'source /opt/ros/<distro>/setup.bash', or use --dry-run") from None
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    return {"rclpy": rclpy, "PoseStamped": PoseStamped, "PoseWithCovarianceStamped": PoseWithCovarianceStamped,
            "BasicNavigator": BasicNavigator, "TaskResult": TaskResult, "GetState": GetState, "Empty": Empty,
            "latched": latched, "no_signal_handlers": SignalHandlerOptions.NO}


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
        self.ros, self.robot, self.namespace, self.frame = ros, robot, namespace.strip("/"), frame
        try:
            self.nav = ros["BasicNavigator"](node_name=f"gvdn_{robot}", namespace=self.namespace)
        except TypeError:
            raise GvdnError("this nav2_simple_commander's BasicNavigator takes no namespace (nav2 older than Humble "
                            "1.1.10): update nav2 (apt upgrade ros-humble-nav2-simple-commander)") from None
        self.xy_yaw, self.sigma, self.active, self.rejected = (math.nan, math.nan, math.nan), math.inf, False, False
        self.problem: str | None = None
        self.nav.create_subscription(ros["PoseWithCovarianceStamped"], "amcl_pose", self._on_pose, ros["latched"])
        self.nomotion = self.nav.create_client(ros["Empty"], "request_nomotion_update")

    def _on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.xy_yaw = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        self.sigma = position_sigma(msg.pose.covariance)

    def spin(self, callbacks: int = 10) -> None:
        """Take what arrived (the pose among the navigator's own callbacks) without waiting: ``spin_once`` runs one
        ready callback at most."""
        for _ in range(callbacks):
            self.ros["rclpy"].spin_once(self.nav, timeout_sec=0.0)

    def ready(self) -> str | None:
        self.spin()
        if self.problem:
            return self.problem
        if not math.isfinite(self.xy_yaw[0]):
            return f"no pose on /{self.namespace}/amcl_pose yet (is AMCL running and localized?)"
        return None

    def go_to(self, x: float, y: float, yaw: float) -> None:
        accepted = self.nav.goToPose(pose_stamped(self.ros, self.nav, self.frame, x, y, yaw))
        self.active, self.rejected = bool(accepted), not accepted  # a rejected goal leaves the old result

    def status(self) -> str:
        if self.rejected:
            self.rejected = False
            return FAILED
        if not self.active:
            self.spin()
            return IDLE
        if not self.nav.isTaskComplete():  # spins the node (its pose too) for up to 0.1 s
            return ACTIVE
        self.active = False
        if self.nav.getResult() != self.ros["TaskResult"].SUCCEEDED:
            return FAILED
        self.nomotion.call_async(self.ros["Empty"].Request())  # AMCL publishes the pose it stopped at
        return SUCCEEDED

    def cancel(self) -> None:
        if self.active:
            self.nav.cancelTask()
        self.active = False

    def lifecycle_problem(self, deadline: float) -> str | None:
        """None once ``bt_navigator`` and ``amcl`` in the robot's namespace report the lifecycle state active
        (before ``deadline``, on ``time.monotonic``), else why not."""
        for node in ("bt_navigator", "amcl"):
            client = self.nav.create_client(self.ros["GetState"], f"{node}/get_state")
            label = None
            while label != "active":
                left = deadline - time.monotonic()
                if left <= 0:
                    return (f"{node} in /{self.namespace} is {label}, not active" if label else
                            f"{node} in /{self.namespace} is not active (no answer to get_state in time)")
                if not client.wait_for_service(timeout_sec=min(left, 1.0)):
                    continue
                future = client.call_async(self.ros["GetState"].Request())
                self.ros["rclpy"].spin_until_future_complete(self.nav, future, timeout_sec=min(left, 1.0))
                if future.done() and future.result() is not None:
                    label = future.result().current_state.label
                if label != "active":
                    time.sleep(min(0.2, max(deadline - time.monotonic(), 0.0)))
        return None

    def take_initial_pose(self, x: float, y: float, yaw: float, deadline: float) -> str | None:
        """Give AMCL this pose, again each second until its ``amcl_pose`` is there (a publish before discovery is
        lost), before ``deadline``; None once it is, else why not."""
        while time.monotonic() < deadline:
            self.nav.setInitialPose(pose_stamped(self.ros, self.nav, self.frame, x, y, yaw))
            until = time.monotonic() + 1.0
            while time.monotonic() < until:
                self.spin()
                if math.isfinite(self.xy_yaw[0]) and math.hypot(self.xy_yaw[0] - x, self.xy_yaw[1] - y) < 0.05:
                    return None
                time.sleep(0.05)
        return f"AMCL in /{self.namespace} did not take the initial pose ({x:.2f}, {y:.2f})"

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
        self.ros["rclpy"].init(signal_handler_options=self.ros["no_signal_handlers"])  # Ctrl-C is the runner's
        self.robots: dict[str, Nav2Robot] = {}
        try:
            for name, doc in schedule["robots"].items():
                frame = str(doc["start"].get("frame", "map"))  # the robot's map frame, as its waypoints
                self.robots[name] = Nav2Robot(self.ros, name, str(doc["namespace"]), frame)
            for name, robot in self.robots.items():
                robot.problem = self._await_nav2(robot, nav2_timeout)
                if robot.problem is None and set_initial_pose:
                    start = schedule["robots"][name]["start"]
                    robot.problem = robot.take_initial_pose(float(start["x"]), float(start["y"]),
                                                            float(start["yaw"]), time.monotonic() + nav2_timeout)
        except BaseException:
            self.shutdown()
            raise

    def _await_nav2(self, robot: Nav2Robot, timeout: float) -> str | None:
        """None once the robot's navigate_to_pose server answers and its nav2 is active, else why not."""
        if not robot.nav.nav_to_pose_client.wait_for_server(timeout_sec=min(timeout, 5.0)):
            return f"no navigate_to_pose action server in /{robot.namespace} (is nav2 running there?)"
        return robot.lifecycle_problem(time.monotonic() + timeout)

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
