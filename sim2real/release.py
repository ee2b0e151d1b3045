"""When may a simulated robot start its next move: one release rule per execution mode, behind one protocol.

- ``AdgRule``: the Action Dependency Graph, through the same executor the lab runs
  (``gvdn_lab.executor.ScheduleExecutor`` over each robot's ``_SimNavigator``).
- ``BarrierRule``: grid step k starts when every robot has finished step k - 1 and stands still; a
  follower in the step its leader leaves a cell waits for the graph's edge (``gvdn_lab.adg.has_left``).
- ``PeriodRule``: each robot starts its move of step k at its own clock's (k - 1) x period, once no
  other robot is within the follow lock of its target; moves done after their slot are late.

A rule sees the run (``sim2real.run.Run``) it belongs to: its robots, moves and clock, and starts moves
through the run's navigators (``sim2real.navigation.Fleet``). It is asked, every control tick, to
``release`` what may go; and, to diagnose and report, why a move is not ``due``, whether a robot waits
for a clock, which grid step an arrival counts for and whether a move was late.
Nothing outside the rules asks which mode runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gvdn.relational import RelationalNetwork
from gvdn.switch import COLS
from gvdn_lab.adg import Dwell, Move, RecentMean, has_left
from gvdn_lab.executor import ExecutorConfig, ScheduleExecutor
from gvdn_lab.geometry import square_clearance
from sim2real.navigation import Fleet
from sim2real.report import MoveRecord
from sim2real.run import IDLE, Run
from sim2real.schedule import build_schedule


def audit_release(run: Run, j: int, m: int) -> None:
    """Robot j's move m is released: where each robot it waited for truly is, its shell's clearance from the
    cell (``MoveRecord.leaver_clearance``, the smallest), judged on the true poses as every clearance is."""
    rec, true = run.records[(j, m)], run.lab.poses()
    for dep in run.graph.deps.get((j, m), ()):
        leaver, cell = dep.before, dep.cell
        clear = square_clearance(true[leaver.robot, :2], run.cells.true_xy(j, cell), run.layout.cell_size / 2,
                                 run.radius)
        rec.leaver_clearance = clear if rec.leaver_clearance is None else min(rec.leaver_clearance, clear)
        if clear < 0:
            run.event("ERROR", f"{run.names[j]} released into {cell} while {run.names[leaver.robot]}'s shell "
                                 f"still overlaps it by {-clear:.3f} m")


class Rule:
    """What every mode shares: a robot's executor starts after its start delay; arrivals count for their
    move's own grid step; nothing is late; the graph's dependencies explain who blocks whom."""

    budgeted = True
    """Whether the error budget (``gvdn_lab.budget``) applies: execution by the dependency graph."""
    uses_dependencies = True
    """Whether a move is released by the graph's dependencies (robot-robot intervals are attributed to them)."""

    def __init__(self, run: Run, fleet: Fleet, schedule: Mapping[str, Any] | None = None) -> None:
        self.run, self.fleet = run, fleet
        self.step_start: dict[int, float] = {1: 0.0}
        """Barrier: when each grid step began (the report's step times)."""

    def release(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        """Start each robot's next move that the rule lets go now; whether any started."""
        raise NotImplementedError

    def due(self, i: int, move: Move) -> str | None:
        """Why robot i's next move is not due yet (its executor has not started, its clock, the barrier), or
        None once it is: from then on it is ready, and anything else that holds it is a wait."""
        run = self.run
        if run.t < run.start_delay[i] - 1e-9:
            return f"its executor, which starts at {run.start_delay[i]:.2f} s"
        return None

    def clock_due(self, i: int, move: Move) -> float:
        """s: when robot i's next move is due by the clock alone."""
        return float(self.run.start_delay[i])

    def waiting_for_a_clock(self) -> bool:
        """Whether an unfinished robot waits for a time (its executor's start, its period slot): waiting
        for the clock is the plan, not a stall."""
        run = self.run
        for i in range(run.n):
            m = run.next_move[i]
            if run.nav[i] != IDLE or m == len(run.moves[i]):
                continue
            if run.t < self.clock_due(i, run.moves[i][m]) - 1e-9:
                return True
        return False

    def arrival_step(self, move: Move) -> int:
        """The grid step a robot's arrival counts for (adg: the move's own; steps have no common clock)."""
        return move.step

    def late_by(self, move: Move) -> float | None:
        """s after its slot that a move just done was done (None: on time, or no slots)."""
        return None

    def on_start(self, i: int, m: int, rec: MoveRecord) -> None:
        """Robot i's move m is released: audit it against the robots it waited for."""
        audit_release(self.run, i, m)

    def finish(self) -> None:
        """The run is over: complete what the records of moves never released say."""


class _ClockedRule(Rule):
    """Barrier and period: each idle robot's next move goes once it is ``due`` and nothing ``blocks`` it."""

    def prepare(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        """Before the releases of a tick; whether something progressed."""
        return False

    def blockers(self, i: int, move: Move, seen: np.ndarray) -> list[str]:
        """What holds robot i's due move back now (empty: it may go)."""
        raise NotImplementedError

    def release(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        run = self.run
        progressed = self.prepare(seen, arrived)
        for i in range(run.n):
            m = run.next_move[i]
            if run.nav[i] != IDLE or m == len(run.moves[i]):
                continue
            move = run.moves[i][m]
            if self.due(i, move) is not None:
                continue
            rec = run.records[(i, m)]
            if rec.ready is None:
                rec.ready = run.t
            blockers = self.blockers(i, move, seen)
            if blockers:
                if blockers != run.blocking[i][1]:
                    if not run.blocking[i][1]:
                        run.blocking[i] = (run.t, blockers)
                        run.event("INFO", f"{run.names[i]} waits: {'; '.join(blockers)}", move.step)
                    else:
                        run.blocking[i] = (run.blocking[i][0], blockers)
                    for b in blockers:
                        if b not in rec.waited_for:
                            rec.waited_for.append(b)
                continue
            self.fleet.start_move(i)
            progressed = True
        return progressed


class BarrierRule(_ClockedRule):
    """Grid step k starts when every robot has finished step k - 1 and stands still; within a step, a
    follower waits until its leader has left the cell (the graph's edge, ``has_left``)."""

    def __init__(self, run: Run, fleet: Fleet, schedule: Mapping[str, Any] | None = None) -> None:
        super().__init__(run, fleet)
        self.barrier_step = 1
        self.satisfied: set[tuple[int, int, int, int]] = set()  # (robot, move, waiting robot, its move) done
        self.dwell = Dwell()  # how long each departure's test has held
        self.recent = RecentMean()  # each robot's reported position, averaged over the dwell (as the executor's)

    def prepare(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        self._satisfy(seen)
        return self._advance(arrived)

    def due(self, i: int, move: Move) -> str | None:
        why = super().due(i, move)
        if why is None and move.step > self.barrier_step:
            late = [self.run.names[j] for j in range(self.run.n) if self._step_open(j, self.barrier_step)]
            return f"the barrier of step {self.barrier_step}" + (f" ({', '.join(late)} not done)" if late else "")
        return why

    def blockers(self, i: int, move: Move, seen: np.ndarray) -> list[str]:
        return [dep.describe() for dep in self.run.graph.deps.get((i, move.index), ())
                if (dep.before.robot, dep.before.index, i, move.index) not in self.satisfied]

    def arrival_step(self, move: Move) -> int:
        return self.barrier_step

    def _satisfy(self, seen: np.ndarray) -> None:
        """Mark the departures that have happened (``gvdn_lab.adg.has_left``), for each robot whose next
        move waits for one (a follower in the step its leader leaves the cell)."""
        run = self.run
        mean = [self.recent.update(i, run.t, seen[i, :2]) for i in range(run.n)]
        for j in range(run.n):
            m = run.next_move[j]
            if run.nav[j] != IDLE or m == len(run.moves[j]):
                continue
            for dep in run.graph.deps.get((j, m), ()):
                b = dep.before
                key = (b.robot, b.index, j, m)
                if key in self.satisfied or run.next_move[b.robot] <= b.index:
                    continue
                clear = has_left(mean[b.robot], seen[j, :2], run.cells.believed_xy(j, dep.cell),
                                 leaver_done=run.records[(b.robot, b.index)].done is not None,
                                 cell_size=run.layout.cell_size, radius=run.radius,
                                 margin=run.config.min_clearance + run.profile.tracking,
                                 sigma=math.sqrt(2) * run.cell_sigma, leaver_sigma=run.cell_sigma)
                if self.dwell.held(key, clear, run.t):
                    self.satisfied.add(key)

    def _step_open(self, j: int, k: int) -> bool:
        """Whether robot j still has an unfinished move of grid step k."""
        run = self.run
        return any(m.step == k and run.records[(j, m.index)].done is None for m in run.moves[j])

    def _advance(self, arrived: np.ndarray) -> bool:
        """Step k ends when its moves are done and every robot stands still; then k + 1 begins."""
        run, progressed = self.run, False
        while self.barrier_step <= run.plan.n_steps:
            k = self.barrier_step
            if any(self._step_open(j, k) for j in range(run.n)) or not arrived.all():
                break
            if run.t <= self.step_start[k]:
                break
            self._check_cells(k)
            self.barrier_step = k + 1
            self.step_start[k + 1] = run.t
            progressed = True
        return progressed

    def _check_cells(self, k: int) -> None:
        """Check every robot at the end of step k, as the grid has them (holders pushed away)."""
        run = self.run
        poses = run.lab.poses()
        cells = run.cells.cells_of(poses[:, :2])
        for i in range(run.n):
            r, c = map(int, run.plan.trace[k, i])
            if int(cells[i]) != r * COLS + c and not any(d["robot"] == run.names[i] and d["step"] == k
                                                         for d in run.divergence):
                off = float(np.hypot(*(poses[i, :2] - run.cells.true_xy(i, (r, c)))))
                run.divergence.append({"robot": run.names[i], "step": k, "reason": f"not in {(r, c)} at the barrier",
                                       "distance": off, "time": run.t})
                run.event("ERROR", f"divergence: {run.names[i]} not in {(r, c)} at the end of step {k}", k)


class PeriodRule(_ClockedRule):
    """Time-triggered: each robot starts its move of step k at (k - 1) x ``step_period`` on its own clock
    (skewed by its start delay), once no other robot is within the follow lock of its target."""

    budgeted = False
    uses_dependencies = False

    def __init__(self, run: Run, fleet: Fleet, schedule: Mapping[str, Any] | None = None) -> None:
        super().__init__(run, fleet)
        self.period = float(run.config.step_period)
        self.follow_lock = 2 * run.radius + run.config.min_clearance

    def clock_due(self, i: int, move: Move) -> float:
        return float(self.run.start_delay[i] + (move.step - 1) * self.period)

    def due(self, i: int, move: Move) -> str | None:
        why = super().due(i, move)
        if why is None:
            slot = self.run.start_delay[i] + (move.step - 1) * self.period
            if self.run.t < slot - 1e-9:
                return f"its clock: step {move.step} starts at {slot:.2f} s"
        return why

    def blockers(self, i: int, move: Move, seen: np.ndarray) -> list[str]:
        run = self.run
        target = run.cells.believed_xy(i, move.dst)
        d = np.hypot(*(seen[:, :2] - target).T)
        d[i] = np.inf
        near = [run.names[j] for j in np.flatnonzero(d < self.follow_lock)]
        return [f"{run.names[i]} waits until {j} is at least {self.follow_lock:.2f} m from {move.dst}" for j in near]

    def arrival_step(self, move: Move) -> int:
        return max(1, math.ceil(self.run.t / self.period - 1e-9))

    def late_by(self, move: Move) -> float | None:
        slot_end = move.step * self.period
        return self.run.t - slot_end if self.run.t > slot_end + 1e-9 else None


class AdgRule(Rule):
    """The Action Dependency Graph through the lab's own executor: its navigators are the simulated
    robots, its waypoints the schedule's (exported, or made here from the plan when ``schedule`` is None)."""

    def __init__(self, run: Run, fleet: Fleet, schedule: Mapping[str, Any] | None = None) -> None:
        super().__init__(run, fleet)
        navigators = fleet.navigators()
        if schedule is None:
            verified = run.budget.record(controller=run.config.controller, disturbances="this rollout's") \
                if run.budget is not None else {}
            schedule = build_schedule(run.plan, run.layout, network=RelationalNetwork(np.eye(run.n)),
                                      graph_name="rollout", policy_label="", policy_file=None, error_budget=verified)
        errors = run.errors
        self.executor = ScheduleExecutor(
            schedule, navigators,
            config=ExecutorConfig(min_clearance=run.config.min_clearance, radius=run.radius, goal_timeout=math.inf,
                                  tracking=errors.tracking, calibration_sigma=errors.calibration),
            start_at={name: float(run.start_delay[i]) for i, name in enumerate(run.names)},
            log=lambda level, text: run.event(level, text), on_release=self._audit,
            target=lambda robot, w: run.cells.waypoint_world(run.names.index(robot), w["x"], w["y"], w["to"]))

    def release(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        run = self.run
        run.seen = seen
        progressed = self.executor.poll(run.t)
        for i, name in enumerate(run.names):
            blockers = self.executor.blocked(name)
            if blockers:
                run.blocking[i] = (run.blocking[i][0] if run.blocking[i][1] else run.t, blockers)
        return progressed

    def on_start(self, i: int, m: int, rec: MoveRecord) -> None:
        """The executor audited the release (``on_release``); the record takes the executor's log."""
        log = self.executor.logs[self.run.names[i]][m]
        rec.ready, rec.waited_for = log.ready, list(log.waited_for)

    def finish(self) -> None:
        run = self.run
        for (i, m), rec in run.records.items():
            if rec.released is None:
                log = self.executor.logs[run.names[i]][m]
                rec.ready, rec.waited_for = log.ready, list(log.waited_for)

    def _audit(self, robot: str, k: int) -> None:
        """The executor releases ``robot``'s move k; audit it against each robot it waited for."""
        audit_release(self.run, self.run.names.index(robot), k)


RULES: dict[str, type[Rule]] = {"adg": AdgRule, "barrier": BarrierRule, "period": PeriodRule}
"""The rule of each ``--execution`` mode."""
