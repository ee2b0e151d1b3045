"""Run an exported schedule on robots as the lab does: a preflight before anything moves, then the executor
(``gvdn_lab.executor``), one status line per robot as it changes, watchdogs that name a robot whose navigation
or localization stops answering, and a report and a log that are written whatever happens (the end, an abort,
a watchdog, SIGINT, SIGTERM or SIGHUP, an error in the robots' API), after every robot is halted.

The robots are a ``Fleet`` of ``Navigator``s (nav2's in ``gvdn_lab.ros2``, kinematic ones in
``gvdn_lab.kinematic`` for a dry run); a navigator may also say why it is not ready (``ready()``: None, or the
reason) and how old its pose is (``pose_age()``, s). The standard library
and numpy only: this runs on the lab's ROS 2 machine as it is (Python 3.10 or later).

The report (``lab_run.json``, schema ``gvdn.lab_run/1``): the preflight table, every waypoint's times, attempts
and waits, each robot's reported track (map frame), arrivals, the crossing order (the order in which robots
finished the waypoint that took them into the room on their goal side), whether it finished and why not.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import platform
import re
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from gvdn_lab.adg import build_graph
from gvdn_lab.budget import ErrorBudget, check_error_budget, grid_walls
from gvdn_lab.crossing import goal_side_mask
from gvdn_lab.error_model import ErrorModel
from gvdn_lab.errors import GvdnError, one_line
from gvdn_lab.executor import ExecutorConfig, Navigator, ScheduleExecutor, layout_of
from gvdn_lab.facts import CALIBRATION_TOLERANCE, ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES, GOALS
from gvdn_lab.layout import wrap_angle
from gvdn_lab.safe_files import (
    atomic_write_json,
    check_output_file,
    folder_lock,
    make_output_folder,
    open_append,
)
from gvdn_lab.stop import Stopped, StopSignals

SCHEMA, REPORT_FILE, LOG_FILE = "gvdn.lab_run/1", "lab_run.json", "lab_run.log"
RVIZ_SIGMA_XY, RVIZ_SIGMA_YAW = 0.5, math.pi / 12
"""The standard deviations RViz's 2D Pose Estimate sends with an initial pose (m, rad)."""
FINDABLE = 2 * RVIZ_SIGMA_XY
"""m: how far from the initial pose it is told AMCL finds a robot (the particles spread that wide). A robot that
AMCL had farther off before ``--set-initial-pose`` is refused: misplaced, or AMCL wrong, a person must look."""
START_YAW_TOLERANCE = 0.5
"""rad: how far a robot's heading may be from its start pose's at the preflight."""
_FIGURES = re.compile(r" \([^()]*needed\)$")
TRACK_PERIOD = 0.1
"""s between two samples of the robots' reported poses in the report (compare-run --lab-run reads them)."""


@dataclass(frozen=True)
class RunnerConfig:
    """How the lab runs a schedule (times in seconds, distances in metres). Every wait has a bound here."""

    goal_timeout: float = 120.0
    """A goal still active after this long is cancelled and sent again."""
    retries: int = 2
    """Sends of a failed or timed-out goal before the run aborts (every robot cancelled)."""
    goal_tolerance: float | None = None
    """nav2's xy_goal_tolerance as set on the robots (None: the one the plan's error budget was verified with;
    a looser one is refused at the preflight)."""
    start_tolerance: float = CALIBRATION_TOLERANCE + 0.1
    """How far from its start waypoint a robot's localized pose may be at the preflight."""
    period: float = 0.05
    """Seconds between two polls of the executor (every robot is polled at each)."""
    timeout: float = 3600.0
    """The whole schedule's time limit."""
    nav2_timeout: float = 60.0
    """How long the preflight waits for every robot's nav2 to be active and its pose to be there (or settled)."""
    answer_timeout: float = 5.0
    """How long nav2 (or AMCL, or a lifecycle node) may take to answer a request: past it, it is dead or hung."""
    feedback_timeout: float = 3.0
    """How long a goal may go without nav2's feedback while it executes before its nav2 counts as dead or hung."""
    pose_timeout: float = 6.0
    """How old a driving robot's pose may get before the run aborts (a warning at a third of it); a standing
    robot's, ``IDLE_POSE_FACTOR`` times as old (its pose is refreshed less often)."""
    progress_timeout: float = 30.0
    """How long a driving robot may go without getting 5 cm nearer its goal before the run aborts (a warning at a
    third of it)."""
    idle_timeout: float = 120.0
    """How long the whole fleet may go without a goal sent or done before the run aborts (every robot waiting on
    one that is never confirmed clear, say), naming who waits for whom."""
    halt_timeout: float = 3.0
    """How long the runner waits, when it stops, for nav2 to confirm every goal cancelled."""

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "goal_timeout": (0.1, 3600.0), "goal_tolerance": (0.0, 0.5),
        "start_tolerance": (0.0, 1.0), "period": (0.01, 1.0), "timeout": (1.0, 86400.0), "nav2_timeout": (0.1, 600.0),
        "answer_timeout": (0.5, 60.0), "feedback_timeout": (0.5, 60.0), "pose_timeout": (2.0, 600.0),
        "progress_timeout": (1.0, 3600.0), "idle_timeout": (5.0, 3600.0), "halt_timeout": (0.1, 30.0)}
    """Each bound's range: below its low end a healthy fleet would trip it (a pose is refreshed each second,
    nav2's feedback comes at its behaviour tree's rate), above its high end it would never fire."""

    def __post_init__(self) -> None:
        for name, (low, high) in self.LIMITS.items():
            value = getattr(self, name)
            if value is None and name == "goal_tolerance":
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
                raise GvdnError(f"--{name.replace('_', '-')} must be a number in [{low:g}, {high:g}], got "
                                f"{value!r:.40}")
        if not isinstance(self.retries, int) or isinstance(self.retries, bool) or not 0 <= self.retries <= 100:
            raise GvdnError(f"--retries must be an integer 0-100, got {self.retries!r:.40}")


class Fleet(Protocol):
    """The robots of a run and what the runner asks of them as a whole (nav2's in ``gvdn_lab.ros2``, kinematic
    ones in ``gvdn_lab.kinematic``)."""

    robots: Mapping[str, Navigator]

    def sleep(self, seconds: float) -> None:
        """Wait between two polls (a ROS fleet spins meanwhile); raises ``gvdn_lab.stop.Stopped`` on a signal."""

    def faults(self) -> dict[str, str]:
        """The robots whose navigation stack stopped answering, and why."""

    def halt(self, bound: float) -> dict[str, str]:
        """Cancel every goal, wait at most ``bound`` s for each to be confirmed; each robot's ``stopped`` or what is
        not confirmed."""


@dataclass
class Check:
    """One robot's preflight: where it is, how well it knows it, and what is wrong (nothing: ready)."""

    robot: str
    namespace: str
    x: float | None = None
    y: float | None = None
    off: float | None = None
    """m from its start waypoint (map frame)."""
    sigma: float | None = None
    problems: list[str] = field(default_factory=list)


def trace_of(schedule: Mapping[str, Any]) -> np.ndarray:
    """(T + 1, n, 2) the cells of the schedule's robots after each grid step, from their start cells and waypoints."""
    robots = list(schedule["robots"])
    steps = max([int(w["step"]) for r in robots for w in schedule["robots"][r]["waypoints"]], default=0)
    trace = np.zeros((steps + 1, len(robots), 2), dtype=np.int64)
    for i, r in enumerate(robots):
        trace[:, i] = schedule["robots"][r]["start"]["cell"]
        for w in schedule["robots"][r]["waypoints"]:
            trace[int(w["step"]):, i] = w["to"]
    return trace


def preflight(schedule: Mapping[str, Any], robots: Mapping[str, Navigator], config: RunnerConfig) -> tuple[
        list[Check], str]:
    """Each robot ready (its navigator's ``ready()``), localized within ``start_tolerance`` of its start waypoint
    with a finite uncertainty, and the plan's error budget held at the worst robot's uncertainty. Returns the
    table and the budget's line; every problem is in its robot's ``problems`` (the budget's in each robot's)."""
    checks, sigmas = [], []
    for name, doc in schedule["robots"].items():
        nav, check = robots[name], Check(robot=name, namespace=str(doc.get("namespace", name)))
        reason = nav.ready() if hasattr(nav, "ready") else None
        if reason:
            check.problems.append(reason)
        else:
            x, y, yaw = nav.pose()
            sigma = nav.uncertainty()
            check.x, check.y, check.sigma = x, y, (sigma if math.isfinite(sigma) else None)
            start, cell = doc["start"], tuple(doc["start"]["cell"])
            check.off = math.hypot(x - float(start["x"]), y - float(start["y"]))
            prior = getattr(nav, "prior", None)  # where AMCL had the robot before an initial pose was sent
            prior_off = math.hypot(prior[0] - float(start["x"]), prior[1] - float(start["y"])) if prior else 0.0
            told = getattr(nav, "initial_pose_given", False)  # then AMCL settled where the robot truly is
            if prior_off > FINDABLE:
                check.problems.append(
                    f"its AMCL had it {prior_off:.2f} m from its start cell {cell} before the initial pose, farther "
                    f"than AMCL finds a robot from the pose it is told (about {FINDABLE:g} m): check it stands on "
                    f"{cell}, then set its pose in RViz")
            elif not (math.isfinite(check.off) and check.off <= config.start_tolerance):
                check.problems.append(f"{check.off:.2f} m from its start cell {cell} (at most "
                                      f"{config.start_tolerance:g} m): place it there" + (
                                          "" if told else " (if it stands there, its AMCL is wrong: set its pose in "
                                          "RViz or pass --set-initial-pose)"))
            elif math.isfinite(yaw) and abs(wrap_angle(yaw - float(start["yaw"]))) > START_YAW_TOLERANCE:
                check.problems.append(f"facing {wrap_angle(yaw - float(start['yaw'])):+.2f} rad from its start "
                                      f"heading (at most {START_YAW_TOLERANCE:g} rad): turn it (or is it another "
                                      "robot's cell?)")
            if not math.isfinite(sigma):
                check.problems.append("its localization reports no finite covariance yet")
            else:
                sigmas.append(sigma)
        checks.append(check)
    layout = layout_of(schedule)
    sigma = max(sigmas, default=0.0)
    trace = trace_of(schedule)
    recorded, verified = verified_budget(schedule)
    errors = lab_errors(verified, sigma=sigma, goal_tolerance=config.goal_tolerance)
    if errors.goal_tolerance > verified.goal_tolerance + 1e-9:
        for check in checks:
            check.problems.append(
                f"{verified.tolerance_name} {errors.goal_tolerance:g} m is looser than the "
                f"{verified.goal_tolerance:g} m the plan was verified with ({recorded['controller']}, "
                f"{recorded['disturbances']}): set {verified.goal_tolerance:g} m in its nav2 parameters")
    # each robot stands where it was placed until its first move (one farther than --start-tolerance is refused
    # for that already)
    offsets = tuple(c.off if c.off is not None and math.isfinite(c.off) and c.off <= config.start_tolerance
                    else 0.0 for c in checks)
    verdict = check_error_budget(build_graph(trace), trace[0], ErrorBudget(
        cell_size=layout.cell_size, errors=errors, radius=ROBOT_RADIUS, margin=float(recorded["margin"]),
        patience=config.idle_timeout, patience_name="--idle-timeout", start_offsets=offsets),
        centre=lambda i, c: np.asarray(layout.cell_to_world(*c, robot=AGENT_NAMES[i])),
        walls=grid_walls(layout.cell_size, layout.origin))
    if not verdict.ok:
        worse = sigma > verified.reported_sigma + 1e-12
        for check in checks:  # the worst localized robots, when worse than verified; else every robot
            if not worse or (check.sigma is not None and check.sigma >= sigma - 1e-12):
                check.problems.append(
                    (f"localization sigma {check.sigma:.3f} m, worse than the {verified.reported_sigma:.3f} m "
                     f"verified: " if worse else "") + verdict.describe())
    return checks, verdict.describe()


def verified_budget(schedule: Mapping[str, Any]) -> tuple[Mapping[str, Any], ErrorModel]:
    """The schedule's ``error_budget`` (what the simulation verified the plan with) and its error model; a
    missing or malformed one is one ``GvdnError`` line."""
    recorded = schedule.get("error_budget")
    if not isinstance(recorded, Mapping):
        raise GvdnError("the schedule has no error_budget (what the simulation verified it with): export it again "
                        "with this gvdn's export-schedule")
    errors = ErrorModel.from_dict(recorded.get("errors"), where="the schedule's error_budget.errors")
    margin = recorded.get("margin")
    if isinstance(margin, bool) or not isinstance(margin, int | float) or not 0 <= margin <= 0.5:
        raise GvdnError(f"the schedule's error_budget.margin must be a number in [0, 0.5] m, got {margin!r:.40}")
    return recorded, errors


def lab_errors(verified: ErrorModel, *, sigma: float, goal_tolerance: float | None) -> ErrorModel:
    """The error model of the lab as it stands: the plan's verified one, with the goal tolerance nav2 is set to
    (None: the verified one) and, where the robots' localization reports a larger sigma (m, the worst robot's)
    than was verified, that sigma as a slow bias (AMCL's error drifts with its particle cloud)."""
    errors = verified if goal_tolerance is None else replace(verified, goal_tolerance=goal_tolerance)
    if sigma > verified.reported_sigma:
        errors = replace(errors, loc_bias=math.sqrt(sigma ** 2 - verified.loc_noise ** 2))
    return errors


def preflight_table(checks: Sequence[Check]) -> str:
    """The preflight as a table, one robot a line."""
    rows = [("robot", "namespace", "x", "y", "from start", "sigma", "ready")]
    for c in checks:
        def fmt(v: float | None, spec: str = ".2f") -> str:
            return "-" if v is None else format(v, spec)
        rows.append((c.robot, c.namespace, fmt(c.x), fmt(c.y), fmt(c.off), fmt(c.sigma, ".3f"),
                     "yes" if not c.problems else "NO: " + "; ".join(c.problems)))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]) - 1)]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1] for r in rows)


def crossing_order(schedule: Mapping[str, Any], done: Mapping[str, Sequence[float | None]]) -> list[str]:
    """Robots in the order they finished the waypoint that took them into the room on their goal side
    (``gvdn_lab.crossing``'s crossing, on the executor's times); ``done[robot]`` is each waypoint's done time."""
    crossed = []
    n = len(schedule["robots"])
    for name, doc in schedule["robots"].items():
        i = AGENT_NAMES.index(name)
        for w, t in zip(doc["waypoints"], done[name], strict=True):
            cols = np.zeros(n, dtype=np.int64)
            cols[i] = int(w["to"][1])
            if t is not None and goal_side_mask(cols, n)[i]:
                crossed.append((t, i, name))
                break
    return [name for _, _, name in sorted(crossed)]


def schedule_digest(schedule: Mapping[str, Any]) -> str:
    """The sha256 a lab run's report names its schedule by (of its JSON with sorted keys)."""
    return hashlib.sha256(json.dumps(schedule, sort_keys=True).encode()).hexdigest()


@dataclass
class LoopStats:
    """How often the run polled its robots (the report's ``loop``)."""

    polls: int = 0
    seconds: float = 0.0
    max_gap: float = 0.0
    last: float | None = None

    def tick(self, t: float) -> None:
        if self.last is not None:
            self.max_gap = max(self.max_gap, t - self.last)
        self.polls, self.seconds, self.last = self.polls + 1, t, t

    def summary(self) -> dict[str, float]:
        rate = (self.polls - 1) / self.seconds if self.polls > 1 and self.seconds > 0 else 0.0
        return {"polls": self.polls, "seconds": round(self.seconds, 3), "rate_hz": round(rate, 2),
                "max_gap_s": round(self.max_gap, 3)}


@dataclass
class _Progress:
    """A driving robot's best distance to its goal so far, and since when."""

    waypoint: int
    best: float
    since: float


IDLE_POSE_FACTOR = 3
"""How many times ``pose_timeout`` a standing robot's pose may age (it is refreshed every 10 s, not every second)."""
PROGRESS_STEP = 0.05
"""m nearer its goal that counts as progress for the watchdog."""
REPEAT = 10.0
"""s between two repeats of a status line that waits or warns (with how long it has lasted)."""


class LabRun:
    """One run of ``schedule`` on ``fleet`` into the folder ``out`` (its report and log); ``say`` prints a line for
    the operator (default: stdout; a lost terminal loses the line, never the run). ``clock`` is the run's time
    (seconds). Every way out of ``run`` (the end, an abort, a watchdog, a signal, an error) halts every robot
    and leaves an outcome that says what happened; ``write_report`` then writes it."""

    def __init__(self, schedule: Mapping[str, Any], fleet: Fleet, *, out: Path, config: RunnerConfig | None = None,
                 say: Callable[[str], None] | None = None, clock: Callable[[], float] = time.monotonic,
                 argv: Sequence[str] | None = None, view: Any = None, stop: StopSignals | None = None,
                 modified: Sequence[str] = ()) -> None:
        self.schedule, self.fleet, self.robots, self.out = schedule, fleet, fleet.robots, Path(out)
        self.view = view  # a gvdn_lab.live.LiveView, or None
        self.config = config or RunnerConfig()
        self.say_line = say or (lambda line: print(line, flush=True))
        self.clock, self.argv, self.stop = clock, list(argv or sys.argv), stop or StopSignals()
        make_output_folder(self.out)
        self.held = contextlib.ExitStack()  # the run folder, for this process alone (released in write_report)
        self.held.enter_context(folder_lock(self.out))
        try:
            if os.path.lexists(self.out / REPORT_FILE):
                raise GvdnError(f"{self.out} holds another run's report: choose another --out")
            check_output_file(self.out / REPORT_FILE)
            self.log_file = open_append(self.out / LOG_FILE)  # never through a link, nor a FIFO; closed in write_report
        except BaseException:
            self.held.close()
            raise
        self.modified = list(modified)
        self.log_error: str | None = None
        self.t0: float | None = None
        self.checks: list[Check] = []
        self.budget = ""
        self.executor: ScheduleExecutor | None = None
        self.track: dict[str, dict[str, list[float]]] = {r: {k: [] for k in ("t", "x", "y", "yaw", "sigma")}
                                                         for r in schedule["robots"]}
        self.status: dict[str, tuple[str, float, float]] = {}  # robot: (text, since, next repeat)
        self.progress: dict[str, _Progress] = {}
        self.warned: dict[tuple[str, str], float] = {}  # (robot, watchdog): next repeat
        self.loop = LoopStats()
        self.last_progress = 0.0
        self.started_unix = time.time()
        self.halted: dict[str, str] = {}
        self.signal: str | None = None
        self.ended = 0.0
        self.error: str | None = None
        self.outcome = "not started"

    def now(self) -> float:
        return 0.0 if self.t0 is None else self.clock() - self.t0

    def say(self, line: str) -> None:
        with contextlib.suppress(OSError):  # the terminal is gone (SIGHUP, ssh): the log and report still have it
            self.say_line(line)

    def log(self, level: str, text: str) -> None:
        """A line of the run log (and for the operator, unless it is a routine INFO the status lines say). A log
        that cannot be written (a full disk) is remembered: the run aborts on it (``log_error``)."""
        line = f"{self.now():8.2f} s {level:5} {text}"
        if self.log_error is None:
            try:
                self.log_file.write(line + "\n")
                self.log_file.flush()
            except OSError as exc:
                self.log_error = f"the run log {self.out / LOG_FILE} cannot be written ({exc.strerror or exc})"
                self.say(f"error: {self.log_error}")
        if self.view is not None:
            self.view.event(self.now(), level, text)
        if level != "INFO":
            self.say(line)

    def preflight(self) -> bool:
        """Check every robot before anything moves; print the table; whether all are ready."""
        self.checks, self.budget = preflight(self.schedule, self.robots, self.config)
        self.say(preflight_table(self.checks))
        self.say(self.budget)
        for c in self.checks:
            for p in c.problems:
                self.log("ERROR", f"preflight: {c.robot} ({c.namespace}): {p}")
        ready = all(not c.problems for c in self.checks)
        self.log("INFO", f"preflight: {'every robot ready' if ready else 'refused'}; {self.budget}")  # a full disk
        return ready  # shows here, before any goal is sent

    def stopped_before_the_run(self, stop: Stopped) -> None:
        """A signal before any goal was sent: the outcome says so."""
        self.signal = stop.name
        self.outcome = f"interrupted ({stop.name}) during the preflight: nothing moved"
        self.log("ERROR", self.outcome)

    def run(self) -> bool:
        """Execute the schedule until it is done, aborts, times out, a watchdog fires or a signal arrives; every
        robot is halted on the way out and the outcome says which of these happened. Returns whether it
        finished."""
        cfg = self.config
        recorded, verified = verified_budget(self.schedule)  # the release rule's arithmetic as it was verified
        verified_margin = float(recorded["margin"])
        ex = self.executor = ScheduleExecutor(
            self.schedule, self.robots, log=self.log,
            config=ExecutorConfig(goal_timeout=cfg.goal_timeout, retries=cfg.retries, tracking=verified.tracking,
                                  calibration_sigma=verified.calibration, min_clearance=verified_margin,
                                  confidence=verified.confidence))
        self.t0 = self.clock()
        next_sample = 0.0
        self.outcome = "running"
        try:
            while not ex.finished and ex.aborted is None:
                self.stop.check()
                t = self.now()
                if ex.poll(t):
                    self.last_progress = t
                self.loop.tick(t)
                self._watch(t)
                if t >= next_sample:
                    self._sample(t)
                    next_sample = t + TRACK_PERIOD
                self._status_lines(t)
                if t > cfg.timeout:
                    ex.abort(f"the schedule did not finish within {cfg.timeout:g} s")
                    break
                self.fleet.sleep(cfg.period)
        except Stopped as stop:
            self.signal = stop.name
            self._abort(stop.name)
        except Exception as exc:  # an error in the robots' API (rclpy's), or a bug: the robots stop all the same
            self.error = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            self._abort(f"{type(exc).__name__}: {one_line(exc)}")
        self.ended = self.now()
        self.halted = self.fleet.halt(cfg.halt_timeout)
        try:
            self._sample(self.now())
            self._status_lines(self.now())
        except Exception:  # the robots' API broken: the outcome says what happened
            pass
        self.outcome = self._outcome()
        self.log("INFO" if ex.finished else "ERROR", self.outcome)
        if ex.finished:
            self.say(self.outcome)
        return ex.finished

    def _abort(self, reason: str) -> None:
        """Abort the executor (it cancels every robot) without letting a second failure hide the first."""
        ex = self.executor
        assert ex is not None
        try:
            ex.abort(reason)
        except Exception as exc:
            ex.aborted = ex.aborted or reason
            self.log("ERROR", f"cancelling every robot failed: {type(exc).__name__}: {one_line(exc)}")

    def _outcome(self) -> str:
        """What happened, who was doing what, and whether every robot is confirmed stopped."""
        ex = self.executor
        assert ex is not None
        if ex.finished:
            return "finished"
        t = self.ended
        driving = [f"{r} to {ex.waypoints[r][k]['id']}" for r in ex.robots
                   if (k := next((j for j, w in enumerate(ex.logs[r]) if w.sent is not None and w.done is None),
                                 None)) is not None]
        head = (f"interrupted ({self.signal}) at {t:.1f} s" if self.signal else f"aborted at {t:.1f} s: {ex.aborted}")
        during = f" (goals out: {', '.join(driving)})" if driving else ""
        loose = [f"{r} ({why})" for r, why in self.halted.items() if not why.startswith("stopped")]
        late = [f"{r} {why}" for r, why in self.halted.items() if why.startswith("stopped ")]
        tail = ("; NOT CONFIRMED STOPPED: " + ", ".join(loose) + ": see to them by hand") if loose else \
            "; every goal cancelled"
        tail += "".join(f"; {note}" for note in late)
        return head + during + tail

    def _watch(self, t: float) -> None:
        """The watchdogs: a robot whose navigation stopped answering, whose pose is stale, or that drives without
        getting nearer its goal is named (a line every ``REPEAT`` s), and past its bound the run aborts."""
        ex, cfg = self.executor, self.config
        assert ex is not None
        if self.log_error:
            ex.abort(self.log_error)
            return
        for robot, why in self.fleet.faults().items():
            ex.abort(f"{robot}: {why}")
            return
        if t - self.last_progress > cfg.idle_timeout:
            waits = "; ".join(b for r in ex.robots for b in ex.blocked(r)) or "nobody waits on anyone"
            ex.abort(f"no goal was sent or done for {t - self.last_progress:.0f} s: {waits}")
            return
        for r, nav in self.robots.items():
            age = nav.pose_age() if hasattr(nav, "pose_age") else 0.0
            k = ex.active[r]
            if k is not None and ex.logs[r][k].sent is not None:  # a robot that just set off: from its goal on
                age = min(age, t - ex.logs[r][k].sent)
            bound = cfg.pose_timeout * (1 if k is not None else IDLE_POSE_FACTOR)
            if age > bound:
                ex.abort(f"{r}: no fresh pose for {age:.1f} s (its localization stopped publishing)")
                return
            self._warn(t, r, "pose", age > bound / 3,
                       f"{r}: no fresh pose for {age:.1f} s (the run aborts at {bound:g} s)")
            if k is None:
                self.progress.pop(r, None)
                self._warn(t, r, "progress", False, "")
                continue
            w = ex.waypoints[r][k]
            x, y, _ = nav.pose()
            d = math.hypot(x - float(w["x"]), y - float(w["y"]))
            p = self.progress.get(r)
            if p is None or p.waypoint != k:
                p = self.progress[r] = _Progress(k, d, t)
            elif d < p.best - PROGRESS_STEP:
                p.best, p.since = d, t
            idle = t - p.since
            if idle > cfg.progress_timeout:
                ex.abort(f"{r}: no progress toward {w['id']} for {idle:.0f} s, {d:.2f} m from it")
                return
            self._warn(t, r, "progress", idle > cfg.progress_timeout / 3,
                       f"{r}: no progress toward {w['id']} for {idle:.0f} s, {d:.2f} m from it (the run aborts at "
                       f"{cfg.progress_timeout:g} s)")

    def _warn(self, t: float, robot: str, kind: str, on: bool, text: str) -> None:
        key = (robot, kind)
        if not on:
            self.warned.pop(key, None)
        elif t >= self.warned.get(key, -math.inf):
            self.warned[key] = t + REPEAT
            self.log("WARN", text)

    def _sample(self, t: float) -> None:
        poses = {r: nav.pose() for r, nav in self.robots.items()}
        if self.view is not None:
            self.view.poses(t, poses)
        for r, nav in self.robots.items():
            x, y, yaw = poses[r]
            for key, v in (("t", t), ("x", x), ("y", y), ("yaw", yaw), ("sigma", nav.uncertainty())):
                self.track[r][key].append(round(float(v), 4) if math.isfinite(v) else None)

    def _status_lines(self, t: float) -> None:
        """One line per robot whenever what it does changes; a line that waits is repeated every ``REPEAT`` s with
        how long it has waited."""
        ex = self.executor
        assert ex is not None
        for r in ex.robots:
            k, nxt = ex.active[r], ex.next[r]
            if k is not None:
                w = ex.waypoints[r][k]
                text = f"driving to {w['id']} {tuple(w['to'])}"
            elif nxt == len(ex.waypoints[r]):
                text = "done: every waypoint reached"
            elif ex.blocked(r):  # the waits without their figures, which change every poll
                text = "; ".join(_FIGURES.sub("", b).removeprefix(f"{r} ") for b in ex.blocked(r))
            else:
                text = "ready"
            last = self.status.get(r)
            if last is None or last[0] != text:
                self.status[r] = (text, t, t + REPEAT)
                self.log("INFO", f"{r}: {text}")
                self.say(f"{r:6} {text}")
            elif text.startswith("waits") and t >= last[2]:
                self.status[r] = (text, last[1], t + REPEAT)
                self.say(f"{r:6} {text} (for {t - last[1]:.0f} s)")

    def report(self) -> dict[str, Any]:
        """The run as plain data (schema ``gvdn.lab_run/1``)."""
        ex = self.executor
        waypoints = {r: [asdict(log) for log in ex.logs[r]] for r in ex.robots} if ex is not None else {}
        done = {r: [w["done"] for w in ws] for r, ws in waypoints.items()} if ex is not None else {
            r: [None] * len(doc["waypoints"]) for r, doc in self.schedule["robots"].items()}
        arrivals: dict[str, dict[str, Any] | None] = {}
        for name, doc in self.schedule["robots"].items():
            goal = list(GOALS[AGENT_NAMES.index(name)])
            hit = [(w, t) for w, t in zip(doc["waypoints"], done[name], strict=True) if list(w["to"]) == goal and t]
            arrivals[name] = {"time": hit[-1][1], "step": int(hit[-1][0]["step"])} if hit else None
        return {
            "schema": SCHEMA, "outcome": self.outcome, "finished": bool(ex is not None and ex.finished),
            "aborted": None if ex is None else ex.aborted, "signal": self.signal, "error": self.error,
            "halted": self.halted, "modified_plan": self.modified,
            "schedule": {"graph": self.schedule.get("graph"), "sha256": schedule_digest(self.schedule),
                         "crossing_order": self.schedule["plan"]["crossing_order"]},
            "config": asdict(self.config),
            "preflight": [asdict(c) for c in self.checks], "error_budget": self.budget,
            "waypoints": waypoints, "arrivals": arrivals,
            "crossing_order": crossing_order(self.schedule, done) if ex is not None else [],
            "loop": self.loop.summary(), "track": self.track,
            "provenance": {"argv": self.argv, "python": platform.python_version(), "numpy": np.__version__,
                           "platform": platform.platform(), "started_unix": self.started_unix},
        }

    def write_report(self) -> Path:
        """Write the report atomically (a temporary file moved into place, the umask's permissions, never through a
        link) and close the log."""
        path = self.out / REPORT_FILE
        try:
            atomic_write_json(path, self.report())
        finally:
            with contextlib.suppress(OSError):
                self.log_file.close()
            if self.view is not None:
                self.view.close()
            self.held.close()
        return path
