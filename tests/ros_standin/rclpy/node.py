"""Stand-in of rclpy.node.Node (Humble's constructor and the methods the runner calls), over the world."""

import math
import time

import rclpy


class _Time:
    def __init__(self, ns):
        self.nanoseconds = ns

    def to_msg(self):
        from builtin_interfaces_standin import Time
        return Time(sec=self.nanoseconds // 10**9, nanosec=self.nanoseconds % 10**9)


class _Clock:
    def now(self):
        return _Time(time.time_ns())


class _Future:
    def __init__(self, result):
        self._result = result

    def done(self):
        return True

    def result(self):
        return self._result


class _Client:
    """A service client of the world: lifecycle ``get_state`` and AMCL's ``request_nomotion_update``."""

    def __init__(self, srv_type, name, robot):
        self.srv_type, self.name, self.robot = srv_type, name, robot

    def wait_for_service(self, timeout_sec=None):
        if self.robot is not None and self.robot.nav2:
            return True
        time.sleep(min(timeout_sec if timeout_sec is not None else 1.0, 0.2))
        return False

    def call_async(self, request):
        import _world
        from lifecycle_msgs.srv import GetState, _State

        rclpy._check()
        if self.srv_type is GetState:
            active = self.robot is not None and self.robot.nav2 and self.robot.active
            return _Future(GetState.Response(_State(3, "active") if active else _State(2, "inactive")))
        if self.name.endswith("request_nomotion_update") and self.robot is not None:
            self.robot.advance()
            self.robot.publish()
            _world.log({"robot": "/" + self.name.strip("/").split("/")[0], "call": "request_nomotion_update"})
        return _Future(self.srv_type.Response())


class Node:
    def __init__(self, node_name, *, context=None, cli_args=None, namespace=None, use_global_arguments=True,
                 enable_rosout=True, start_parameter_services=True, parameter_overrides=None,
                 allow_undeclared_parameters=False, automatically_declare_parameters_from_overrides=False):
        if not rclpy.ok():
            raise RuntimeError("rclpy.init() has not been called")
        if not node_name or not node_name.replace("_", "a").isalnum():
            raise ValueError(f"invalid node name {node_name!r}")
        self._name, self._namespace = node_name, "/" + (namespace or "").strip("/")
        self._subscriptions = []  # [msg_type, full topic, callback, qos, serial delivered]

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
        from rclpy.qos import DurabilityPolicy

        latched = getattr(qos_profile, "durability", None) == DurabilityPolicy.TRANSIENT_LOCAL
        import _world
        robot = _world.robot(self._namespace)
        # a volatile subscriber sees only what is published after it subscribed
        seen = 0 if latched or robot is None else robot.published[3]
        self._subscriptions.append([msg_type, self._resolve(topic), callback, qos_profile, seen])
        return object()

    def create_client(self, srv_type, srv_name, *, qos_profile=None, callback_group=None):
        import _world
        return _Client(srv_type, self._resolve(srv_name), _world.robot(self._namespace))

    def destroy_node(self):
        self._subscriptions = []

    def _spin_one(self):
        """Deliver one ready message, as one executor callback: the newest ``amcl_pose`` a subscriber has not seen."""
        import _world
        from geometry_msgs.msg import PoseWithCovarianceStamped

        for sub in self._subscriptions:
            msg_type, topic, callback, _, seen = sub
            ns, _, name = topic.rpartition("/")
            robot = _world.robot(ns)
            if msg_type is not PoseWithCovarianceStamped or name != "amcl_pose" or robot is None:
                continue
            robot.advance()
            x, y, yaw, serial = robot.published
            if serial <= seen:
                continue
            sub[4] = serial
            msg = PoseWithCovarianceStamped()
            msg.header.frame_id = "map"
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            cov = [0.0] * 36
            cov[0] = cov[7] = robot.sigma ** 2
            msg.pose.covariance = cov
            callback(msg)
            return
