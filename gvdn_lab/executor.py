"""Execute an exported schedule (``export-schedule``) on robots, simulated or real, through a small
navigator protocol: send a goal pose, is it done, did it fail, cancel, where are you.

Each robot drives its own waypoints in order; a waypoint is sent once every ``wait_for`` of it is
satisfied (ADG's rule, ``gvdn_lab.adg.has_left``): the other robot's waypoint out of that cell is
done, and its shell, as its navigator reports its pose, is out of the cell by ``confidence`` sigmas
of its position uncertainty and clear of this robot's path into the cell by the margin plus
``confidence`` sigmas of the two robots' (each navigator's ``uncertainty``). A leaver that cannot
be confirmed keeps the waiter waiting, and the wait says why (its sigma, the clearance it has and
the one it needs). A goal that fails or outlasts
``goal_timeout`` is sent again up to ``retries`` times; after that the executor aborts cleanly:
every navigator is cancelled and nothing more is sent. Poses and goals are in each robot's map
frame; the schedule's layout says where each map lies (``GridLayout.from_map``).

No ROS and no MuJoCo here (the standard library and numpy: the lab side): the lab's navigators live in
``gvdn_lab.ros2`` (``plan/run_lab.py``); ``rollout-physics --execution adg`` drives the MuJoCo robots with
this same executor; ``sim2real.executor`` loads and verifies a schedule for it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from gvdn_lab.adg import Dwell, RecentMean, has_left, release_clearance
from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import CONFIDENCE, CONFIRM_DWELL, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.geometry import square_clearance
from gvdn_lab.layout import GridLayout, parse_layout

IDLE, ACTIVE, SUCCEEDED, FAILED = "idle", "active", "succeeded", "failed"
SCHEMA, SCHEDULE_FILE, SCHEMA_FILE = "gvdn.schedule/1", "schedule.json", "schedule.schema.json"


class Navigator(Protocol):
    """One robot's navigation stack, as the executor sees it (nav2's in ``gvdn_lab.ros2``, the simulated ones in
    ``sim2real.navigation``)."""

    def go_to(self, x: float, y: float, yaw: float) -> None:
        """Start driving to a map-frame pose (non-blocking)."""

    def status(self) -> str:
        """``idle``, ``active``, ``succeeded`` or ``failed``: the latest goal's state."""

    def cancel(self) -> None:
        """Stop driving now."""

    def pose(self) -> tuple[float, float, float]:
        """The robot's map-frame x, y (m) and yaw (rad), as its localization reports them."""

    def uncertainty(self) -> float:
        """The 1-sigma uncertainty (m) of the reported position along any direction (in the lab: the square
        root of the larger eigenvalue of the localization's x-y covariance; 0 when it is exact)."""


@dataclass(frozen=True)
class ExecutorConfig:
    """``min_clearance``: the margin by which a leaver must be clear of a waiting robot's path; ``radius``: the
    robot's shell (m);
    ``confidence``: sigmas of position uncertainty added to the margin; ``goal_timeout``: seconds a goal may
    stay active; ``retries``: sends of a failed goal before aborting."""

    min_clearance: float = DEFAULT_MIN_CLEARANCE
    confidence: float = CONFIDENCE
    tracking: float = 0.0
    """m: how far off its straight path a waiting robot may drive (added to the margin to its path)."""
    calibration_sigma: float = 0.0
    """m: 1-sigma error of the layout's cell centres per axis (fit-layout's residual): what a map point is off
    from the lab's true one, combined with the navigators' uncertainty."""
    dwell: float = CONFIRM_DWELL
    """s: how long a leaver's confirmation must hold without a break before a waiter is released."""
    radius: float = ROBOT_RADIUS
    goal_timeout: float = 120.0
    retries: int = 2


@dataclass
class WaypointLog:
    """What happened to one waypoint (times in the executor's clock, s)."""

    id: str
    ready: float | None = None
    sent: float | None = None
    done: float | None = None
    attempts: int = 0
    waited_for: list[str] = field(default_factory=list)


def layout_of(schedule: Mapping[str, Any]) -> GridLayout:
    """The layout a schedule was exported for (its ``layout``, as ``GridLayout.to_dict`` wrote it)."""
    doc = schedule["layout"]
    frames = dict(doc.get("frames", {}))
    layout_doc = {"cell_size": doc["cell_size"], "origin": doc["origin"], "robots": doc.get("calibration", {}),
                  "frames": {k: v for k, v in frames.items() if k != "*"}}
    if "*" in frames:
        layout_doc["frame"] = frames["*"]
    # the centres' bound is the schedule check's (check_layout): a simulation may drive a layout no lab passes
    return parse_layout(layout_doc, source="schedule layout", strict=False)


class ScheduleExecutor:
    """Releases each robot's waypoints as the schedule's waits allow; ``poll(t)`` once per tick.

    ``navigators`` maps each robot of the schedule to its ``Navigator``; ``start_at`` optionally
    delays a robot's first waypoint (a robot brought up late); ``log(level, text)`` hears every
    goal sent, done, failed and waited on; ``target(robot, waypoint)`` is where that robot will stand
    once it has reached a waypoint, in the world frame (default: the waypoint's own x, y from its map
    frame; a simulation adds its calibration error); ``on_release(robot, k)`` hears each waypoint
    released, before it is sent (a simulation audits where the robots truly are).
    """

    def __init__(self, schedule: Mapping[str, Any], navigators: Mapping[str, Navigator], *,
                 config: ExecutorConfig | None = None, start_at: Mapping[str, float] | None = None,
                 log: Callable[[str, str], None] | None = None,
                 target: Callable[[str, Mapping[str, Any]], np.ndarray] | None = None,
                 on_release: Callable[[str, int], None] | None = None) -> None:
        if schedule.get("schema") != SCHEMA:
            raise GvdnError(f"not a gvdn schedule (schema {schedule.get('schema')!r}; expected {SCHEMA!r})")
        self.config = config or ExecutorConfig()
        self.layout = layout_of(schedule)
        self.robots = list(schedule["robots"])
        missing = [r for r in self.robots if r not in navigators]
        if missing:
            raise GvdnError(f"no navigator for {', '.join(missing)}")
        self.nav = navigators
        self.waypoints = {r: list(schedule["robots"][r]["waypoints"]) for r in self.robots}
        self.index = {w["id"]: (r, k) for r in self.robots for k, w in enumerate(self.waypoints[r])}
        self.logs = {r: [WaypointLog(w["id"]) for w in self.waypoints[r]] for r in self.robots}
        self.next = dict.fromkeys(self.robots, 0)  # each robot's next waypoint to send
        self.active: dict[str, int | None] = dict.fromkeys(self.robots)  # the waypoint being driven to
        self.start_at = dict(start_at or {})
        self.satisfied: set[tuple[str, str]] = set()  # (waiting waypoint, awaited waypoint)
        self.dwell = Dwell(self.config.dwell)  # how long each (waiting, awaited) test has held
        self.recent = RecentMean(self.config.dwell)  # each robot's reported position, averaged over the dwell
        self.log = log or (lambda level, text: None)
        self.aborted: str | None = None
        self._blocked: dict[str, list[str]] = {r: [] for r in self.robots}
        self.target = target or (lambda robot, w: np.asarray(self.layout.from_map(np.array([w["x"], w["y"]]), robot)))
        self.on_release = on_release

    @property
    def finished(self) -> bool:
        """Every waypoint done (and not aborted)."""
        return self.aborted is None and all(self.next[r] == len(self.waypoints[r]) and self.active[r] is None
                                            for r in self.robots)

    def blocked(self, robot: str) -> list[str]:
        """What holds ``robot``'s next waypoint back (the waits' texts), as of the last poll."""
        return list(self._blocked[robot])

    def poll(self, t: float) -> bool:
        """One tick at time t: finished goals, failures and timeouts, then releases. Returns whether a
        waypoint was sent or done."""
        if self.aborted is not None:
            return False
        progressed = self._follow_goals(t)
        if self.aborted is None:
            progressed |= self._release(t)
        return progressed

    def abort(self, reason: str) -> None:
        """Stop every robot and send nothing more."""
        if self.aborted is not None:
            return
        self.aborted = reason
        failed: list[Exception] = []
        for r in self.robots:  # every robot is asked, whatever one of them raises
            try:
                self.nav[r].cancel()
            except Exception as exc:
                failed.append(exc)
        self.log("ERROR", f"aborted: {reason}; every robot cancelled")
        if failed:
            raise failed[0]

    def _follow_goals(self, t: float) -> bool:
        progressed = False
        for r in self.robots:
            k = self.active[r]
            if k is None:
                continue
            w, rec, state = self.waypoints[r][k], self.logs[r][k], self.nav[r].status()
            if state == SUCCEEDED:
                rec.done, self.active[r] = t, None
                progressed = True
                continue
            timed_out = state == ACTIVE and rec.sent is not None and t - rec.sent > self.config.goal_timeout
            if state == FAILED or timed_out:
                why = "failed" if state == FAILED else f"did not finish within {self.config.goal_timeout:g} s"
                # a timed-out goal is not cancelled first: the goal sent again preempts it (nav2 would abort a new
                # goal that arrives while the old one is being cancelled)
                if rec.attempts > self.config.retries:
                    self.abort(f"{r}'s goal {w['id']} {why} {rec.attempts} times")
                    return progressed
                self.log("WARN", f"{r}'s goal {w['id']} {why}; sending it again")
                self._send(r, k, t)
        return progressed

    def _release(self, t: float) -> bool:
        progressed = False
        poses = {r: np.asarray(self.layout.from_map(np.array(self.nav[r].pose()[:2]), r)) for r in self.robots}
        mean = {r: self.recent.update(r, t, poses[r]) for r in self.robots}
        for r in self.robots:
            k = self.next[r]
            if k == len(self.waypoints[r]) or t < self.start_at.get(r, 0.0) - 1e-9:
                continue
            # tested while the robot still drives to its previous waypoint too, so the dwell runs meanwhile
            waits = self.waypoints[r][k]["wait_for"]
            blockers = [b for dep in waits if (b := self._satisfy(r, k, dep, poses, mean, t))]
            if self.active[r] is not None:
                continue
            rec = self.logs[r][k]
            if rec.ready is None:
                rec.ready = t
            if blockers:
                if blockers != self._blocked[r]:
                    if not self._blocked[r]:
                        self.log("INFO", f"{r} waits: {'; '.join(blockers)}")
                    self._blocked[r] = blockers
                    # one entry per reason (its figures as first seen): the figures change every tick
                    seen = {b.split(" (")[0] for b in rec.waited_for}
                    rec.waited_for += [b for b in blockers if b.split(" (")[0] not in seen]
                continue
            self._blocked[r] = []
            self.next[r] = k + 1
            if self.on_release is not None:
                self.on_release(r, k)
            self._send(r, k, t)
            progressed = True
        return progressed

    def _satisfy(self, robot: str, k: int, dep: Mapping[str, Any], poses: Mapping[str, np.ndarray],
                 mean: Mapping[str, np.ndarray], t: float) -> str | None:
        """None once ``robot``'s waypoint k may go as far as ``dep`` is concerned, else what it waits for.

        The pose test runs every tick from the moment the leaver is on its way (``Dwell``); the dependency
        is satisfied once the leaver's move is completed, the test has held for the dwell, and the waiting
        robot stands where it will start from (the last test is against its real path)."""
        key = (self.waypoints[robot][k]["id"], dep["waypoint"])
        if key in self.satisfied:
            return None
        other, j = self.index[dep["waypoint"]]
        cell = tuple(dep["cell"])
        cfg, target, size = self.config, self.target(robot, self.waypoints[robot][k]), self.layout.cell_size
        own = math.hypot(self.nav[other].uncertainty(), cfg.calibration_sigma)
        waiter = math.hypot(self.nav[robot].uncertainty(), cfg.calibration_sigma)
        sigma = math.hypot(own, waiter)
        margin = cfg.min_clearance + cfg.tracking
        started = self.logs[other][j].sent is not None
        clear = started and has_left(mean[other], poses[robot], target, leaver_done=True, cell_size=size,
                                     radius=cfg.radius, margin=margin, sigma=sigma, leaver_sigma=own,
                                     confidence=cfg.confidence)
        held = self.dwell.held(key, clear, t)
        if self.logs[other][j].done is None:  # its move out of the cell is not completed
            return f"{robot} waits until {other} has left {cell}"
        if held and self.active[robot] is None:
            self.satisfied.add(key)
            return None
        if clear:
            return f"{robot} waits until {other} has stayed confirmed clear of {cell} for {cfg.dwell:g} s"
        out = square_clearance(mean[other], target, size / 2, cfg.radius)
        if not out >= cfg.confidence * own:
            return (f"{robot} waits until {other} is confirmed out of {cell} ({other}'s position uncertain, "
                    f"sigma {own:.2f} m: its shell {out:.2f} m out of the cell, {cfg.confidence * own:.2f} m needed)")
        clear = release_clearance(mean[other], poses[robot], target, radius=cfg.radius)
        need = margin + cfg.confidence * sigma
        return (f"{robot} waits until {other} is confirmed clear of {cell} (the two positions uncertain, sigma "
                f"{sigma:.2f} m: {clear:.2f} m clear of {robot}'s path, {need:.2f} m needed)")

    def _send(self, robot: str, k: int, t: float) -> None:
        w, rec = self.waypoints[robot][k], self.logs[robot][k]
        rec.sent, rec.attempts = t, rec.attempts + 1
        self.active[robot] = k
        self.nav[robot].go_to(float(w["x"]), float(w["y"]), float(w["yaw"]))

    def run(self, *, clock: Callable[[], float], tick: Callable[[], None], timeout: float = math.inf,
            observe: Callable[[float], None] | None = None) -> bool:
        """Poll until every waypoint is done, an abort, or ``timeout`` s on ``clock``; ``tick`` waits (or
        steps a simulation) between polls, ``observe(t)`` hears each poll's time (after it). Returns
        whether the schedule finished."""
        start = clock()
        while not self.finished and self.aborted is None:
            t = clock() - start
            self.poll(t)
            if observe is not None:
                observe(t)
            if clock() - start > timeout:
                self.abort(f"the schedule did not finish within {timeout:g} s")
                break
            tick()
        return self.finished
