"""``python3 plan/run_lab.py``: run the exported plan it sits in on the lab's robots (ROS 2, nav2), or with
``--dry-run`` on kinematic robots, with nothing of ROS.

Before anything moves, a preflight checks every robot (nav2 active in its namespace, its localized pose at
its start cell, its covariance within the error budget) and refuses to start otherwise, naming who and
why; ``--preflight-only`` stops there. During the run, a robot whose nav2 stops answering, whose pose goes
stale or that stops getting nearer its goal is named, and past its bound the run aborts. However the run
ends (finished, aborted, SIGINT, SIGTERM, SIGHUP, an error in ROS 2), every goal is cancelled and the report
and the run log (``lab_run.json``, ``lab_run.log`` in ``--out``) say what happened and whether each robot is
confirmed stopped. Exit status: 0 finished, 1 aborted or refused by the preflight, 2 bad input, 128 + the
signal's number after a signal (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from gvdn_lab.errors import GvdnError, one_line
from gvdn_lab.executor import SCHEDULE_FILE, SCHEMA, SCHEMA_FILE, layout_of
from gvdn_lab.kinematic import KinematicFleet
from gvdn_lab.live import DEFAULT_URL
from gvdn_lab.plan_manifest import LAB_RUNS, plan_problems
from gvdn_lab.runner import LOG_FILE, LabRun, RunnerConfig, verified_budget
from gvdn_lab.safe_files import MAX_INPUT_BYTES, make_output_folder, parse_json, read_bytes_file, read_text_file
from gvdn_lab.schedule_check import verify_schedule
from gvdn_lab.stop import Stopped, StopSignals
from gvdn_lab.terminal import Terminal

MAX_SCHEDULE_BYTES = 16 * 2**20


def parser(plan: Path) -> argparse.ArgumentParser:
    p = OneLineParser(prog="run_lab.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--plan", type=Path, default=plan, help="the exported plan folder (its schedule.json)")
    p.add_argument("--out", type=str, default=None,
                   help="folder of the report and log (default: PLAN/lab_runs/<UTC date-time>)")
    d = RunnerConfig()
    p.add_argument("--goal-timeout", type=float, default=d.goal_timeout,
                   help="s a goal may stay active before it is sent again")
    p.add_argument("--retries", type=int, default=d.retries, help="sends of a failed goal before the run aborts")
    p.add_argument("--goal-tolerance", type=float, default=d.goal_tolerance,
                   help="m: nav2's xy_goal_tolerance as set on the robots (default: the one the plan was verified "
                        "with; a looser one is refused)")
    p.add_argument("--start-tolerance", type=float, default=d.start_tolerance,
                   help="m a robot may stand from its start cell at the preflight")
    p.add_argument("--nav2-timeout", type=float, default=d.nav2_timeout,
                   help="s the preflight waits for every robot's nav2 to be active and its pose there (or settled)")
    p.add_argument("--answer-timeout", type=float, default=d.answer_timeout,
                   help="s nav2, AMCL or a lifecycle node may take to answer: past it, it is dead or hung")
    p.add_argument("--feedback-timeout", type=float, default=d.feedback_timeout,
                   help="s a driving robot's nav2 may go without feedback before it counts as dead or hung")
    p.add_argument("--pose-timeout", type=float, default=d.pose_timeout,
                   help="s a robot's pose may stay unrefreshed before the run aborts (a warning at a third)")
    p.add_argument("--progress-timeout", type=float, default=d.progress_timeout,
                   help="s a driving robot may go without getting 5 cm nearer its goal before the run aborts "
                        "(a warning at a third)")
    p.add_argument("--idle-timeout", type=float, default=d.idle_timeout,
                   help="s the whole fleet may go without a goal sent or done before the run aborts, naming who "
                        "waits for whom")
    p.add_argument("--set-initial-pose", action="store_true",
                   help="give each robot's AMCL its start cell's pose as RViz does (0.5 m of sigma), let it "
                        "settle, then check where AMCL found it")
    p.add_argument("--preflight-only", action="store_true", help="check every robot, move nothing")
    p.add_argument("--dry-run", action="store_true", help="kinematic robots instead of ROS 2 (no lab needed)")
    p.add_argument("--speed", type=float, default=0.5, help="m/s of the --dry-run robots")
    p.add_argument("--connect", nargs="?", const=DEFAULT_URL, default=None, metavar="URL",
                   help=f"live view: stream the run to a Rerun viewer (needs rerun-sdk; default URL {DEFAULT_URL})")
    p.add_argument("--serve", action="store_true",
                   help="live view: serve the Rerun web viewer from here (needs rerun-sdk; http://localhost:9090)")
    p.add_argument("--allow-modified-plan", action="store_true",
                   help="run a plan whose files differ from its manifest (research only: the report lists them)")
    return p


def read_schedule(plan: Path) -> dict:
    """The plan's ``schedule.json``, verified as ``rollout-physics --schedule`` verifies it
    (``gvdn_lab.schedule_check``): refused in one line when it is not exactly its own plan's schedule, or not a
    regular file of at most ``MAX_SCHEDULE_BYTES`` (a FIFO or a device is refused before it is opened)."""
    path = plan / SCHEDULE_FILE if plan.is_dir() else plan
    doc = parse_json(read_bytes_file(path, what="schedule", max_bytes=MAX_SCHEDULE_BYTES), what=f"schedule {path}",
                     parse_constant=_no_constant)
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA or not isinstance(doc.get("robots"), dict):
        raise GvdnError(f"{path} is not a gvdn schedule (schema {SCHEMA})")
    schema_file = path.parent / SCHEMA_FILE
    schema = read_text_file(schema_file, what="schedule schema", max_bytes=MAX_INPUT_BYTES) \
        if os.path.lexists(schema_file) else None
    try:
        layout = layout_of(doc)
    except (KeyError, TypeError, AttributeError) as exc:
        raise GvdnError(f"{path}: malformed schedule layout (missing or mistyped {exc!s:.60})") from None
    verify_schedule(doc, layout, source=str(path), schema=schema)  # what rollout-physics --schedule checks
    verified_budget(doc)  # bad figures are bad input, refused before anything of ROS starts
    return doc


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


def default_out(plan: Path) -> Path:
    """``PLAN/lab_runs/<UTC date-time>``, made here and now: a folder of its own for every run (two runs started in
    the same second get two), inside the plan (a ``lab_runs`` that is a link elsewhere is refused)."""
    runs = plan / LAB_RUNS
    if runs.is_symlink():
        raise GvdnError(f"{runs} is a symbolic link: a plan's lab runs stay in the plan (remove it, or pass --out)")
    make_output_folder(runs, what="the plan's lab_runs folder")
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    for k in range(1000):
        out = runs / (stamp if k == 0 else f"{stamp}-{k}")
        try:
            return make_output_folder(out, what="the run's folder", exclusive=True)
        except GvdnError:
            if not os.path.lexists(out):
                raise
    raise GvdnError(f"{runs} holds 1000 runs of {stamp}: pass --out")


class _RosFailed(Exception):
    """ROS 2 could not be set up: one line, exit 1 (not the user's input)."""


def check_other_plan(given: Path, own: Path | None, *, allow: bool) -> list[str]:
    """A ``--plan`` other than the runner's own folder is checked against its own manifest too (the runner's code
    was checked before it was imported); returns what differs (run only with ``allow``)."""
    folder = given if given.is_dir() else given.parent
    if own is not None and folder.resolve() == Path(own).resolve():
        return []
    problems = [f"--plan {folder}: {p}" for p in plan_problems(folder)]
    if problems and not allow:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise GvdnError(f"--plan {folder} is not a plan export-schedule wrote: {problems[0]}{more} "
                        "(--allow-modified-plan runs it anyway, for research)")
    return problems


def check_out(out: str, plan: Path) -> None:
    """``--out`` names a folder (not ``""``) outside the plan, or inside its ``lab_runs``: the plan stays as
    exported."""
    if not out.strip():
        raise GvdnError("--out is empty: name the run's folder")
    target, folder = Path(out).resolve(), plan.resolve()
    if (target == folder or folder in target.parents) and (folder / LAB_RUNS) not in (target, *target.parents):
        raise GvdnError(f"--out {out} is inside the plan {plan}: a run writes only into the plan's {LAB_RUNS}/ "
                        "(or outside it)")


class OneLineParser(argparse.ArgumentParser):
    """A flag error is one ``error:`` line and exit status 2 (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message}\n")


def main(argv: Sequence[str] | None = None, plan: Path | None = None,
         modified: Sequence[str] = ()) -> int:
    """``run_lab.py``'s command line; ``modified``: what its manifest check found (run only with
    ``--allow-modified-plan``)."""
    stop = StopSignals().install()  # from the first moment: SIGINT, SIGTERM, SIGHUP, SIGTSTP, SIGQUIT alike
    out_term, err_term = Terminal(1), Terminal(2)  # lines never block the run (a full pipe, Ctrl-S)
    try:
        return _main(parser(plan or Path.cwd()).parse_args(argv), argv, stop, plan, modified, out_term.say,
                     err_term.say)
    finally:
        out_term.close()
        err_term.close()


def _main(args: argparse.Namespace, argv: Sequence[str] | None, stop: StopSignals, plan: Path | None,
          modified: Sequence[str], say: Callable[[str], None], error: Callable[[str], None]) -> int:
    fleet = view = None
    try:
        modified = list(modified) + check_other_plan(args.plan, plan, allow=args.allow_modified_plan)
        schedule = read_schedule(args.plan)
        config = RunnerConfig(goal_timeout=args.goal_timeout, retries=args.retries, goal_tolerance=args.goal_tolerance,
                              start_tolerance=args.start_tolerance, nav2_timeout=args.nav2_timeout,
                              answer_timeout=args.answer_timeout, feedback_timeout=args.feedback_timeout,
                              pose_timeout=args.pose_timeout, progress_timeout=args.progress_timeout,
                              idle_timeout=args.idle_timeout)
        if not (math.isfinite(args.speed) and 0 < args.speed <= 5):
            raise GvdnError(f"--speed must be in (0, 5] m/s, got {args.speed}")
        if args.connect is not None and args.serve:
            raise GvdnError("--connect and --serve are two ways to show the run: choose one")
        if args.connect is not None or args.serve:
            from gvdn_lab.live import check_live

            check_live(args.connect, args.serve)  # a bad URL, an absent viewer, a taken port: before anything
        if args.out is not None:
            check_out(args.out, args.plan if args.plan.is_dir() else args.plan.parent)
            make_output_folder(Path(args.out))  # checked before ROS is touched
        if args.dry_run:
            fleet = KinematicFleet(schedule, speed=args.speed, clock=time.monotonic, stop=stop)
        else:
            from gvdn_lab.ros2 import Ros2Fleet  # only here: rclpy exists on the lab's machine alone

            try:
                fleet = Ros2Fleet(schedule, config, stop)
            except (GvdnError, Stopped):
                raise
            except Exception as exc:  # ROS 2 itself failed to start (rclpy.init, a node: a broken DDS set-up)
                raise _RosFailed(f"ROS 2 could not be set up ({type(exc).__name__}: {one_line(exc)}): nothing "
                                 "moved") from None
        folder = args.plan if args.plan.is_dir() else args.plan.parent
        out = Path(args.out) if args.out is not None else default_out(folder)
        if args.connect is not None or args.serve:
            from gvdn_lab.live import LiveView  # rerun-sdk only where the operator wants the view

            schedule_file = args.plan / SCHEDULE_FILE if args.plan.is_dir() else args.plan
            view = LiveView(schedule_file, list(schedule["robots"]), connect=args.connect, serve=args.serve)
        run = LabRun(schedule, fleet, out=out, config=config, argv=sys.argv if argv is None else list(argv),
                     view=view, stop=stop, modified=modified, say=say)
    except (GvdnError, Stopped) as exc:
        if view is not None:
            view.close()
        if fleet is not None:
            fleet.shutdown()
        if isinstance(exc, Stopped):
            error(f"error: interrupted ({exc.name}) before the run was set up: nothing moved")
            return 128 + exc.number
        error(f"error: {exc}")
        return 2
    except _RosFailed as exc:
        error(f"error: {exc}")
        return 1
    status, problem = 1, None  # problem: the one line that says why the run did not finish
    if modified:
        run.log("WARN", f"running a plan that differs from its manifest ({'; '.join(modified)}): research only")
    try:
        try:
            if not args.dry_run:
                fleet.bring_up(schedule, set_initial_pose=args.set_initial_pose)
            ready = run.preflight()
        except Stopped as stopped:
            run.stopped_before_the_run(stopped)
            status, problem = 128 + stopped.number, run.outcome
        except Exception as exc:  # an error in ROS 2 before anything was sent
            run.error = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            run.outcome = problem = (f"failed during the preflight ({type(exc).__name__}: {one_line(exc)}): "
                                     "nothing moved")
        else:
            if not ready:
                run.outcome = problem = "refused by the preflight: " + "; ".join(
                    f"{c.robot}: {p}" for c in run.checks for p in c.problems)
            elif run.log_error:  # a full disk before the first goal: nothing is sent unrecorded
                run.outcome = problem = f"refused before the run: {run.log_error}: nothing moved"
            elif args.preflight_only:
                run.outcome, status = "preflight only: every robot ready", 0
                run.say(run.outcome)
            elif run.run():
                status = 0
            else:
                problem = run.outcome
                status = 128 + stop.first[1] if run.signal and stop.first else 1
    finally:
        try:
            path = run.write_report()
            run.say(f"report: {path}   log: {path.parent / LOG_FILE}")
        except (OSError, GvdnError) as exc:  # a full disk, a folder gone read-only
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else one_line(exc)
            problem = f"{problem or run.outcome}; the report could not be written in {run.out} ({reason})"
            status = status or 1
        if problem:
            error(f"error: {problem}")
        fleet.shutdown()
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
