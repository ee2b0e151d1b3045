"""Waypoint controllers for differential drive: the Create 3's rotate-then-go, and TurtleBot4's nav2.

Each robot: turn in place to face the target, drive towards it with heading correction and a
stopping profile, stop within a tolerance, optionally turn to a final heading, never reverse.
Commands respect the drive limits (speed, turn rate, linear and angular acceleration), scaled per
robot (a slow robot), and are converted to wheel speeds that never exceed the wheel's top speed.
Vectorised over robots: arrays are (n_robots,). ``PROFILES`` names the two ways of driving.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOLD, ROTATE, DRIVE, ALIGN = 0, 1, 2, 3
MODE_NAMES = ("hold", "rotate", "drive", "align")


@dataclass(frozen=True)
class DriveLimits:
    """iRobot Create 3 figures (see models/turtlebot4/README.md)."""

    max_linear: float = 0.306  # m/s
    max_angular: float = 1.9  # rad/s
    max_linear_accel: float = 0.9  # m/s^2
    max_angular_accel: float = 0.9 / (0.233 / 2)  # rad/s^2: the same 0.9 m/s^2 at each wheel's rim
    wheel_radius: float = 0.03575  # m
    wheel_separation: float = 0.233  # m

    @property
    def max_wheel_speed(self) -> float:
        """rad/s at the wheel that gives ``max_linear``."""
        return self.max_linear / self.wheel_radius


@dataclass(frozen=True)
class WaypointConfig:
    """Tuning of the rotate-then-go behaviour.

    ``position_tolerance`` (m): arrived when this close. ``heading_tolerance`` (rad): stop
    turning and start driving once facing the target this well. ``reengage_distance`` (m): an
    arrived robot pushed further than this from its target starts again. ``drive_heading_gain``
    (1/s): heading correction while driving. ``max_drive_heading_error`` (rad): beyond it the robot
    stops and turns again. ``settle_speed`` / ``settle_turn``: below these it counts as stopped.
    """

    position_tolerance: float = 0.02
    heading_tolerance: float = 0.03
    reengage_distance: float = 0.05
    drive_heading_gain: float = 3.0
    max_drive_heading_error: float = 0.35
    settle_speed: float = 0.01
    settle_turn: float = 0.05
    final_heading: bool = False
    """Once within ``position_tolerance``, turn in place to the goal's heading (nav2's goal yaw)."""
    yaw_tolerance: float = 0.25
    """rad: the final heading is reached this well."""


@dataclass(frozen=True)
class ControllerProfile:
    """How a robot is driven to its next cell: the controller's limits and tuning, and the navigator's
    timing around each goal (``goal_latency`` s before a goal is acted on, ``waypoint_pause`` s of
    standing still after it is reached, as nav2's waypoint follower does)."""

    name: str
    limits: DriveLimits
    waypoint: WaypointConfig
    goal_latency: float = 0.0
    waypoint_pause: float = 0.0
    tracking: float = 0.02
    """m: how far off the straight line between cell centres it drives and stops (the error budget's
    tracking term; ``scripts/tracking_error.py`` measures it)."""
    tolerance_name: str = "goal tolerance"
    """What its ``position_tolerance`` is called where a lab sets it."""


PROFILES: dict[str, ControllerProfile] = {
    # The Create 3's own drive goals: its top speed and turn rate, a tight stop.
    "create3": ControllerProfile(name="create3", limits=DriveLimits(), waypoint=WaypointConfig()),
    # TurtleBot4's nav2 (turtlebot4_navigation/config/nav2.yaml): max_vel_x 0.26 m/s, max_vel_theta 1.0
    # rad/s, yaw_goal_tolerance 0.25 rad, a goal heading along the move, waypoint_pause_duration 200 ms, and
    # about 0.3 s for the planner and behaviour tree per goal; xy_goal_tolerance 0.05 m, not the shipped
    # 0.25 m, which the error budget refuses for 0.8 m cells (--goal-tolerance 0.25 shows it).
    "tb4-nav2": ControllerProfile(
        name="tb4-nav2",
        limits=DriveLimits(max_linear=0.26, max_angular=1.0),
        waypoint=WaypointConfig(position_tolerance=0.05, heading_tolerance=0.4, reengage_distance=0.35,
                                drive_heading_gain=2.0, max_drive_heading_error=0.8, final_heading=True,
                                yaw_tolerance=0.25),
        goal_latency=0.3,
        waypoint_pause=0.2,
        tracking=0.04,
        tolerance_name="nav2's xy_goal_tolerance",
    ),
}


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class WaypointController:
    """Rotate-then-go controller for ``n_robots`` robots.

    ``update(poses (n, 3), dt)`` returns commanded (v, w), each (n,), after the acceleration
    limits; ``wheel_speeds(v, w)`` turns them into left/right wheel speeds (rad/s).
    """

    def __init__(self, *, n_robots: int, limits: DriveLimits | None = None, config: WaypointConfig | None = None):
        self.limits = limits or DriveLimits()
        self.config = config or WaypointConfig()
        self.n = n_robots
        self.targets = np.zeros((n_robots, 2))
        self.mode = np.full(n_robots, HOLD)
        self.active = np.zeros(n_robots, dtype=bool)  # has a target to pursue
        self.v = np.zeros(n_robots)
        self.w = np.zeros(n_robots)
        self.goal_yaw = np.full(n_robots, np.nan)  # final heading of the current goal (nan: none)
        self.speed_scale = np.ones(n_robots)  # per-robot scale of the top speeds (a slower robot)
        self.anchor = np.full((n_robots, 2), np.nan)  # where each holding robot stopped (odometry)
        self.mode_before = self.mode.copy()

    def set_target(self, robot: int, xy: np.ndarray, yaw: float | None = None) -> None:
        """Send one robot to (x, y), with a final heading ``yaw`` when the profile asks for one; it turns
        first, then drives."""
        self.goal_yaw[robot] = np.nan if yaw is None or not self.config.final_heading else yaw
        self.targets[robot] = xy
        self.active[robot] = True
        self.mode[robot] = ROTATE

    def hold(self, robot: int, xy: np.ndarray) -> None:
        """Keep one robot at (x, y) (at the start, and after its last move): it only moves back if pushed away."""
        self.goal_yaw[robot] = np.nan
        if self.mode[robot] != HOLD:
            self.anchor[robot] = np.nan  # set from the next update's odometry
        self.targets[robot] = xy
        self.active[robot] = True
        self.mode[robot] = HOLD

    def update(self, poses: np.ndarray, dt: float, *,
               odometry: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One control tick: poses (n, 3) x, y, yaw -> commanded forward speeds v (n,) m/s and yaw rates w (n,)
        rad/s, within the speed and acceleration limits over ``dt`` seconds (v >= 0: never reverse).

        A holding robot starts again only when it is pushed: when ``odometry`` (n, 3) (what the wheels
        measure; default ``poses``) has moved more than ``reengage_distance`` from where it stopped. A
        drifting localization estimate alone never moves a robot that has stopped, as on a real robot.
        """
        cfg, lim = self.config, self.limits
        ref = poses[:, :2] if odometry is None else odometry[:, :2]
        unset = np.isnan(self.anchor[:, 0])
        self.anchor[unset] = ref[unset]
        delta = self.targets - poses[:, :2]
        dist = np.hypot(delta[:, 0], delta[:, 1])
        bearing = np.arctan2(delta[:, 1], delta[:, 0])
        err = wrap_angle(bearing - poses[:, 2])
        along = dist * np.cos(err)

        mode = self.mode
        self.mode_before = mode.copy()
        # Transitions.
        pushed = (mode == HOLD) & self.active & (np.hypot(*(ref - self.anchor).T) > cfg.reengage_distance)
        mode[pushed] = ROTATE
        close = dist < cfg.position_tolerance
        has_yaw = ~np.isnan(self.goal_yaw)
        yaw_err = wrap_angle(np.where(has_yaw, self.goal_yaw, poses[:, 2]) - poses[:, 2])
        mode[(mode != HOLD) & (mode != ALIGN) & close & has_yaw] = ALIGN
        mode[(mode != HOLD) & (mode != ALIGN) & close] = HOLD
        mode[(mode == ALIGN) & (np.abs(yaw_err) < cfg.yaw_tolerance)] = HOLD
        stopped = (mode == HOLD) & (self.mode_before != HOLD)
        self.anchor[stopped] = ref[stopped]
        aligned = (mode == ROTATE) & (np.abs(err) < cfg.heading_tolerance)
        mode[aligned] = DRIVE
        # Never reverse: a target behind (overshoot) or far off the heading means stop and turn again.
        lost = (mode == DRIVE) & ((along <= 0) | (np.abs(err) > cfg.max_drive_heading_error))
        mode[lost] = ROTATE

        v_des = np.zeros(self.n)
        w_des = np.zeros(self.n)
        rot = mode == ROTATE
        # Turn with a stopping profile so the turn ends on the bearing: |w| <= sqrt(2 alpha |err|).
        w_des[rot] = np.sign(err[rot]) * np.minimum(
            lim.max_angular, np.sqrt(2 * lim.max_angular_accel * 0.8 * np.abs(err[rot]))
        )
        aln = mode == ALIGN
        w_des[aln] = np.sign(yaw_err[aln]) * np.minimum(
            lim.max_angular, np.sqrt(2 * lim.max_angular_accel * 0.8 * np.abs(yaw_err[aln]))
        )
        drv = mode == DRIVE
        v_des[drv] = np.minimum(lim.max_linear, np.sqrt(2 * lim.max_linear_accel * 0.8 * np.maximum(along[drv], 0)))
        w_des[drv] = cfg.drive_heading_gain * err[drv]
        max_v, max_w = lim.max_linear * self.speed_scale, lim.max_angular * self.speed_scale
        v_des = np.minimum(v_des, max_v)
        w_des = np.maximum(np.minimum(w_des, max_w), -max_w)

        # Acceleration limits, then the speed limits (v >= 0: never reverse). (minimum/maximum: np.clip is slow.)
        dv, dw = lim.max_linear_accel * dt, lim.max_angular_accel * dt
        v = np.maximum(np.minimum(v_des, self.v + dv), self.v - dv)
        w = np.maximum(np.minimum(w_des, self.w + dw), self.w - dw)
        w = np.maximum(np.minimum(w, max_w), -max_w)
        # Keep the outer wheel within its top speed: give turning priority, slow the forward speed.
        v_cap = np.maximum(lim.max_linear - np.abs(w) * (lim.wheel_separation / 2), 0.0)
        self.v = np.maximum(np.minimum(v, v_cap), 0.0)
        self.w = w
        return self.v.copy(), self.w.copy()

    def wheel_speeds(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right wheel speeds (rad/s), each (n,), for body speeds v (m/s) and w (rad/s)."""
        half, r = self.limits.wheel_separation / 2, self.limits.wheel_radius
        return (v - w * half) / r, (v + w * half) / r

    def arrived(self, poses: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """(n,) bool: holding (the controller judged its goal reached, within ``position_tolerance``, and
        has not been pushed since) and physically still (``velocities`` (n, 2) from odometry).

        ``poses`` (n, 3) is accepted for symmetry with ``update``; a noisy estimate does not un-arrive a
        robot, as nav2's stateful goal checker does not.
        """
        cfg = self.config
        del poses
        still = (np.abs(velocities[:, 0]) < cfg.settle_speed) & (np.abs(velocities[:, 1]) < cfg.settle_turn)
        return (self.mode == HOLD) & still
