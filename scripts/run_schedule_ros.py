"""Run an exported schedule on the lab's TurtleBot4s: one TurtleBot4Navigator per namespace, non-blocking
goals, and the dependency graph's waits (``sim2real.executor.ScheduleExecutor``).

    python scripts/run_schedule_ros.py --schedule plan/ [--goal-timeout 120] [--retries 2] [--report run.json]

Runs only where ROS 2 (``rclpy``) and ``turtlebot4_navigation`` are importable: on the lab's machine,
after ``source /opt/ros/humble/setup.bash``; elsewhere it says so in one line. Each robot's pose is its
``/<namespace>/amcl_pose``. Ctrl-C cancels every robot's goal. The log of every goal sent, done,
failed and waited on is written to ``--report``.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

from gvdn.checkpoint import atomic_write_json
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from sim2real.executor import ACTIVE, FAILED, IDLE, SUCCEEDED, ExecutorConfig, ScheduleExecutor, load_schedule


class TurtleBot4Nav:
    """A ``Navigator`` over one robot's nav2 (TurtleBot4Navigator, which is nav2's BasicNavigator)."""

    def __init__(self, namespace: str, ros: dict[str, Any]) -> None:
        self.nav = ros["TurtleBot4Navigator"](namespace=namespace)
        self.ros, self.active, self.xy_yaw = ros, False, (math.nan, math.nan, math.nan)
        self.nav.create_subscription(ros["PoseWithCovarianceStamped"], "amcl_pose", self._on_pose, 10)

    def _on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.xy_yaw = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))

    def go_to(self, x: float, y: float, yaw: float) -> None:
        self.nav.goToPose(self.nav.getPoseStamped([x, y], math.degrees(yaw)))  # non-blocking
        self.active = True

    def status(self) -> str:
        if not self.active:
            return IDLE
        if not self.nav.isTaskComplete():
            return ACTIVE
        self.active = False
        return SUCCEEDED if self.nav.getResult() == self.ros["TaskResult"].SUCCEEDED else FAILED

    def cancel(self) -> None:
        if self.active:
            self.nav.cancelTask()
            self.active = False

    def pose(self) -> tuple[float, float, float]:
        return self.xy_yaw

    def spin(self) -> None:
        self.ros["rclpy"].spin_once(self.nav, timeout_sec=0.0)


def _ros() -> dict[str, Any]:
    try:
        import rclpy
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from nav2_simple_commander.robot_navigator import TaskResult
        from turtlebot4_navigation.turtlebot4_navigator import TurtleBot4Navigator
    except ImportError as exc:
        raise GvdnError(f"rclpy is not importable here ({exc.name}): run this on the lab's ROS 2 machine "
                        "after sourcing its setup.bash") from None
    return {"rclpy": rclpy, "PoseWithCovarianceStamped": PoseWithCovarianceStamped, "TaskResult": TaskResult,
            "TurtleBot4Navigator": TurtleBot4Navigator}


def run(argv: list[str] | None = None) -> int:
    """Execute the schedule on the robots; 0 when every waypoint was reached, 1 after an abort."""
    p = ArgumentParser(prog="run_schedule_ros.py", description=__doc__.splitlines()[0])
    p.add_argument("--schedule", required=True, help="the export-schedule folder (or its schedule.json)")
    p.add_argument("--goal-timeout", type=float, default=120.0, help="seconds a goal may take (default 120)")
    p.add_argument("--retries", type=int, default=2, help="sends of a failed goal before aborting (default 2)")
    p.add_argument("--report", default="run.json", help="where to write the log (default run.json)")
    args = p.parse_args(argv)
    schedule = load_schedule(args.schedule)
    ros = _ros()
    ros["rclpy"].init()
    navs = {name: TurtleBot4Nav(robot["namespace"], ros) for name, robot in schedule["robots"].items()}
    log: list[dict[str, Any]] = []
    start = time.monotonic()

    def note(level: str, text: str) -> None:
        log.append({"t": round(time.monotonic() - start, 3), "level": level, "text": text})
        print(f"{log[-1]['t']:8.2f} s  {level:5s} {text}", flush=True)

    executor = ScheduleExecutor(schedule, navs, log=note,
                                config=ExecutorConfig(goal_timeout=args.goal_timeout, retries=args.retries))

    def tick() -> None:
        for nav in navs.values():
            nav.spin()
        time.sleep(0.05)

    try:
        executor.run(clock=time.monotonic, tick=tick)
    except KeyboardInterrupt:
        executor.abort("Ctrl-C")
    finally:
        atomic_write_json(args.report, {"schedule": args.schedule, "aborted": executor.aborted, "log": log,
                                        "waypoints": {r: [vars(w) for w in ws] for r, ws in executor.logs.items()}})
        ros["rclpy"].shutdown()
    print(f"{'finished' if executor.finished else 'ABORTED: ' + str(executor.aborted)}; log in {args.report}")
    return 0 if executor.finished else 1


if __name__ == "__main__":
    sys.exit(run_cli(run))
