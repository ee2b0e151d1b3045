"""Stand-in of rclpy.node.Node (Humble's constructor and the methods the runner calls), over the world.

Everything a node has (subscriptions, service clients, action clients) offers the executor at most one ready
callback at a time (``_ready``), computed from the world's state now: nothing arrives without a spin."""

import math
import time

import _world

import rclpy
from rclpy.task import Future


class _Time:
    def __init__(self, nanoseconds):
        self.nanoseconds = nanoseconds

    def to_msg(self):
        from builtin_interfaces_standin import Time
        return Time(sec=self.nanoseconds // 10**9, nanosec=self.nanoseconds % 10**9)


class _Clock:
    def now(self):
        return _Time(time.time_ns())


def _pose_msg(published):
    from builtin_interfaces_standin import Time
    from geometry_msgs.msg import PoseWithCovarianceStamped

    x, y, yaw, sigma, stamp, _ = published
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = "map"
    msg.header.stamp = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    cov = [0.0] * 36
    cov[0] = cov[7] = sigma ** 2
    msg.pose.covariance = cov
    return msg


class _Subscription:
    def __init__(self, node, msg_type, topic, callback, qos):
        from rclpy.qos import DurabilityPolicy

        self.topic, self.callback = topic, callback
        ns, _, self.name = topic.rpartition("/")
        self.robot = _world.robot(ns)
        latched = getattr(qos, "durability", None) == DurabilityPolicy.TRANSIENT_LOCAL
        # a volatile subscriber sees only what is published after it subscribed
        self.seen = 0 if latched or self.robot is None or self.robot.published is None else self.robot.published[5]

    def _ready(self):
        robot = self.robot
        if self.name != "amcl_pose" or robot is None:
            return None
        robot.advance()
        if robot.published is None or robot.published[5] <= self.seen:
            return None
        published = robot.published

        def deliver():
            self.seen = published[5]
            self.callback(_pose_msg(published))
        return deliver


class _Publisher:
    def __init__(self, node, msg_type, topic):
        self.topic, self.created = topic, time.monotonic()
        ns, _, self.name = topic.rpartition("/")
        self.robot = _world.robot(ns)

    def publish(self, msg):
        rclpy._check()
        if self.name != "initialpose" or self.robot is None:
            return
        p, cov = msg.pose.pose.position, list(msg.pose.covariance)
        lost = time.monotonic() - self.created < _world.DISCOVERY  # AMCL has not matched this publisher yet
        taken = not lost and self.robot.amcl_alive()
        _world.log({"robot": "/" + self.robot.ns, "call": "initialpose", "x": p.x, "y": p.y,
                    "sigma": math.sqrt(max(cov[0], cov[7])), "taken": taken})
        if taken:
            self.robot.initial_pose(p.x, p.y, cov)


class _Client:
    """A service client of the world: the lifecycle nodes' ``get_state`` and AMCL's ``request_nomotion_update``."""

    def __init__(self, srv_type, name, robot):
        self.srv_type, self.name, self.robot = srv_type, name, robot
        self.pending = []  # [future, asked at]

    def service_is_ready(self):
        robot = self.robot
        if robot is None:
            return False
        if self.name.endswith("bt_navigator/get_state"):
            return robot.nav2_listed()
        return robot.amcl_alive()  # amcl/get_state, request_nomotion_update

    def wait_for_service(self, timeout_sec=None):
        left = math.inf if timeout_sec is None else timeout_sec
        while rclpy.ok() and not self.service_is_ready() and left > 0:  # Humble's loop
            time.sleep(0.25)
            left -= 0.25
        return self.service_is_ready()

    def call_async(self, request):
        rclpy._check()
        future = Future()
        self.pending.append([future, time.monotonic()])
        if self.name.endswith("request_nomotion_update"):
            _world.log({"robot": "/" + self.name.strip("/").split("/")[0], "call": "request_nomotion_update"})
        return future

    def _ready(self):
        from lifecycle_msgs.srv import GetState, _State

        for item in self.pending:
            future, asked = item
            if future.done() or time.monotonic() - asked < _world.LATENCY or not self.service_is_ready():
                continue
            if self.name.endswith("bt_navigator/get_state") and not self.robot.nav2_answers():
                continue

            def answer(future=future, item=item):
                self.pending.remove(item)
                if self.srv_type is GetState:
                    up = self.robot.active and (self.robot.nav2 or not self.name.endswith("bt_navigator/get_state"))
                    future.set_result(GetState.Response(_State(3, "active") if up else _State(2, "inactive")))
                else:
                    self.robot.advance()
                    self.robot.filter_update()
                    future.set_result(self.srv_type.Response())
            return answer
        return None


class Node:
    def __init__(self, node_name, *, context=None, cli_args=None, namespace=None, use_global_arguments=True,
                 enable_rosout=True, start_parameter_services=True, parameter_overrides=None,
                 allow_undeclared_parameters=False, automatically_declare_parameters_from_overrides=False):
        if not rclpy.ok():
            raise RuntimeError("rclpy.init() has not been called")
        if not node_name or not node_name.replace("_", "a").isalnum():
            raise ValueError(f"invalid node name {node_name!r}")
        self._name, self._namespace = node_name, "/" + (namespace or "").strip("/")
        self._entities = []
        self._robot = _world.robot(self._namespace)

    def get_name(self):
        return self._name

    def get_namespace(self):
        return self._namespace

    def get_clock(self):
        return _Clock()

    def _resolve(self, name):
        return name if name.startswith("/") else f"{self._namespace.rstrip('/')}/{name}"

    def create_subscription(self, msg_type, topic, callback, qos_profile, *, callback_group=None,
                            event_callbacks=None, raw=False):
        sub = _Subscription(self, msg_type, self._resolve(topic), callback, qos_profile)
        self._entities.append(sub)
        return sub

    def create_publisher(self, msg_type, topic, qos_profile, *, callback_group=None, event_callbacks=None):
        return _Publisher(self, msg_type, self._resolve(topic))

    def create_client(self, srv_type, srv_name, *, qos_profile=None, callback_group=None):
        client = _Client(srv_type, self._resolve(srv_name), _world.robot(self._namespace))
        self._entities.append(client)
        return client

    def destroy_node(self):
        self._entities = []

    def _ready(self):
        if self._robot is not None and self._robot.take_error():
            from rclpy._rclpy_pybind11 import RCLError
            raise RCLError("failed to take response: the wait set's guard condition is invalid")
        for entity in self._entities:
            callback = entity._ready()
            if callback is not None:
                return callback
        return None
