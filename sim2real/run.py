"""One physics rollout's world and bookkeeping, shared by the parts that execute and judge it: the lab, the
controller and the safety monitor, each robot's moves and their records, its navigator's state, the clock.

``sim2real.navigation`` drives the robots' goals, ``sim2real.release`` decides when each move may start,
``sim2real.judge`` gives the verdict; ``sim2real.rollout`` builds a ``Run`` and ticks it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES
from gvdn_lab.adg import DependencyGraph
from gvdn_lab.budget import BudgetVerdict
from gvdn_lab.grid import start_yaw
from gvdn_lab.layout import GridLayout
from sim2real.cells import CellMap
from sim2real.controller import WaypointController
from sim2real.disturbances import TrialDisturbance
from sim2real.lab import Lab, LabConfig
from sim2real.plan import GridPlan
from sim2real.report import Hooks, MoveRecord, Stall
from sim2real.rollout_config import RolloutConfig, check_passable, error_budget, error_model
from sim2real.safety import SafetyMonitor, wall_rects

IDLE, SENT, DRIVING, PAUSED = range(4)
"""A simulated robot's navigator: no goal; a goal sent (latency, or lost); driving to it; its waypoint pause."""


class Run:
    """The lab reset to the plan's start cells (jittered) under this trial's disturbances, after the corridor
    and, for a rule that executes the dependency graph (``budgeted``), the error budget were checked."""

    def __init__(self, *, plan: GridPlan, graph: DependencyGraph, config: RolloutConfig, layout: GridLayout,
                 hooks: Hooks | None, lab: Lab | None, budgeted: bool) -> None:
        n = plan.trace.shape[1]
        self.plan, self.graph, self.config, self.layout, self.hooks, self.n = plan, graph, config, layout, hooks, n
        self.names = AGENT_NAMES[:n]
        self.profile = config.profile
        if lab is None:
            lab = Lab(LabConfig(n_robots=n, cell_size=layout.cell_size, origin=layout.origin,
                                timestep=config.timestep))
        elif lab.config.n_robots != n or lab.config.cell_size != layout.cell_size:
            raise GvdnError("the lab to reuse was built for another team or cell size")
        self.lab = lab
        self.radius = lab.hull_radius
        check_passable(layout, radius=self.radius, min_clearance=config.min_clearance)
        self.budget: BudgetVerdict | None = None
        if budgeted:
            self.budget = error_budget(graph, plan.trace[0], config=config, layout=layout, radius=self.radius)
            if not self.budget.ok and not config.ignore_error_budget:
                raise GvdnError(f"{self.budget.describe()} (--ignore-error-budget runs it anyway)")
        self.ctrl = WaypointController(n_robots=n, limits=self.profile.limits, config=self.profile.waypoint)
        self.safety = SafetyMonitor(n=n, radius=self.radius, rects=wall_rects(lab.model),
                                    min_clearance=config.min_clearance)
        d = config.disturbances
        self.dist: TrialDisturbance | None = None if d.is_zero else d.draw(
            n_robots=n, n_cells=len(layout.cell_centres()[0]), seed=[config.seed, 7919])
        self.cells = CellMap(layout, n, self.dist.calibration_offset if self.dist is not None else None)
        self.moves = [list(ms) for ms in graph.moves]
        self.records = {(m.robot, m.index): MoveRecord(robot=self.names[m.robot], index=m.index, step=m.step,
                                                        src=list(m.src), dst=list(m.dst))
                        for ms in graph.moves for m in ms}
        self.next_move = [0] * n  # index of each robot's next move to release
        self.nav = [IDLE] * n  # each robot's navigator state (sim2real.navigation)
        self.step_of = [0] * n  # each robot's grid step: that of its latest released move
        self.t = 0.0
        self.last_progress = 0.0
        self.stall: Stall | None = None
        self.divergence: list[dict[str, Any]] = []
        self.physics_trace: list[np.ndarray] = []
        self.arrival_time: dict[str, float | None] = dict.fromkeys(self.names)
        self.physics_arrival: dict[str, int | None] = dict.fromkeys(self.names)
        self.blocking: list[tuple[float, list[str]]] = [(0.0, [])] * n  # since when and for what each robot waits
        self.start_delay = self.dist.start_delay if self.dist is not None else np.zeros(n)
        rng = np.random.default_rng(config.seed)
        starts = [tuple(map(int, c)) for c in plan.trace[0]]
        poses = np.array([[*self.cells.believed_xy(i, starts[i]), start_yaw(i)] for i in range(n)])
        poses[:, :2] += rng.uniform(-config.start_jitter, config.start_jitter, (n, 2))
        poses[:, 2] += rng.uniform(-config.yaw_jitter, config.yaw_jitter, n)
        lab.reset(poses)  # the floor as compiled; then this run's disturbances
        if self.dist is not None:
            self.ctrl.speed_scale = self.dist.speed_factor.copy()
            if d.friction_loss:
                lab.set_floor_friction(self.dist.friction_factor)
        for i in range(n):
            self.ctrl.hold(i, self.cells.believed_xy(i, starts[i]))
        lab.set_wheel_speeds(np.zeros(n), np.zeros(n))
        lab.step(max(1, round(config.settle_time / config.timestep)))
        self.physics_trace.append(self.cells.cells_of(lab.poses()[:, :2]))
        self.seen = lab.poses()
        """(n, 3) the poses the robots reported at the latest tick (what the executor sees)."""
        self.errors = error_model(config)
        """The run's error model (``gvdn_lab.error_model``), as the budget and the release rule use it."""
        # 1-sigma of each robot's reported position along any direction: the disturbance model's stationary bias
        # and its white noise (what a lab's localization covariance says there); with the map's calibration error
        self.pose_sigma, self.cell_sigma = self.errors.reported_sigma, self.errors.sigma
        steps = max(plan.n_steps, 1)
        per_step = max(30.0, config.step_period or 0.0)
        self.max_time = (config.max_time if config.max_time is not None
                         else per_step * steps + float(self.start_delay.max(initial=0.0)) + config.step_timeout + 60.0)

    def event(self, level: str, text: str, step: int | None = None) -> None:
        """A line for the recording's event log, stamped with the run's time (and grid step)."""
        if self.hooks is not None:
            k = max(self.step_of) if step is None else step
            self.hooks.event(t=self.t, step=k, level=level, text=f"{self.t:7.2f} s: {text}")
