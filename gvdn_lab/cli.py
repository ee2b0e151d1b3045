"""``python3 plan/run_lab.py``: run the exported plan it sits in on the lab's robots (ROS 2, nav2), or with
``--dry-run`` on kinematic robots, with nothing of ROS.

Before anything moves, a preflight checks every robot (nav2 active in its namespace, its localized pose at
its start cell, its covariance within the error budget) and refuses to start otherwise, naming who and
why; ``--preflight-only`` stops there. The report and the run log (``lab_run.json``, ``lab_run.log`` in
``--out``) are written in every case, after an abort or Ctrl-C too. Exit status: 0 finished, 1 aborted or
refused by the preflight, 2 bad input, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from gvdn_lab.errors import GvdnError
from gvdn_lab.executor import SCHEDULE_FILE, SCHEMA, SCHEMA_FILE, layout_of
from gvdn_lab.kinematic import KinematicRobot
from gvdn_lab.live import DEFAULT_URL
from gvdn_lab.runner import LOG_FILE, LabRun, RunnerConfig
from gvdn_lab.schedule_check import verify_schedule

MAX_SCHEDULE_BYTES = 16 * 1024 * 1024


def parser(plan: Path) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="run_lab.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--plan", type=Path, default=plan, help="the exported plan folder (its schedule.json)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the report and log (default: PLAN/lab_runs/<UTC date-time>)")
    p.add_argument("--goal-timeout", type=float, default=120.0, help="s a goal may stay active before it is sent again")
    p.add_argument("--retries", type=int, default=2, help="sends of a failed goal before the run aborts")
    p.add_argument("--goal-tolerance", type=float, default=0.05,
                   help="m: nav2's xy_goal_tolerance on the robots (for the error budget)")
    p.add_argument("--start-tolerance", type=float, default=RunnerConfig().start_tolerance,
                   help="m a robot may stand from its start cell at the preflight")
    p.add_argument("--nav2-timeout", type=float, default=60.0, help="s to wait for each robot's nav2 to be active")
    p.add_argument("--set-initial-pose", action="store_true",
                   help="give each robot's AMCL its start cell's pose before the preflight")
    p.add_argument("--preflight-only", action="store_true", help="check every robot, move nothing")
    p.add_argument("--dry-run", action="store_true", help="kinematic robots instead of ROS 2 (no lab needed)")
    p.add_argument("--speed", type=float, default=0.5, help="m/s of the --dry-run robots")
    p.add_argument("--connect", nargs="?", const=DEFAULT_URL, default=None, metavar="URL",
                   help=f"live view: stream the run to a Rerun viewer (needs rerun-sdk; default URL {DEFAULT_URL})")
    p.add_argument("--serve", action="store_true",
                   help="live view: serve the Rerun web viewer from here (needs rerun-sdk; http://localhost:9090)")
    return p


def read_schedule(plan: Path) -> dict:
    """The plan's ``schedule.json``, verified as ``rollout-physics --schedule`` verifies it
    (``gvdn_lab.schedule_check``): refused in one line when it is not exactly its own plan's schedule."""
    path = plan / SCHEDULE_FILE if plan.is_dir() else plan
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_SCHEDULE_BYTES + 1)
    except OSError as exc:
        raise GvdnError(f"cannot read {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_SCHEDULE_BYTES:
        raise GvdnError(f"{path} is larger than {MAX_SCHEDULE_BYTES} bytes: not a schedule")
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError) as exc:
        raise GvdnError(f"{path} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA or not isinstance(doc.get("robots"), dict):
        raise GvdnError(f"{path} is not a gvdn schedule (schema {SCHEMA})")
    schema_file = path.parent / SCHEMA_FILE
    schema = schema_file.read_text(encoding="utf-8") if schema_file.is_file() else None
    try:
        layout = layout_of(doc)
    except (KeyError, TypeError, AttributeError) as exc:
        raise GvdnError(f"{path}: malformed schedule layout (missing or mistyped {exc!s:.60})") from None
    verify_schedule(doc, layout, source=str(path), schema=schema)  # what rollout-physics --schedule checks
    return doc


def default_out(plan: Path) -> Path:
    """``PLAN/lab_runs/<UTC date-time>``: a folder of its own for every run, so no run's report replaces another's."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    out, k = plan / "lab_runs" / stamp, 1
    while out.exists():
        out, k = plan / "lab_runs" / f"{stamp}-{k}", k + 1
    return out


def dry_robots(schedule: dict, speed: float) -> dict[str, KinematicRobot]:
    """Kinematic robots at their start waypoints."""
    return {name: KinematicRobot((float(doc["start"]["x"]), float(doc["start"]["y"]), float(doc["start"]["yaw"])),
                                 clock=time.monotonic, speed=speed)
            for name, doc in schedule["robots"].items()}


def main(argv: Sequence[str] | None = None, plan: Path | None = None) -> int:
    args = parser(plan or Path.cwd()).parse_args(argv)
    ros = None
    try:
        schedule = read_schedule(args.plan)
        config = RunnerConfig(goal_timeout=args.goal_timeout, retries=args.retries, goal_tolerance=args.goal_tolerance,
                              start_tolerance=args.start_tolerance)
        if not (math.isfinite(args.speed) and 0 < args.speed <= 5):
            raise GvdnError(f"--speed must be in (0, 5] m/s, got {args.speed}")
        if args.dry_run:
            robots = dry_robots(schedule, args.speed)
        else:
            from gvdn_lab.ros2 import Ros2Fleet  # only here: rclpy exists on the lab's machine alone

            ros = Ros2Fleet(schedule, nav2_timeout=args.nav2_timeout, set_initial_pose=args.set_initial_pose)
            robots = ros.robots
        out = args.out or default_out(args.plan if args.plan.is_dir() else args.plan.parent)
        if args.connect is not None and args.serve:
            raise GvdnError("--connect and --serve are two ways to show the run: choose one")
        view = None
        if args.connect is not None or args.serve:
            from gvdn_lab.live import LiveView  # rerun-sdk only where the operator wants the view

            view = LiveView(layout_of(schedule), list(schedule["robots"]), connect=args.connect, serve=args.serve)
        run = LabRun(schedule, robots, out=out, config=config, argv=sys.argv if argv is None else list(argv),
                     sleep=ros.sleep if ros is not None else time.sleep, view=view)
    except GvdnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        if ros is not None:
            ros.shutdown()
        return 2
    status = 1
    try:
        ready = run.preflight()
        if not ready:
            run.outcome = "refused by the preflight: " + "; ".join(
                f"{c.robot}: {p}" for c in run.checks for p in c.problems)
            print(f"error: {run.outcome}", file=sys.stderr)
        elif args.preflight_only:
            run.outcome, status = "preflight only: every robot ready", 0
            print(run.outcome)
        else:
            finished = run.run()
            status = 0 if finished else 130 if run.outcome.startswith("interrupted") else 1
    except KeyboardInterrupt:
        run.outcome, status = "interrupted (Ctrl-C) before the run started", 130
    finally:
        path = run.write_report()
        print(f"report: {path}   log: {path.parent / LOG_FILE}")
        if ros is not None:
            ros.shutdown()
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
