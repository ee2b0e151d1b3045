"""Run an exported schedule on the lab's TurtleBot4s: one TurtleBot4Navigator per namespace, non-blocking
goals, and the dependency graph's waits (``gvdn_lab.executor.ScheduleExecutor``).

    python scripts/run_schedule_ros.py --schedule plan/ [--goal-timeout 120] [--retries 2]
                                       [--out lab_run.rrd] [--report lab_run.json]

Runs only where ROS 2 (``rclpy``) and ``turtlebot4_navigation`` are importable: on the lab's machine,
after ``source /opt/ros/humble/setup.bash``; elsewhere it says so in one line. Each robot's pose is its
``/<namespace>/amcl_pose``. Ctrl-C cancels every robot's goal. The run is logged and judged as
``rollout-physics`` logs a simulated one (``sim2real.lab_run``): the same JSON report (every goal
sent, done, failed and waited on; clearances, arrivals, crossing order, the verdict) and the same
Rerun layout, written even after an abort or Ctrl-C.
"""

from __future__ import annotations

import math
import time
from typing import Any

from gvdn.checkpoint import atomic_write_json
from gvdn.cli.common import ArgumentParser, run_cli
from gvdn.errors import GvdnError
from gvdn.provenance import provenance
from gvdn.relational import RelationalNetwork
from gvdn_lab.executor import ACTIVE, FAILED, IDLE, SUCCEEDED, ExecutorConfig, layout_of
from gvdn_lab.geometry import position_sigma
from sim2real.cli import summary_table
from sim2real.executor import load_schedule
from sim2real.lab_run import ReportedRun
from sim2real.recording import Recorder


class TurtleBot4Nav:
    """A ``Navigator`` over one robot's nav2 (TurtleBot4Navigator, which is nav2's BasicNavigator)."""

    def __init__(self, namespace: str, ros: dict[str, Any]) -> None:
        self.nav = ros["TurtleBot4Navigator"](namespace=namespace)
        self.ros, self.active, self.xy_yaw, self.sigma = ros, False, (math.nan, math.nan, math.nan), math.inf
        self.nav.create_subscription(ros["PoseWithCovarianceStamped"], "amcl_pose", self._on_pose, 10)

    def _on_pose(self, msg: Any) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.xy_yaw = (p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))
        self.sigma = position_sigma(msg.pose.covariance)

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

    def uncertainty(self) -> float:
        return self.sigma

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
    p.add_argument("--out", default="lab_run.rrd", help="the Rerun recording (default lab_run.rrd)")
    p.add_argument("--report", default="lab_run.json", help="the JSON report (default lab_run.json)")
    args = p.parse_args(argv)
    schedule = load_schedule(args.schedule)
    ros = _ros()
    ros["rclpy"].init()
    navs = {name: TurtleBot4Nav(robot["namespace"], ros) for name, robot in schedule["robots"].items()}
    network = RelationalNetwork(schedule["network"]["weights"], schedule["network"]["names"], warn=False)
    recorder = Recorder(args.out, layout=layout_of(schedule), n_agents=len(navs), name="lab_run", network=network)
    lab_run = ReportedRun(schedule, navs, config=ExecutorConfig(goal_timeout=args.goal_timeout, retries=args.retries),
                          hooks=recorder, echo=lambda line: print(line, flush=True))

    def tick() -> None:
        for nav in navs.values():
            nav.spin()
        time.sleep(0.05)

    try:
        finished = lab_run.run(clock=time.monotonic, tick=tick)
    finally:
        ros["rclpy"].shutdown()
        report = lab_run.report()
        recorder.close()
        report.recording = args.out
        atomic_write_json(args.report, {**report.to_dict(), "run": {**provenance(argv), "schedule_file": args.schedule,
                                                                    "network": network.to_dict()}})
    print(summary_table(report))
    print(f"report: {args.report}   recording: {args.out}")
    return 0 if finished else 1


def main(argv: list[str] | None = None) -> int:
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
