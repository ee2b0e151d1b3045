"""Stand-in of rclpy.qos (Humble): the policies the runner sets."""

from enum import IntEnum


class DurabilityPolicy(IntEnum):
    SYSTEM_DEFAULT = 0
    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class ReliabilityPolicy(IntEnum):
    SYSTEM_DEFAULT = 0
    RELIABLE = 1
    BEST_EFFORT = 2


class QoSProfile:
    def __init__(self, **kwargs):
        if "history" not in kwargs and "depth" not in kwargs:
            raise ValueError("History and/or depth settings are required.")
        self.depth = kwargs.get("depth")
        self.durability = kwargs.get("durability", DurabilityPolicy.VOLATILE)
        self.reliability = kwargs.get("reliability", ReliabilityPolicy.RELIABLE)
