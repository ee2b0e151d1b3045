"""Run a grid policy through the physics: the grid decides the plan, the robots execute it and are judged.

The policy is played in ``gvdn.Switch`` (the grid is the source of truth, and the game is
deterministic), which gives every robot's cell sequence. The robots then drive it in the MuJoCo
lab, each through its own navigator (goal latency, lost goals sent again, a waypoint pause), under
the release rule of the execution mode (``sim2real.release``: ``adg``, the Action Dependency Graph
through the lab's own executor; ``barrier``; ``period``), after the plan's error budget
(``gvdn_lab.budget``) has been checked.

Judged on the true poses (``sim2real.safety``, ``sim2real.judge``): contact intervals, clearance
violations below ``min_clearance``, every release audited, a stall when nothing progresses for
``step_timeout`` s (who waits for whom since when), moves that end off their grid cell (divergence),
late moves (period), the makespan, and the crossing order (``gvdn_lab.crossing.crossing_order`` of the
grid's trace and the physical one, where a robot is in the cell whose centre for that robot is
nearest, ``GridLayout.locate``), all of it recorded in a ``sim2real.report.RolloutReport``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from typing import Any

import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import COLS, GOALS
from gvdn_lab.adg import DependencyGraph, Move, build_graph
from gvdn_lab.executor import layout_of
from gvdn_lab.layout import GridLayout
from sim2real.executor import plan_of
from sim2real.judge import build_report, final_checks, stall
from sim2real.lab import Lab
from sim2real.navigation import Fleet
from sim2real.plan import GridPlan, PolicyLike, play_grid
from sim2real.release import RULES
from sim2real.report import Hooks, MoveRecord, RolloutReport, StepRecord
from sim2real.rollout_config import (  # noqa: F401 (the rollout's public names)
    DEFAULT_EXECUTION,
    EXECUTIONS,
    MAX_STEP_TIMEOUT,
    RolloutConfig,
    check_passable,
    error_budget,
)
from sim2real.run import IDLE, Run


def _config_dict(config: RolloutConfig, layout: GridLayout, env_kwargs: Mapping | None) -> dict[str, Any]:
    return {**asdict(config), "execution": config.execution, "layout": layout.to_dict(),
            "env": None if env_kwargs is None else dict(env_kwargs)}


def run_rollout(
    *,
    policy: PolicyLike,
    config: RolloutConfig | None = None,
    layout: GridLayout | None = None,
    hooks: Hooks | None = None,
    graph: str = "",
    policy_label: str = "",
    progress: Callable[[int, StepRecord], None] | None = None,
    lab: Lab | None = None,
) -> RolloutReport:
    """Play ``policy`` on the grid, execute its plan in the physics, and judge it.

    ``lab``: a compiled ``Lab`` to reuse (sweeps); it is reset, and must have this layout's size.
    """
    config = config or RolloutConfig()
    layout = layout or GridLayout()
    wall_start = time.perf_counter()
    plan = play_grid(policy, seed=config.seed)
    return _execute(plan, config=config, layout=layout, hooks=hooks, lab=lab, schedule=None, graph=graph,
                    policy_label=policy_label, env_kwargs=policy.env_kwargs, progress=progress,
                    wall_start=wall_start)


def run_schedule(
    *,
    schedule: Mapping[str, Any],
    config: RolloutConfig | None = None,
    hooks: Hooks | None = None,
    lab: Lab | None = None,
    progress: Callable[[int, StepRecord], None] | None = None,
) -> RolloutReport:
    """Execute an exported schedule (``export-schedule``) with the MuJoCo robots: the same executor
    (``gvdn_lab.executor``) and checks as ``run_rollout`` in adg mode, on the schedule's own plan and layout."""
    config = config or RolloutConfig()
    if config.execution != "adg":
        raise GvdnError(f"a schedule is executed by its dependency graph (adg), not by {config.execution}")
    wall_start = time.perf_counter()
    layout = layout_of(schedule)
    return _execute(plan_of(schedule), config=config, layout=layout, hooks=hooks, lab=lab, schedule=schedule,
                    graph=str(schedule.get("graph", "")), policy_label=str(schedule["policy"]["label"]),
                    env_kwargs=None, progress=progress, wall_start=wall_start)


def _execute(plan: GridPlan, *, config: RolloutConfig, layout: GridLayout, hooks: Hooks | None, lab: Lab | None,
             schedule: Mapping[str, Any] | None, graph: str, policy_label: str, env_kwargs: Mapping | None,
             progress: Callable[[int, StepRecord], None] | None, wall_start: float) -> RolloutReport:
    """Execute a grid plan in the physics and judge it: the body of ``run_rollout`` and ``run_schedule``."""
    run = _Execution(plan=plan, graph=build_graph(plan.trace), config=config, layout=layout, hooks=hooks, lab=lab,
                     schedule=schedule)
    run.execute()
    report = build_report(run.run, run.rule, graph=graph, policy_label=policy_label, wall_start=wall_start)
    report.config = _config_dict(config, layout, env_kwargs)
    if progress is not None:
        for step in report.steps:
            progress(step.step, step)
    return report




class _Execution:
    """The physics side of one rollout: a ``Run`` (the lab reset, the robots' records), its navigators and the
    release rule of the execution mode, ticking at the control rate until every move is done, nothing
    progresses for ``step_timeout`` (a stall) or ``max_time`` passes."""

    def __init__(self, *, plan: GridPlan, graph: DependencyGraph, config: RolloutConfig, layout: GridLayout,
                 hooks: Hooks | None, lab: Lab | None, schedule: Mapping[str, Any] | None = None) -> None:
        rule = RULES[str(config.execution)]
        self.run = run = Run(plan=plan, graph=graph, config=config, layout=layout, hooks=hooks, lab=lab,
                             budgeted=rule.budgeted)
        self.fleet = Fleet(run)
        self.rule = rule(run, self.fleet, schedule)
        self.fleet.on_start, self.fleet.on_done = self.rule.on_start, self._complete
        self.next_sample = 0.0

    def execute(self) -> None:
        """Tick until the run ends, then check where every robot stands."""
        run, cfg = self.run, self.run.config
        ctrl, lab = run.ctrl, run.lab
        if run.budget is not None and not run.budget.ok:
            run.event("WARN", f"{run.budget.describe()}; run anyway (--ignore-error-budget)")
        dt = cfg.control_dt
        while True:
            true = lab.poses()
            seen = run.dist.observe(true, dt) if run.dist is not None else true
            vel = lab.velocities(true[:, 2])
            arrived = ctrl.arrived(seen, vel)
            progressed = self.fleet.navigate(true, arrived)
            progressed |= self.rule.release(seen, arrived)
            self.fleet.dispatch(arrived)
            if progressed or self.rule.waiting_for_a_clock():
                run.last_progress = run.t
            self._track(true[:, :2])
            closest, new = run.safety.check(t=run.t, xy=true[:, :2], steps=run.step_of)
            for iv in new:
                run.event("ERROR", f"clearance {iv.kind} below {cfg.min_clearance:g} m: {' & '.join(iv.who)} "
                                   f"({iv.value:.3f} m)")
            if self._finished(arrived):
                break
            if run.t - run.last_progress >= cfg.step_timeout - 1e-9:
                stall(run, self.rule, f"nothing progressed for {cfg.step_timeout:g} s")
                break
            if run.t >= run.max_time - 1e-9:
                stall(run, self.rule, f"the time limit of {run.max_time:g} s was reached")
                break
            v, w = ctrl.update(seen, dt, odometry=true)
            lab.set_wheel_speeds(*ctrl.wheel_speeds(v, w))
            self._advance(near=closest < cfg.contact_watch)
        final_checks(run)

    def _finished(self, arrived: np.ndarray) -> bool:
        """Every move done (each was reached and settled), and every robot still."""
        run = self.run
        all_done = all(run.next_move[i] == len(run.moves[i]) and run.nav[i] == IDLE for i in range(run.n))
        return all_done and bool(arrived.all()) and run.t > 0

    def _complete(self, i: int, move: Move, rec: MoveRecord, true: np.ndarray) -> None:
        """Robot i's move is done: where it ended (its cell, or a divergence), whether late, whether it arrived."""
        run = self.run
        name = run.names[i]
        cell = int(run.cells.cells_of(true[:, :2])[i])
        rec.in_cell = cell == move.dst[0] * COLS + move.dst[1]
        rec.end_xy = [round(float(v), 4) for v in true[i, :2]]
        if not rec.in_cell:
            off = float(np.hypot(*(true[i, :2] - run.cells.true_xy(i, move.dst))))
            run.divergence.append({"robot": name, "step": move.step, "reason": f"ended its move off {move.dst}",
                                   "distance": off, "time": run.t})
            run.event("ERROR", f"divergence: {name} ended its move {off:.3f} m from {move.dst}, "
                               f"in cell {divmod(cell, COLS)}", move.step)
        late = self.rule.late_by(move)
        if late is not None:
            rec.late_by = late
            run.event("WARN", f"{name} late: move of step {move.step} done {rec.late_by:.2f} s after its slot",
                      move.step)
        if tuple(move.dst) == GOALS[i] and rec.in_cell:
            run.arrival_time[name] = run.t
            run.physics_arrival[name] = self.rule.arrival_step(move)
            run.event("INFO", f"{name} arrived at its goal {move.dst}", move.step)

    def _track(self, xy: np.ndarray) -> None:
        run = self.run
        cells = run.cells.cells_of(xy)
        if not np.array_equal(cells, run.physics_trace[-1]):
            run.physics_trace.append(cells)

    def _advance(self, *, near: bool) -> None:
        """One control tick of physics, stopping at each recording sample and, when a shell is close to
        another or to a wall, after every physics step to look for contacts."""
        run = self.run
        cfg, lab, hooks = run.config, run.lab, run.hooks
        done = 0
        while done < cfg.substeps:
            chunk = cfg.substeps - done
            if hooks is not None:
                due = math.ceil((self.next_sample - run.t) / cfg.timestep - 1e-9) - done
                chunk = min(chunk, max(due, 0))
            for k in range(chunk if near else 1 if chunk else 0):  # one physics step at a time when near
                lab.step(1 if near else chunk)
                self._contacts(run.t + (done + (k + 1 if near else chunk)) * cfg.timestep)
            done += chunk
            if hooks is not None and run.t + done * cfg.timestep >= self.next_sample - 1e-9:
                hooks.sample(t=run.t + done * cfg.timestep, step=max(run.step_of), **lab.robot_state())
                self.next_sample += 1.0 / cfg.record_rate
        run.t += cfg.control_dt
        run.safety.tick(run.t)

    def _contacts(self, t: float) -> None:
        run = self.run
        found = run.lab.contacts()
        if not found:
            return
        for iv in run.safety.note_contacts(t=t, found=found, steps=run.step_of):
            run.event("ERROR", f"contact {iv.kind}: {' & '.join(iv.who)} at {iv.position[:2]}")
            if run.hooks is not None:
                run.hooks.contact(t=t, step=max(run.step_of), position=np.array(iv.position))
