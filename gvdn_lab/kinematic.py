"""Robots without a lab: each drives straight to its goal at a fixed speed and reports exactly where it is.

A ``Navigator`` (``gvdn_lab.executor``) for ``run_lab.py --dry-run``, which runs a plan through the same
executor, preflight and report as the lab does, with nothing of ROS 2 (and for the stand-in ROS 2 robots of
the tests). Poses are in the robot's map frame; time is the ``clock`` given (seconds).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

from gvdn_lab.executor import ACTIVE, IDLE, SUCCEEDED
from gvdn_lab.stop import StopSignals


class KinematicRobot:
    """Starts at ``start`` (map x, y, yaw); a goal is driven to in a straight line at ``speed`` m/s, then its
    heading taken at once. ``sigma`` is the uncertainty it reports (its pose is exact)."""

    def __init__(self, start: tuple[float, float, float], *, clock: Callable[[], float], speed: float = 0.5,
                 sigma: float = 0.01) -> None:
        self.x, self.y, self.yaw = (float(v) for v in start)
        self.clock, self.speed, self.sigma = clock, speed, sigma
        self.goal: tuple[float, float, float] | None = None
        self.state, self.last = IDLE, clock()

    def _advance(self) -> None:
        now = self.clock()
        dt, self.last = max(now - self.last, 0.0), now
        if self.state != ACTIVE or self.goal is None:
            return
        gx, gy, gyaw = self.goal
        dx, dy = gx - self.x, gy - self.y
        dist, step = math.hypot(dx, dy), self.speed * dt
        if step >= dist:
            self.x, self.y, self.yaw, self.state = gx, gy, gyaw, SUCCEEDED
        else:
            self.x, self.y, self.yaw = self.x + dx / dist * step, self.y + dy / dist * step, math.atan2(dy, dx)

    def go_to(self, x: float, y: float, yaw: float) -> None:
        self._advance()
        self.goal, self.state = (x, y, yaw), ACTIVE

    def status(self) -> str:
        self._advance()
        return self.state

    def cancel(self) -> None:
        self._advance()
        self.state, self.goal = IDLE, None

    def pose(self) -> tuple[float, float, float]:
        self._advance()
        return self.x, self.y, self.yaw

    def uncertainty(self) -> float:
        return self.sigma


class KinematicFleet:
    """Kinematic robots at the schedule's start waypoints, as a ``gvdn_lab.runner.Fleet`` (``run_lab.py
    --dry-run``): their goals are cancelled at once, and they never stop answering."""

    def __init__(self, schedule: Mapping[str, Any], *, speed: float, clock: Callable[[], float],
                 stop: StopSignals | None = None) -> None:
        self.robots = {name: KinematicRobot((float(doc["start"]["x"]), float(doc["start"]["y"]),
                                             float(doc["start"]["yaw"])), clock=clock, speed=speed)
                       for name, doc in schedule["robots"].items()}
        self.stop = stop or StopSignals()

    def sleep(self, seconds: float) -> None:
        self.stop.check()
        time.sleep(seconds)
        self.stop.check()

    def faults(self) -> dict[str, str]:
        return {}

    def halt(self, bound: float) -> dict[str, str]:
        for robot in self.robots.values():
            robot.cancel()
        return dict.fromkeys(self.robots, "stopped")

    def shutdown(self) -> None:
        pass
