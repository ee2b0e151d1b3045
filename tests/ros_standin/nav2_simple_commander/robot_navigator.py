"""Stand-in of nav2_simple_commander.robot_navigator (Humble): ``BasicNavigator`` and ``TaskResult``, with the
signatures of Humble's robot_navigator.py, over the stand-in world's robot of the navigator's namespace."""

import math
import time
from enum import Enum

import _world
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node


class TaskResult(Enum):
    UNKNOWN = 0
    SUCCEEDED = 1
    CANCELED = 2
    FAILED = 3


class _ActionClient:
    def __init__(self, robot):
        self._robot = robot

    def wait_for_server(self, timeout_sec=None):
        if self._robot is not None and self._robot.nav2:
            return True
        time.sleep(min(timeout_sec if timeout_sec is not None else 1.0, 0.2))
        return False


class BasicNavigator(Node):
    def __init__(self, node_name="basic_navigator", namespace=""):
        super().__init__(node_name=node_name, namespace=namespace)
        self._robot = _world.robot(namespace)
        self.nav_to_pose_client = _ActionClient(self._robot)
        self.initial_pose_received = False

    def _require(self):
        if self._robot is None or not self._robot.nav2:
            raise RuntimeError(f"nothing answers in {self.get_namespace()}")
        return self._robot

    def setInitialPose(self, initial_pose):
        if not isinstance(initial_pose, PoseStamped):
            raise TypeError("setInitialPose takes a geometry_msgs/PoseStamped")
        robot = self._require()
        robot.x, robot.y = initial_pose.pose.position.x, initial_pose.pose.position.y
        self.initial_pose_received = True
        _world.log({"robot": self.get_namespace(), "call": "setInitialPose"})

    def waitUntilNav2Active(self, navigator="bt_navigator", localizer="amcl"):
        while self._robot is None or not self._robot.nav2:
            time.sleep(0.1)  # the real one waits for the lifecycle nodes, forever

    def goToPose(self, pose, behavior_tree=""):
        if not isinstance(pose, PoseStamped):
            raise TypeError("goToPose takes a geometry_msgs/PoseStamped")
        if not pose.header.frame_id:
            raise ValueError("a goal needs a frame_id")
        robot = self._require()
        robot.advance()
        q = pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        robot.goal, robot.state = (pose.pose.position.x, pose.pose.position.y, yaw), "active"
        robot.goals += 1
        _world.log({"robot": self.get_namespace(), "call": "goToPose", "x": pose.pose.position.x,
                    "y": pose.pose.position.y})
        return True

    def isTaskComplete(self):
        robot = self._require()
        time.sleep(0.002)
        self._spin()
        robot.advance()
        return robot.state != "active"

    def getResult(self):
        state = self._require().state
        return {"succeeded": TaskResult.SUCCEEDED, "canceled": TaskResult.CANCELED}.get(state, TaskResult.UNKNOWN)

    def cancelTask(self):
        robot = self._require()
        if robot.state == "active":
            robot.state = "canceled"
        robot.cancels += 1
        _world.log({"robot": self.get_namespace(), "call": "cancelTask"})
