"""The robots behind the stand-in ROS 2 API: one per namespace of the JSON file ``GVDN_STANDIN_WORLD``.

Each drives straight to its goal. Its AMCL behaves as nav2's does: ``amcl_pose`` is published latched
(transient local, depth 1) at start-up, after an initial pose, after a ``request_nomotion_update``, and while
moving only once the robot has gone 0.25 m (or turned 0.2 rad) since the last one. A world entry may put a
robot off its start (``x``, ``y``), leave its nav2 down (``"nav2": false``), leave its lifecycle nodes
inactive (``"active": false``) or make its nav2 reject goals (``"reject": true``).
"""

import json
import math
import os
import time

_ROBOTS = {}
UPDATE_MIN_D, UPDATE_MIN_A = 0.25, 0.2  # AMCL's defaults (nav2_amcl)


class Robot:
    def __init__(self, doc):
        self.x, self.y, self.yaw = float(doc["x"]), float(doc["y"]), float(doc.get("yaw", 0.0))
        self.speed, self.sigma = float(doc.get("speed", 1.0)), float(doc.get("sigma", 0.02))
        self.nav2, self.active = bool(doc.get("nav2", True)), bool(doc.get("active", True))
        self.reject = bool(doc.get("reject", False))
        self.goal, self.state, self.last = None, "idle", time.monotonic()
        self.published = None  # the latched amcl_pose: (x, y, yaw, serial)
        self.serial = 0
        self.publish()

    def publish(self):
        self.serial += 1
        self.published = (self.x, self.y, self.yaw, self.serial)

    def advance(self):
        now = time.monotonic()
        dt, self.last = now - self.last, now
        if self.state == "active":
            gx, gy, gyaw = self.goal
            d = math.hypot(gx - self.x, gy - self.y)
            step = self.speed * dt
            if step >= d:
                self.x, self.y, self.yaw, self.state = gx, gy, gyaw, "succeeded"
            else:
                self.x += (gx - self.x) / d * step
                self.y += (gy - self.y) / d * step
        px, py, pyaw, _ = self.published
        turned = abs(math.remainder(self.yaw - pyaw, 2 * math.pi))
        if math.hypot(self.x - px, self.y - py) >= UPDATE_MIN_D or turned >= UPDATE_MIN_A:
            self.publish()


def robot(namespace):
    """The robot of ``namespace`` (None: nothing runs there)."""
    if not _ROBOTS:
        with open(os.environ["GVDN_STANDIN_WORLD"], encoding="utf-8") as f:
            for ns, doc in json.load(f)["robots"].items():
                _ROBOTS[ns.strip("/")] = Robot(doc)
    return _ROBOTS.get(namespace.strip("/"))


def log(event):
    """Append one line to the world's event log (``GVDN_STANDIN_LOG``): what the runner asked of the robots."""
    path = os.environ.get("GVDN_STANDIN_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(event) + "\n")
