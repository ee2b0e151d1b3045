"""Stand-in of rclpy.node.Node (Humble's constructor and the methods the runner calls)."""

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


class Node:
    def __init__(self, node_name, *, context=None, cli_args=None, namespace=None, use_global_arguments=True,
                 enable_rosout=True, start_parameter_services=True, parameter_overrides=None,
                 allow_undeclared_parameters=False, automatically_declare_parameters_from_overrides=False):
        if not rclpy.ok():
            raise RuntimeError("rclpy.init() has not been called")
        if not node_name or not node_name.replace("_", "a").isalnum():
            raise ValueError(f"invalid node name {node_name!r}")
        self._name, self._namespace = node_name, "/" + (namespace or "").strip("/")
        self._subscriptions = []
        self._destroyed = False

    def get_name(self):
        return self._name

    def get_namespace(self):
        return self._namespace

    def get_clock(self):
        return _Clock()

    def create_subscription(self, msg_type, topic, callback, qos_profile, *, callback_group=None,
                            event_callbacks=None, raw=False):
        full = topic if topic.startswith("/") else f"{self._namespace.rstrip('/')}/{topic}"
        self._subscriptions.append((msg_type, full, callback))
        return object()

    def destroy_node(self):
        self._destroyed = True

    def _spin(self):
        """Deliver what the world publishes: each robot's ``amcl_pose``."""
        import _world
        from geometry_msgs.msg import PoseWithCovarianceStamped
        for msg_type, topic, callback in self._subscriptions:
            ns, _, name = topic.rpartition("/")
            robot = _world.robot(ns)
            if msg_type is PoseWithCovarianceStamped and name == "amcl_pose" and robot is not None:
                robot.advance()
                msg = PoseWithCovarianceStamped()
                msg.pose.pose.position.x, msg.pose.pose.position.y = robot.x, robot.y
                msg.pose.pose.orientation.z = __import__("math").sin(robot.yaw / 2)
                msg.pose.pose.orientation.w = __import__("math").cos(robot.yaw / 2)
                cov = [0.0] * 36
                cov[0] = cov[7] = robot.sigma ** 2
                msg.pose.covariance = cov
                callback(msg)
