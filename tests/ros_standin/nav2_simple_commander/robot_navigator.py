"""Stand-in of nav2_simple_commander.robot_navigator (Humble 1.1.10 and later, Jazzy): ``BasicNavigator`` and
``TaskResult``, with the signatures of its robot_navigator.py, over the stand-in world's robot of the
navigator's namespace. As the real one: ``goToPose`` returns False for a rejected goal and keeps the previous
task's result; ``cancelTask`` needs a live context; ``setInitialPose`` only publishes."""

import math
import time
from enum import Enum

import _world
import rclpy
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
        self.result_future = None
        self.status = None

    def setInitialPose(self, initial_pose):
        rclpy._check()
        if self._robot is not None and self._robot.nav2:  # AMCL takes it and publishes its new pose
            self._robot.x, self._robot.y = initial_pose.pose.position.x, initial_pose.pose.position.y
            self._robot.publish()
        _world.log({"robot": self.get_namespace(), "call": "setInitialPose"})

    def waitUntilNav2Active(self, navigator="bt_navigator", localizer="amcl"):
        while True:  # the real one waits for the lifecycle nodes (and a pose) with no timeout
            time.sleep(0.1)

    def goToPose(self, pose, behavior_tree=""):
        rclpy._check()
        robot = self._robot
        while robot is None or not robot.nav2:  # the real one waits for the action server, forever
            time.sleep(0.1)
        if not isinstance(pose, PoseStamped):
            raise TypeError("goToPose takes a geometry_msgs/PoseStamped")
        _world.log({"robot": self.get_namespace(), "call": "goToPose", "x": pose.pose.position.x,
                    "y": pose.pose.position.y, "accepted": not robot.reject and robot.active})
        if robot.reject or not robot.active:
            return False  # rejected: result_future still holds the previous goal's
        robot.advance()
        q = pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        robot.goal, robot.state = (pose.pose.position.x, pose.pose.position.y, yaw), "active"
        self.result_future, self.status = robot, None
        return True

    def isTaskComplete(self):
        if not self.result_future:
            return True
        rclpy._check()
        time.sleep(0.002)
        robot = self.result_future
        robot.advance()
        self._spin_one()
        if robot.state == "active":
            return False
        self.status = {"succeeded": 4, "canceled": 5}.get(robot.state, 6)  # GoalStatus codes
        return True

    def getResult(self):
        return {4: TaskResult.SUCCEEDED, 5: TaskResult.CANCELED, 6: TaskResult.FAILED}.get(self.status,
                                                                                           TaskResult.UNKNOWN)

    def cancelTask(self):
        if self.result_future:
            rclpy._check()
            robot = self.result_future
            if robot.state == "active":
                robot.state = "canceled"
            _world.log({"robot": self.get_namespace(), "call": "cancelTask"})
