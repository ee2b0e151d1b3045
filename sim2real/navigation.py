"""Each simulated robot's navigator: a released move's goal takes effect after its latency (or is lost and
sent again after the retry timeout), is driven to, then held for the waypoint pause; then the move is done.

``Fleet`` runs that state machine over a ``Run``'s robots (``Run.nav``); ``SimNavigator`` puts one robot behind
the executor's ``Navigator`` protocol, so that ``--execution adg`` drives it through the lab's own executor.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gvdn_lab.adg import Move
from gvdn_lab.executor import ACTIVE, SUCCEEDED
from gvdn_lab.executor import IDLE as NAV_IDLE
from sim2real.report import MoveRecord
from sim2real.run import DRIVING, IDLE, PAUSED, SENT, Run


class Fleet:
    """The navigators of a run's robots. ``on_start(i, m, record)`` hears robot i's move m released (before
    its goal is sent; the release rule audits it), ``on_done(i, move, record, true_poses)`` hears it done."""

    def __init__(self, run: Run) -> None:
        self.run = run
        self.until = [0.0] * run.n  # SENT: when the goal takes effect (or is re-sent); PAUSED: end of the pause
        self.lost = [False] * run.n
        self.goal: list[tuple[np.ndarray, float] | None] = [None] * run.n  # the goal of each move in progress
        self.on_start: Callable[[int, int, MoveRecord], None] = lambda i, m, rec: None
        self.on_done: Callable[[int, Move, MoveRecord, np.ndarray], None] = lambda i, move, rec, true: None

    def navigators(self) -> dict[str, SimNavigator]:
        """Each robot behind the executor's ``Navigator`` protocol (``sim2real.release.AdgRule``)."""
        return {name: SimNavigator(self, i) for i, name in enumerate(self.run.names)}

    def start_move(self, i: int, goal: tuple[np.ndarray, float] | None = None) -> None:
        """Release robot i's next move: its navigator gets the goal (world x, y and yaw; None: the move's cell,
        as the robot believes it, facing along the move), after latency, or lost and sent again."""
        run = self.run
        self.goal[i] = goal
        m = run.next_move[i]
        move, rec = run.moves[i][m], run.records[(i, m)]
        self.on_start(i, m, rec)
        if run.blocking[i][1] and run.hooks is not None:
            run.hooks.wait(robot=run.names[i], start=run.blocking[i][0], end=run.t, step=move.step,
                           reason="; ".join(rec.waited_for))
        run.blocking[i] = (run.t, [])
        rec.released = run.t
        run.next_move[i] = m + 1
        run.step_of[i] = move.step
        self._send(i)

    def _send(self, i: int) -> None:
        run = self.run
        latency, lost = run.dist.command() if run.dist is not None else (0.0, False)
        run.nav[i] = SENT
        self.lost[i] = lost
        wait = run.dist.ranges.retry_timeout if lost else latency + run.profile.goal_latency
        self.until[i] = run.t + wait

    def dispatch(self, arrived: np.ndarray) -> None:
        """Goals sent take effect after their latency (in the tick they are sent when there is none); a lost
        goal is sent again after the retry timeout."""
        run = self.run
        for i in range(run.n):
            if run.nav[i] != SENT or run.t < self.until[i] - 1e-9:
                continue
            move = run.moves[i][run.next_move[i] - 1]
            rec = run.records[(i, move.index)]
            if self.lost[i]:
                rec.retries += 1
                run.event("WARN", f"{run.names[i]}'s goal {move.dst} was lost; sent again", move.step)
                self._send(i)
                continue
            if self.goal[i] is not None:  # the executor's waypoint (adg)
                xy, yaw = self.goal[i]
            else:
                xy, yaw = run.cells.believed_xy(i, move.dst), math.atan2(-(move.dst[0] - move.src[0]),
                                                                         move.dst[1] - move.src[1])
            run.ctrl.set_target(i, xy, yaw=yaw)
            run.nav[i] = DRIVING
            rec.started = run.t
            arrived[i] = False

    def navigate(self, true: np.ndarray, arrived: np.ndarray) -> bool:
        """After a control tick: a reached goal is followed by the waypoint pause, then the move is done
        (``on_done``); returns whether a move was done."""
        run, progressed = self.run, False
        for i in range(run.n):
            state = run.nav[i]
            if state not in (DRIVING, PAUSED):
                continue
            move = run.moves[i][run.next_move[i] - 1]
            rec = run.records[(i, move.index)]
            if state == DRIVING and arrived[i]:
                rec.reached = run.t
                run.nav[i] = PAUSED
                self.until[i] = run.t + run.profile.waypoint_pause
            if run.nav[i] == PAUSED and run.t >= self.until[i] - 1e-9:
                run.nav[i] = IDLE
                rec.done = run.t
                self.on_done(i, move, rec, true)
                if run.next_move[i] == len(run.moves[i]):
                    goal = self.goal[i]
                    run.ctrl.hold(i, goal[0] if goal is not None else run.cells.believed_xy(i, move.dst))
                progressed = True
        return progressed


class SimNavigator:
    """A MuJoCo robot behind the executor's ``Navigator`` protocol: a goal releases the robot's next move
    of the plan, driven to the goal's own pose (from its map frame, plus the robot's calibration error of
    that cell, as the lab's robot drives a waypoint measured with that error); its status follows the
    move, and its pose is what its localization reports, in its map frame."""

    def __init__(self, fleet: Fleet, robot: int) -> None:
        self.fleet, self.run, self.i = fleet, fleet.run, robot

    def go_to(self, x: float, y: float, yaw: float) -> None:
        run, i = self.run, self.i
        if run.nav[i] != IDLE:  # a goal sent again: the move in flight (the simulation's goals never fail)
            return
        world_yaw = yaw - math.radians(run.layout.frame(run.names[i]).rotation_deg)  # map heading -> world
        dst = run.moves[i][run.next_move[i]].dst
        self.fleet.start_move(i, goal=(run.cells.waypoint_world(i, x, y, dst), world_yaw))

    def status(self) -> str:
        run, i = self.run, self.i
        if run.nav[i] != IDLE:
            return ACTIVE
        m = run.next_move[i]
        return SUCCEEDED if m > 0 and run.records[(i, m - 1)].done is not None else NAV_IDLE

    def cancel(self) -> None:
        run, i = self.run, self.i
        run.nav[i] = IDLE
        run.ctrl.hold(i, run.seen[i, :2].copy())

    def pose(self) -> tuple[float, float, float]:
        run, i = self.run, self.i
        x, y = run.layout.to_map(run.seen[i, :2], run.names[i])
        return float(x), float(y), float(run.seen[i, 2]) + math.radians(run.layout.frame(run.names[i]).rotation_deg)

    def uncertainty(self) -> float:
        return self.run.pose_sigma
