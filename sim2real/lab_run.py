"""A schedule run on robots that report their own poses (the lab's TurtleBot4s), logged and judged as
``rollout-physics`` logs and judges a simulated run: the same ``RolloutReport`` (JSON) and the same
Rerun layout (``world/robots/<name>``, ``grid/*``, ``events``, ``safety``, the clearance plots).

The executor is ``gvdn_lab.executor.ScheduleExecutor``; this module samples every robot's reported
pose at each poll, turns the executor's waypoint log into the report's moves and grid steps, and
judges the poses: clearance intervals below ``min_clearance`` (robot-robot and robot-wall, on the
robot's real shell), goals reached off their cell (divergences), an abort (the report's stall:
who was waiting for what), arrival steps and the crossing order against the grid's. The poses are
what the robots' localization reports, the only ones a lab has. Contacts cannot be seen in poses:
the report's ``contacts`` is empty and its ``config["contacts"]`` says they were not observed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from gvdn.analysis import crossing_order
from gvdn.switch import AGENT_NAMES, GOALS
from gvdn_lab.executor import ExecutorConfig, Navigator, ScheduleExecutor, layout_of
from sim2real.executor import plan_of
from sim2real.report import LAB_MODE, MoveRecord, RolloutReport, Stall, send_intervals, send_steps, step_records
from sim2real.safety import SafetyMonitor, lab_wall_rects

NOT_OBSERVED = "not observed: a lab run judges the robots' reported poses, which cannot show a contact"


class ReportedRun:
    """Runs ``schedule`` on ``navigators`` and keeps what a report and a recording need.

    ``hooks`` (a ``sim2real.recording.Recorder``, or None) receives the reported poses every
    ``sample_period`` s, the executor's log lines and, in ``report``, the grid steps and the safety
    intervals; ``echo`` hears each log line as it happens (an operator's console); ``controller`` names
    the navigation stack in the report.
    """

    def __init__(self, schedule: Mapping[str, Any], navigators: Mapping[str, Navigator], *,
                 config: ExecutorConfig | None = None, hooks: Any = None, sample_period: float = 0.1,
                 echo: Callable[[str], None] | None = None, controller: str = "nav2") -> None:
        self.schedule, self.hooks, self.echo, self.controller = schedule, hooks, echo, controller
        self.config = config or ExecutorConfig()
        self.layout, self.plan = layout_of(schedule), plan_of(schedule)
        self.names = list(schedule["robots"])
        self.nav = navigators
        self.t, self.next_sample = 0.0, 0.0
        self.events: list[tuple[float, str, str]] = []
        self.executor = ScheduleExecutor(schedule, navigators, config=self.config, log=self._note)
        self.safety = SafetyMonitor(n=len(self.names), radius=self.config.radius, rects=lab_wall_rects(self.layout),
                                    min_clearance=self.config.min_clearance)
        cells, _ = self.layout.cell_centres()
        self.cells = cells
        self.centres = np.stack([self.layout.cell_centres(r)[1] for r in self.names])  # (n, C, 2)
        self.sample_period = sample_period
        self.trace: list[list[tuple[int, int]]] = []  # the cells the robots were in, each change once
        self.ends: dict[tuple[int, int], tuple[bool, list[float]]] = {}  # (robot, waypoint): (in its cell, x y)
        self.divergence: list[dict[str, Any]] = []
        self.arrival_time: dict[str, float | None] = dict.fromkeys(self.names)
        self.arrival_step: dict[str, int | None] = dict.fromkeys(self.names)
        self.wall_start = time.perf_counter()

    # --- during the run -----------------------------------------------------------------------------
    def run(self, *, clock: Callable[[], float], tick: Callable[[], None], timeout: float = math.inf) -> bool:
        """Execute until done, an abort, ``timeout`` s or Ctrl-C (an abort that stops every robot);
        returns whether every waypoint was reached."""
        try:
            return self.executor.run(clock=clock, tick=tick, timeout=timeout, observe=self.observe)
        except KeyboardInterrupt:
            self.executor.abort("interrupted (Ctrl-C)")
            return False

    def world_poses(self) -> np.ndarray:
        """(n, 3) each robot's reported pose in the world frame: x, y (m), yaw (rad)."""
        out = np.empty((len(self.names), 3))
        for i, r in enumerate(self.names):
            x, y, yaw = self.nav[r].pose()
            out[i, :2] = self.layout.from_map(np.array([x, y]), r)
            out[i, 2] = yaw - math.radians(self.layout.frame(r).rotation_deg)
        return out

    def _steps_now(self) -> list[int]:
        """Each robot's grid step: that of its latest sent waypoint (0 before the first)."""
        ex = self.executor
        return [int(ex.waypoints[r][ex.next[r] - 1]["step"]) if ex.next[r] else 0 for r in self.names]

    def _cells(self, xy: np.ndarray) -> list[tuple[int, int]]:
        d = ((self.centres - xy[:, None, :]) ** 2).sum(axis=-1)  # (n, C)
        return [self.cells[int(k)] for k in d.argmin(axis=1)]

    def observe(self, t: float) -> None:
        """After each poll at time t: the poses' cells, clearances, each newly done waypoint's end pose."""
        self.t = t
        poses = self.world_poses()
        if not np.isfinite(poses).all():  # a robot that has not reported a pose yet
            return
        cells = self._cells(poses[:, :2])
        if not self.trace or cells != self.trace[-1]:
            self.trace.append(cells)
        steps = self._steps_now()
        for iv in self.safety.check(t=t, xy=poses[:, :2], steps=steps)[1]:
            self._note("ERROR", f"clearance {iv.kind} below {self.config.min_clearance:g} m: "
                                f"{' & '.join(iv.who)} ({iv.value:.3f} m)")
        for i, r in enumerate(self.names):
            for k, log in enumerate(self.executor.logs[r]):
                if log.done is not None and (i, k) not in self.ends:
                    self._waypoint_done(i, k, poses[i], cells[i])
        if self.hooks is not None and t >= self.next_sample - 1e-9:
            self.hooks.sample_poses(t=t, step=max(steps), poses=poses)
            self.next_sample = t + self.sample_period

    def _waypoint_done(self, i: int, k: int, pose: np.ndarray, cell: tuple[int, int]) -> None:
        r, w = self.names[i], self.executor.waypoints[self.names[i]][k]
        dst = (int(w["to"][0]), int(w["to"][1]))
        in_cell = cell == dst
        self.ends[(i, k)] = (in_cell, [round(float(v), 4) for v in pose[:2]])
        if not in_cell:
            off = float(np.hypot(*(pose[:2] - self.layout.cell_to_world(*dst, robot=r))))
            self.divergence.append({"robot": r, "step": int(w["step"]), "reason": f"ended its move off {list(dst)}",
                                    "distance": off, "time": self.t})
            self._note("ERROR", f"divergence: {r} ended {w['id']} {off:.3f} m from {list(dst)}, in cell {list(cell)}")
        elif dst == GOALS[i] and self.arrival_time[r] is None:
            self.arrival_time[r], self.arrival_step[r] = self.t, int(w["step"])
            self._note("INFO", f"{r} arrived at its goal {list(dst)}")

    def _note(self, level: str, text: str) -> None:
        self.events.append((self.t, level, text))
        line = f"{self.t:7.2f} s: {text}"
        if self.hooks is not None:
            self.hooks.event(t=self.t, step=max(self._steps_now(), default=0), level=level, text=line)
        if self.echo is not None:
            self.echo(f"{level:5s} {line}")

    # --- after the run ------------------------------------------------------------------------------
    def _moves(self) -> dict[tuple[int, int], MoveRecord]:
        out = {}
        for i, r in enumerate(self.names):
            for k, (w, log) in enumerate(zip(self.executor.waypoints[r], self.executor.logs[r], strict=True)):
                in_cell, end_xy = self.ends.get((i, k), (None, None))
                out[(i, k)] = MoveRecord(robot=r, index=k, step=int(w["step"]), src=list(w["from"]), dst=list(w["to"]),
                                         ready=log.ready, released=log.sent, started=log.sent, reached=log.done,
                                         done=log.done, retries=max(log.attempts - 1, 0),
                                         waited_for=list(log.waited_for), in_cell=in_cell, end_xy=end_xy)
        return out

    def _stall(self) -> Stall | None:
        ex = self.executor
        if ex.aborted is None:
            return None
        robots = []
        for r in self.names:
            k = ex.active[r] if ex.active[r] is not None else ex.next[r]
            if k >= len(ex.waypoints[r]):
                continue
            w, log = ex.waypoints[r][k], ex.logs[r][k]
            state = (f"was driving to {w['id']} {list(w['to'])}" if ex.active[r] is not None
                     else f"waits: {'; '.join(ex.blocked(r)) or 'nothing'}")
            robots.append({"robot": r, "state": state, "since": log.sent or log.ready or 0.0, "next_move": k,
                           "step": int(w["step"])})
        return Stall(time=self.t, since=self.t, reason=ex.aborted, robots=robots)

    def report(self, *, graph: str = "", label: str = "") -> RolloutReport:
        """The run as a ``RolloutReport`` (mode ``lab``); sends the grid steps and intervals to ``hooks``."""
        moves = self._moves()
        steps = step_records(self.plan, moves)
        if self.hooks is not None:
            send_steps(self.hooks, self.plan, steps,
                       target=lambda i, cell: self.layout.cell_to_world(*cell, robot=self.names[i]))
            send_intervals(self.hooks, self.safety)
            for m in moves.values():
                if m.waited_for and m.ready is not None and m.released is not None:
                    self.hooks.wait(robot=m.robot, start=m.ready, end=m.released, step=m.step,
                                    reason="; ".join(m.waited_for))
        done = [m.done for m in moves.values()]
        n = len(self.names)
        real_trace = np.array(self.trace or [[tuple(c) for c in self.plan.trace[0].tolist()]], dtype=np.int64)
        records = sorted(moves.values(), key=lambda m: (m.step, AGENT_NAMES.index(m.robot)))
        return RolloutReport(
            graph=graph or str(self.schedule.get("graph", "")), policy=label or str(self.schedule["policy"]["label"]),
            n_agents=n, mode=LAB_MODE, controller=self.controller, cell_size=self.layout.cell_size, step_period=None,
            seed=0, steps=steps, moves=records, contacts=[], violations=self.safety.violations.all(),
            stall=self._stall(), grid_arrival_step=dict(self.plan.arrival_step),
            physics_arrival_step=dict(self.arrival_step), arrival_time=dict(self.arrival_time),
            grid_crossing_order=list(crossing_order(self.plan.trace, n)),
            physics_crossing_order=list(crossing_order(real_trace, n)),
            divergence=self.divergence + self._final_divergence(), min_pair_clearance=dict(self.safety.min_pair),
            min_wall_clearance=dict(self.safety.min_wall),
            makespan=max(done) if done and all(d is not None for d in done) else None,
            sim_time=self.t, wall_time=time.perf_counter() - self.wall_start, warnings={},
            min_clearance=self.config.min_clearance,
            dependencies=[{"robot": r, "step": int(w["step"]), "move": k, "waits_for": dep["robot"],
                           "leaving": list(dep["cell"]), "their_move": self.executor.index[dep["waypoint"]][1]}
                          for r in self.names for k, w in enumerate(self.executor.waypoints[r])
                          for dep in w["wait_for"]],
            config={"executor": {"min_clearance": self.config.min_clearance, "radius": self.config.radius,
                                 "goal_timeout": self.config.goal_timeout, "retries": self.config.retries},
                    "sample_period": self.sample_period, "contacts": NOT_OBSERVED, "layout": self.layout.to_dict()},
        )

    def _final_divergence(self) -> list[dict[str, Any]]:
        """Robots that finished every waypoint but do not stand in their final cell at the end."""
        if not self.trace:
            return []
        out = []
        for i, r in enumerate(self.names):
            final = tuple(int(v) for v in self.plan.trace[-1, i])
            if self.executor.next[r] == len(self.executor.waypoints[r]) and self.trace[-1][i] != final:
                where = self.world_poses()[i, :2]
                off = float(np.hypot(*(where - self.layout.cell_to_world(*final, robot=r))))
                out.append({"robot": r, "step": self.plan.n_steps, "reason": f"not in {final} at the end",
                            "distance": off, "time": self.t})
        return out

