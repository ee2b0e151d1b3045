"""The robots behind the stand-in ROS 2 API: one per namespace of the JSON file ``GVDN_STANDIN_WORLD``."""

import json
import math
import os
import time

_ROBOTS = {}


class Robot:
    def __init__(self, doc):
        self.x, self.y, self.yaw = float(doc["x"]), float(doc["y"]), float(doc.get("yaw", 0.0))
        self.speed, self.sigma = float(doc.get("speed", 1.0)), float(doc.get("sigma", 0.02))
        self.nav2 = bool(doc.get("nav2", True))
        self.goal, self.state, self.last = None, "idle", time.monotonic()
        self.goals, self.cancels = 0, 0

    def advance(self):
        now = time.monotonic()
        dt, self.last = now - self.last, now
        if self.state != "active":
            return
        gx, gy, gyaw = self.goal
        d = math.hypot(gx - self.x, gy - self.y)
        step = self.speed * dt
        if step >= d:
            self.x, self.y, self.yaw, self.state = gx, gy, gyaw, "succeeded"
        else:
            self.x += (gx - self.x) / d * step
            self.y += (gy - self.y) / d * step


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
