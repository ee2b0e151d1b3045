"""Run an exported schedule on robots as the lab does: a preflight before anything moves, then the executor
(``gvdn_lab.executor``), one status line per robot as it changes, and a report and a log that are written
whatever happens (the end, an abort, Ctrl-C).

The robots are ``Navigator``s (nav2's in ``gvdn_lab.ros2``, kinematic ones in ``gvdn_lab.kinematic`` for a dry
run); a navigator may also say why it is not ready (``ready()``: None, or the reason). The standard library
and numpy only: this runs on the lab's ROS 2 machine as it is (Python 3.10 or later).

The report (``lab_run.json``, schema ``gvdn.lab_run/1``): the preflight table, every waypoint's times, attempts
and waits, each robot's reported track (map frame), arrivals, the crossing order (the order in which robots
finished the waypoint that took them into the room on their goal side), whether it finished and why not.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gvdn_lab.adg import build_graph
from gvdn_lab.budget import ErrorBudget, check_error_budget
from gvdn_lab.crossing import goal_side_mask
from gvdn_lab.errors import GvdnError
from gvdn_lab.executor import ExecutorConfig, Navigator, ScheduleExecutor, layout_of
from gvdn_lab.facts import CALIBRATION_TOLERANCE, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES, GOALS

SCHEMA, REPORT_FILE, LOG_FILE = "gvdn.lab_run/1", "lab_run.json", "lab_run.log"
_FIGURES = re.compile(r" \([^()]*needed\)$")
TRACK_PERIOD = 0.1
"""s between two samples of the robots' reported poses in the report (compare-run --lab-run reads them)."""


@dataclass(frozen=True)
class RunnerConfig:
    """How the lab runs a schedule (times in seconds, distances in metres)."""

    goal_timeout: float = 120.0
    """A goal still active after this long is cancelled and sent again."""
    retries: int = 2
    """Sends of a failed or timed-out goal before the run aborts (every robot cancelled)."""
    goal_tolerance: float = 0.05
    """nav2's xy_goal_tolerance on the robots, for the error budget (the lab sets it in nav2's parameters)."""
    tracking: float = 0.04
    """How far off its straight path a robot drives (nav2 on a TurtleBot4: measured in simulation)."""
    start_tolerance: float = CALIBRATION_TOLERANCE + 0.1
    """How far from its start waypoint a robot's localized pose may be at the preflight."""
    period: float = 0.1
    """Seconds between two polls of the executor."""
    timeout: float = 3600.0
    """The whole schedule's time limit."""

    def __post_init__(self) -> None:
        for name in ("goal_timeout", "goal_tolerance", "tracking", "start_tolerance", "period", "timeout"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise GvdnError(f"{name.replace('_', '-')} must be a finite number >= 0, got {value!r}")
        if not isinstance(self.retries, int) or isinstance(self.retries, bool) or not 0 <= self.retries <= 100:
            raise GvdnError(f"retries must be an integer 0-100, got {self.retries!r}")
        if self.period <= 0 or self.goal_timeout <= 0 or self.timeout <= 0:
            raise GvdnError("period, goal-timeout and timeout must be > 0")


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
            x, y, _ = nav.pose()
            sigma = nav.uncertainty()
            check.x, check.y, check.sigma = x, y, sigma
            start = doc["start"]
            check.off = math.hypot(x - float(start["x"]), y - float(start["y"]))
            if not (math.isfinite(check.off) and check.off <= config.start_tolerance):
                check.problems.append(f"{check.off:.2f} m from its start cell {tuple(start['cell'])} (at most "
                                      f"{config.start_tolerance:g} m): place it there, or set its initial pose")
            if not math.isfinite(sigma):
                check.problems.append("its localization reports no finite covariance yet")
            else:
                sigmas.append(sigma)
        checks.append(check)
    layout = layout_of(schedule)
    sigma = max(sigmas, default=0.0)
    trace = trace_of(schedule)
    verdict = check_error_budget(build_graph(trace), trace[0], ErrorBudget(
        cell_size=layout.cell_size, goal_tolerance=config.goal_tolerance, tracking=config.tracking,
        sigma=sigma, radius=ROBOT_RADIUS, margin=DEFAULT_MIN_CLEARANCE, tolerance_name="nav2's xy_goal_tolerance"),
        centre=lambda i, c: np.asarray(layout.cell_to_world(*c, robot=AGENT_NAMES[i])))
    if not verdict.ok and sigmas:
        for check in checks:
            if check.sigma is not None and check.sigma >= sigma - 1e-12:
                check.problems.append(f"localization sigma {check.sigma:.3f} m: {verdict.describe()}")
    return checks, verdict.describe()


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


class LabRun:
    """One run of ``schedule`` on ``robots`` into the folder ``out`` (its report and log); ``say`` prints a line
    for the operator (default: stdout). ``clock`` and ``sleep`` are the run's time (seconds)."""

    def __init__(self, schedule: Mapping[str, Any], robots: Mapping[str, Navigator], *, out: Path,
                 config: RunnerConfig | None = None, say: Callable[[str], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                 argv: Sequence[str] | None = None, view: Any = None) -> None:
        self.schedule, self.robots, self.out = schedule, robots, Path(out)
        self.view = view  # a gvdn_lab.live.LiveView, or None
        self.config = config or RunnerConfig()
        self.say = say or (lambda line: print(line, flush=True))
        self.clock, self.sleep, self.argv = clock, sleep, list(argv or sys.argv)
        if (self.out / REPORT_FILE).exists():
            raise GvdnError(f"{self.out} holds another run's report: choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        self.log_file = open(self.out / LOG_FILE, "a", encoding="utf-8")  # noqa: SIM115 (closed in write_report)
        self.t0: float | None = None
        self.checks: list[Check] = []
        self.budget = ""
        self.executor: ScheduleExecutor | None = None
        self.track: dict[str, dict[str, list[float]]] = {r: {k: [] for k in ("t", "x", "y", "yaw", "sigma")}
                                                         for r in schedule["robots"]}
        self.status: dict[str, str] = {}
        self.outcome = "not started"

    def log(self, level: str, text: str) -> None:
        """A line of the run log (and for the operator, unless it is a routine INFO the status lines say)."""
        t = 0.0 if self.t0 is None else self.clock() - self.t0
        line = f"{t:8.2f} s {level:5} {text}"
        self.log_file.write(line + "\n")
        self.log_file.flush()
        if self.view is not None:
            self.view.event(t, level, text)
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
        return all(not c.problems for c in self.checks)

    def run(self) -> bool:
        """Execute the schedule until it is done, aborts, times out or Ctrl-C; the report is written in every
        case. Returns whether it finished."""
        cfg = self.config
        ex = self.executor = ScheduleExecutor(
            self.schedule, self.robots, log=self.log,
            config=ExecutorConfig(goal_timeout=cfg.goal_timeout, retries=cfg.retries, tracking=cfg.tracking))
        self.t0 = self.clock()
        next_sample = 0.0
        self.outcome = "running"
        try:
            while not ex.finished and ex.aborted is None:
                t = self.clock() - self.t0
                ex.poll(t)
                if t >= next_sample:
                    self._sample(t)
                    next_sample = t + TRACK_PERIOD
                self._status_lines()
                if t > cfg.timeout:
                    ex.abort(f"the schedule did not finish within {cfg.timeout:g} s")
                    break
                self.sleep(cfg.period)
        except KeyboardInterrupt:
            ex.abort("Ctrl-C")
            self.outcome = "interrupted (Ctrl-C): every goal cancelled"
        else:
            self.outcome = "finished" if ex.finished else f"aborted: {ex.aborted}"
        finally:
            if ex.aborted is not None and not self.outcome.startswith("interrupted"):
                self.outcome = f"aborted: {ex.aborted}"
            self._sample(self.clock() - self.t0)
            self._status_lines()
        self.log("INFO", self.outcome)
        self.say(self.outcome)
        return ex.finished

    def _sample(self, t: float) -> None:
        poses = {r: nav.pose() for r, nav in self.robots.items()}
        if self.view is not None:
            self.view.poses(t, poses)
        for r, nav in self.robots.items():
            x, y, yaw = poses[r]
            for key, v in (("t", t), ("x", x), ("y", y), ("yaw", yaw), ("sigma", nav.uncertainty())):
                self.track[r][key].append(round(float(v), 4) if math.isfinite(v) else None)

    def _status_lines(self) -> None:
        """One line per robot whenever what it does changes."""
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
            if self.status.get(r) != text:
                self.status[r] = text
                self.log("INFO", f"{r}: {text}")
                self.say(f"{r:6} {text}")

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
            "aborted": None if ex is None else ex.aborted,
            "schedule": {"graph": self.schedule.get("graph"), "sha256": schedule_digest(self.schedule),
                         "crossing_order": self.schedule["plan"]["crossing_order"]},
            "config": asdict(self.config), "preflight": [asdict(c) for c in self.checks], "error_budget": self.budget,
            "waypoints": waypoints, "arrivals": arrivals,
            "crossing_order": crossing_order(self.schedule, done) if ex is not None else [],
            "track": self.track,
            "provenance": {"argv": self.argv, "python": platform.python_version(), "numpy": np.__version__,
                           "platform": platform.platform(), "started_unix": time.time()},
        }

    def write_report(self) -> Path:
        """Write the report atomically (a temporary file moved into place) and close the log."""
        path = self.out / REPORT_FILE
        fd, tmp = tempfile.mkstemp(dir=self.out, prefix=f".{REPORT_FILE}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(self.report(), f, indent=1)
                f.write("\n")
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self.log_file.close()
        if self.view is not None:
            self.view.close()
        return path
