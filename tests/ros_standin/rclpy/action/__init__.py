"""Stand-in of rclpy.action's ``ActionClient`` (Humble's signatures) over the world's nav2 ``navigate_to_pose``:
every answer (goal accepted or rejected, feedback, result, cancel) arrives only through the executor's spin,
and never from a dead or hung server."""

import time

import _world
from action_msgs.msg import GoalStatus

import rclpy
from rclpy.task import Future

_STATUS = {"executing": GoalStatus.STATUS_EXECUTING, "canceling": GoalStatus.STATUS_CANCELING,
           "succeeded": GoalStatus.STATUS_SUCCEEDED,
           "canceled": GoalStatus.STATUS_CANCELED, "aborted": GoalStatus.STATUS_ABORTED}


class _Response:
    def __init__(self, **fields):
        self.__dict__.update(fields)


class ClientGoalHandle:
    def __init__(self, client, goal, accepted):
        self._client, self._goal, self._accepted = client, goal, accepted

    @property
    def accepted(self):
        return self._accepted

    @property
    def status(self):
        return _STATUS.get(self._goal.state, GoalStatus.STATUS_UNKNOWN)

    def get_result_async(self):
        rclpy._check()
        future = Future()
        self._client._results.append([self, future])
        return future

    def cancel_goal_async(self):
        rclpy._check()
        future = Future()
        self._client._cancels.append([self, future, time.monotonic()])
        _world.log({"robot": "/" + self._goal.robot.ns, "call": "cancel_goal",
                    "answered": self._goal.robot.nav2_answers()})
        return future


class ActionClient:
    def __init__(self, node, action_type, action_name, *, callback_group=None, goal_service_qos_profile=None,
                 result_service_qos_profile=None, cancel_service_qos_profile=None, feedback_sub_qos_profile=None,
                 status_sub_qos_profile=None):
        self._node, self._action_type = node, action_type
        self._name = node._resolve(action_name)
        self._robot = _world.robot(self._name.rpartition("/")[0]) if self._name.endswith("navigate_to_pose") else None
        self._sends, self._results, self._cancels, self._feedback = [], [], [], []
        node._entities.append(self)

    def server_is_ready(self):
        return self._robot is not None and self._robot.nav2_listed()

    def wait_for_server(self, timeout_sec=None):
        left = float("inf") if timeout_sec is None else timeout_sec
        while rclpy.ok() and not self.server_is_ready() and left > 0.0:  # Humble's loop
            time.sleep(0.25)
            left -= 0.25
        return self.server_is_ready()

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):
        rclpy._check()
        if not isinstance(goal, self._action_type.Goal):
            raise TypeError("send_goal_async takes the action's Goal")
        p = goal.pose.pose.position
        q = goal.pose.pose.orientation
        import math
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        future = Future()
        robot = self._robot
        if robot is not None:
            _world.log({"robot": "/" + robot.ns, "call": "send_goal", "x": p.x, "y": p.y,
                        "answered": robot.nav2_answers(), "accepted": robot.nav2_answers() and not robot.reject
                        and robot.active})
            self._sends.append([robot.send_goal(p.x, p.y, yaw), future, time.monotonic(), feedback_callback])
        return future

    def destroy(self):
        self._sends, self._results, self._cancels = [], [], []

    def _ready(self):
        robot, now = self._robot, time.monotonic()
        if robot is None:
            return None
        robot.advance()
        if not robot.nav2_answers():
            return None
        for item in self._sends:
            sent = item[2]
            if now - sent >= _world.LATENCY:
                def answer(item=item):
                    self._sends.remove(item)
                    handle = ClientGoalHandle(self, item[0], robot.answer_goal(item[0]))
                    if handle.accepted and item[3] is not None:
                        self._feedback.append([handle, item[3], time.monotonic()])
                    item[1].set_result(handle)
                return answer
        for item in self._cancels:
            asked = item[2]
            if now - asked >= _world.LATENCY:
                def cancel(item=item):
                    self._cancels.remove(item)
                    code = robot.cancel_goal(item[0]._goal)
                    item[1].set_result(_Response(return_code=code, goals_canceling=[item[0]] if code == 0 else []))
                return cancel
        for item in self._results:
            handle, _future = item
            if handle._goal.state in ("succeeded", "canceled", "aborted"):
                def result(item=item):
                    self._results.remove(item)
                    item[1].set_result(_Response(status=item[0].status, result=self._action_type.Result()))
                return result
        for item in self._feedback:
            handle, _callback, last = item
            if handle._goal.state != "executing":
                continue
            if now - last >= _world.FEEDBACK_PERIOD:
                def feedback(item=item):
                    item[2] = time.monotonic()
                    fb = self._action_type.Feedback()
                    ex, ey = robot.estimate()
                    fb.current_pose.pose.position.x, fb.current_pose.pose.position.y = ex, ey
                    goal = item[0]._goal
                    fb.distance_remaining = ((goal.x - ex) ** 2 + (goal.y - ey) ** 2) ** 0.5
                    item[1](_Response(goal_id=None, feedback=fb))
                return feedback
        return None
