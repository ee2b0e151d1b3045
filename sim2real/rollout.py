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
late moves (period), the makespan, and the crossing order (``gvdn.analysis.crossing_order`` of the
grid's trace and the physical one, where a robot is in the cell whose centre for that robot is
nearest, ``GridLayout.locate``), all of it recorded in a ``sim2real.report.RolloutReport``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES, COLS, GOALS
from gvdn_lab.adg import DependencyGraph, Move, build_graph
from gvdn_lab.budget import BudgetVerdict, ErrorBudget, check_error_budget
from gvdn_lab.executor import ACTIVE, SUCCEEDED, layout_of
from gvdn_lab.executor import IDLE as NAV_IDLE
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from gvdn_lab.grid import start_yaw
from gvdn_lab.layout import GridLayout
from sim2real.controller import PROFILES, ControllerProfile, WaypointController
from sim2real.disturbances import Disturbances, TrialDisturbance
from sim2real.executor import plan_of
from sim2real.judge import build_report, final_checks, stall
from sim2real.lab import Lab, LabConfig
from sim2real.plan import GridPlan, PolicyLike, play_grid
from sim2real.release import DRIVING, IDLE, PAUSED, RULES, SENT, AdgRule
from sim2real.report import (
    Hooks,
    MoveRecord,
    RolloutReport,
    Stall,
    StepRecord,
)
from sim2real.safety import SafetyMonitor, wall_rects

EXECUTIONS = ("barrier", "period", "adg")
MAX_STEP_TIMEOUT = 600.0
"""s: the longest no-progress limit (as long as the longest period), so a stalled run always ends."""
DEFAULT_EXECUTION = "adg"


@dataclass(frozen=True)
class RolloutConfig:
    """Rollout options; times in seconds of simulated time, distances in metres."""

    execution: str | None = None
    """When a robot may start its next move: adg (the dependency graph), barrier (every grid step
    together) or period (a clock; needs --step-period). None: period with --step-period, else adg."""
    step_period: float | None = None
    """The period of --execution period: seconds per grid step."""
    step_timeout: float = 120.0
    """A run in which nothing progresses (no move starts or ends) for this many seconds is stalled."""
    controller: str = "create3"
    """create3: rotate-then-go at the Create 3 limits; tb4-nav2: TurtleBot4's nav2 limits, final heading
    and waypoint pause, with the goal tolerance the error budget needs (0.05 m)."""
    min_clearance: float = DEFAULT_MIN_CLEARANCE
    """Shell-to-shell and shell-to-wall distance (m) below which a run is unsafe, and the margin by
    which a robot must be clear of a cell before another enters it."""
    disturbances: Disturbances = field(default_factory=Disturbances)
    """What disturbs the robots (``sim2real.disturbances``)."""
    control_rate: float = 20.0
    """Controller rate in Hz (nav2's default is 20 Hz)."""
    record_rate: float = 30.0
    """Physics samples per simulated second written to the recording."""
    timestep: float = 0.01
    """MuJoCo's physics step."""
    seed: int = 0
    """Seed of the start-pose jitter and of the disturbances' draw."""
    start_jitter: float = 0.02
    """Start-pose jitter (m)."""
    yaw_jitter: float = 0.05
    """Start-heading jitter (rad)."""
    contact_watch: float = 0.06
    """Below this clearance contacts are checked after every physics step."""
    settle_time: float = 0.2
    """Seconds the robots settle before the run starts."""
    max_time: float | None = None
    """The run's time limit (None: 30 s, or the period if longer, per grid step, plus the start delays
    and a minute)."""
    goal_tolerance: float | None = None
    """m: how close to a cell's centre the navigator counts a goal reached (None: the controller's)."""
    ignore_error_budget: bool = False
    """Run even when the error budget (``gvdn_lab.budget``) says robots side by side cannot be kept apart
    (research: every robot-robot contact is then attributed in the report)."""

    def __post_init__(self) -> None:
        if self.execution is None:
            object.__setattr__(self, "execution", "period" if self.step_period is not None else DEFAULT_EXECUTION)
        if self.execution not in EXECUTIONS:
            raise GvdnError(f"--execution must be one of {', '.join(EXECUTIONS)}, got {self.execution!r}")
        if self.execution == "period" and self.step_period is None:
            raise GvdnError("--execution period needs --step-period S (the seconds per grid step)")
        if self.execution != "period" and self.step_period is not None:
            raise GvdnError(f"--step-period is the period of --execution period, not of {self.execution}")
        if self.step_period is not None and not (math.isfinite(self.step_period) and 0.1 <= self.step_period <= 600):
            raise GvdnError(f"--step-period must be 0.1-600 s, got {self.step_period}")
        if not (math.isfinite(self.step_timeout) and 0 < self.step_timeout <= MAX_STEP_TIMEOUT):
            raise GvdnError(f"--step-timeout must be in (0, {MAX_STEP_TIMEOUT:g}] s, got {self.step_timeout:.6g}")
        if self.controller not in PROFILES:
            raise GvdnError(f"--controller must be one of {', '.join(PROFILES)}, got {self.controller!r}")
        if not (math.isfinite(self.min_clearance) and 0 <= self.min_clearance < 0.5):
            raise GvdnError(f"--min-clearance must be in [0, 0.5) m, got {self.min_clearance}")
        if not 1 <= self.control_rate <= 1 / self.timestep:
            raise GvdnError(f"control rate must be 1-{1 / self.timestep:g} Hz, got {self.control_rate}")
        if not 0 < self.record_rate <= 1 / self.timestep:  # also refuses nan
            raise GvdnError(f"--record-rate must be in (0, {1 / self.timestep:g}] Hz (one sample per physics step "
                            f"at most), got {self.record_rate}")
        if self.seed < 0:
            raise GvdnError(f"--seed must be >= 0, got {self.seed}")
        if self.goal_tolerance is not None and not (math.isfinite(self.goal_tolerance)
                                                    and 0.005 <= self.goal_tolerance <= 0.4):
            raise GvdnError(f"--goal-tolerance must be 0.005-0.4 m, got {self.goal_tolerance}")

    @property
    def substeps(self) -> int:
        """MuJoCo steps per control tick."""
        return max(1, round(1 / (self.control_rate * self.timestep)))

    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per control tick (``substeps * timestep``)."""
        return self.substeps * self.timestep

    @property
    def profile(self) -> ControllerProfile:
        """The controller profile (``sim2real.controller.PROFILES``), with ``goal_tolerance`` when given."""
        profile = PROFILES[self.controller]
        if self.goal_tolerance is None:
            return profile
        waypoint = replace(profile.waypoint, position_tolerance=self.goal_tolerance,
                           reengage_distance=max(profile.waypoint.reengage_distance, self.goal_tolerance + 0.05))
        return replace(profile, waypoint=waypoint)

    @property
    def label(self) -> str:
        """``adg``, ``barrier`` or ``period:4``."""
        return f"period:{self.step_period:g}" if self.execution == "period" else str(self.execution)


def check_passable(layout: GridLayout, *, radius: float, min_clearance: float) -> None:
    """Refuse cells in which a robot centred in the corridor is closer than ``min_clearance`` to its walls."""
    need = 2 * (radius + min_clearance)
    if layout.cell_size < need - 1e-9:
        raise GvdnError(f"cell size {layout.cell_size:g} m is too small: a {2 * radius:.3f} m robot needs "
                        f"{need:.3f} m cells to pass the corridor with {min_clearance:g} m clearance")


def error_budget(graph: DependencyGraph, starts: np.ndarray, *, config: RolloutConfig, layout: GridLayout,
                 radius: float) -> BudgetVerdict:
    """The error budget of a plan under ``config`` in ``layout`` (each robot's cell centres): its controller's
    goal tolerance and tracking, and the disturbances' localization and calibration error (``gvdn_lab.budget``)."""
    profile, d = config.profile, config.disturbances
    return check_error_budget(graph, starts, ErrorBudget(
        cell_size=layout.cell_size, goal_tolerance=profile.waypoint.position_tolerance, tracking=profile.tracking,
        sigma=math.hypot(d.loc_bias, d.loc_noise, d.calibration_error), radius=radius, margin=config.min_clearance,
        tolerance_name=profile.tolerance_name),
        centre=lambda i, cell: layout.cell_to_world(*cell, robot=AGENT_NAMES[i]))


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
    run.run()
    report = build_report(run, graph=graph, policy_label=policy_label, wall_start=wall_start)
    report.config = _config_dict(config, layout, env_kwargs)
    if progress is not None:
        for step in report.steps:
            progress(step.step, step)
    return report




class _SimNavigator:
    """A MuJoCo robot behind the executor's ``Navigator`` protocol: a goal releases the robot's next move
    of the plan, driven to the goal's own pose (from its map frame, plus the robot's calibration error of
    that cell, as the lab's robot drives a waypoint measured with that error); its status follows the
    move, and its pose is what its localization reports, in its map frame."""

    def __init__(self, run: _Execution, robot: int) -> None:
        self.run, self.i = run, robot

    def go_to(self, x: float, y: float, yaw: float) -> None:
        run, i = self.run, self.i
        if run.nav[i] != IDLE:  # a goal sent again: the move in flight (the simulation's goals never fail)
            return
        world_yaw = yaw - math.radians(run.layout.frame(run.names[i]).rotation_deg)  # map heading -> world
        run._start_move(i, goal=(run.waypoint_world(i, x, y, run.moves[i][run.next_move[i]].dst), world_yaw))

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


class _Execution:
    """The physics side of one rollout: the lab, the controller, each robot's navigator and
    the release rule of the execution mode, ticking at the control rate until every move is done,
    nothing progresses for ``step_timeout`` (a stall) or ``max_time`` passes."""

    def __init__(self, *, plan: GridPlan, graph: DependencyGraph, config: RolloutConfig, layout: GridLayout,
                 hooks: Hooks | None, lab: Lab | None, schedule: Mapping[str, Any] | None = None) -> None:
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
        rule = RULES[str(config.execution)]
        self.budget: BudgetVerdict | None = None
        if rule.budgeted:
            self.budget = error_budget(graph, plan.trace[0], config=config, layout=layout, radius=self.radius)
            if not self.budget.ok and not config.ignore_error_budget:
                raise GvdnError(f"{self.budget.describe()} (--ignore-error-budget runs it anyway)")
        self.ctrl = WaypointController(n_robots=n, limits=self.profile.limits, config=self.profile.waypoint)
        self.safety = SafetyMonitor(n=n, radius=self.radius, rects=wall_rects(lab.model),
                                    min_clearance=config.min_clearance)
        cells, _ = layout.cell_centres()
        self.cell_index = {cell: k for k, cell in enumerate(cells)}
        self.cell_ids = np.array([r * COLS + c for r, c in cells])
        self.centres = np.stack([layout.cell_centres(name)[1] for name in self.names])  # (n, C, 2) true cells
        d = config.disturbances
        self.dist: TrialDisturbance | None = None if d.is_zero else d.draw(
            n_robots=n, n_cells=len(cells), seed=[config.seed, 7919])
        # Where each robot believes each cell is: its calibrated centre plus the calibration error.
        self.believed = self.centres + (self.dist.calibration_offset if self.dist is not None else 0.0)
        self.moves = [list(ms) for ms in graph.moves]
        self.records = {(m.robot, m.index): MoveRecord(robot=self.names[m.robot], index=m.index, step=m.step,
                                                        src=list(m.src), dst=list(m.dst))
                        for ms in graph.moves for m in ms}
        self.next_move = [0] * n  # index of each robot's next move to release
        self.nav = [IDLE] * n
        self.nav_until = [0.0] * n  # SENT: when the goal takes effect (or is re-sent); PAUSED: end of the pause
        self.nav_lost = [False] * n
        self.goal: list[tuple[np.ndarray, float] | None] = [None] * n  # the goal of each robot's move in progress
        self.step_of = [0] * n  # each robot's grid step: that of its latest released move
        self.t = 0.0
        self.next_sample = 0.0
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
        poses = np.array([[*self.believed_xy(i, starts[i]), start_yaw(i)] for i in range(n)])
        poses[:, :2] += rng.uniform(-config.start_jitter, config.start_jitter, (n, 2))
        poses[:, 2] += rng.uniform(-config.yaw_jitter, config.yaw_jitter, n)
        lab.reset(poses)  # the floor as compiled; then this run's disturbances
        if self.dist is not None:
            self.ctrl.speed_scale = self.dist.speed_factor.copy()
            if d.friction_loss:
                lab.set_floor_friction(self.dist.friction_factor)
        for i in range(n):
            self.ctrl.hold(i, self.believed_xy(i, starts[i]))
        lab.set_wheel_speeds(np.zeros(n), np.zeros(n))
        lab.step(max(1, round(config.settle_time / config.timestep)))
        self.physics_trace.append(self.cells_of(lab.poses()[:, :2]))
        self.seen = lab.poses()
        # 1-sigma of each robot's reported position along any direction: the disturbance model's stationary bias
        # and its white noise (what a lab's localization covariance says there).
        self.pose_sigma = math.hypot(d.loc_bias, d.loc_noise)
        self.cell_sigma = math.hypot(self.pose_sigma, d.calibration_error)  # with the map's calibration error
        self.rule = AdgRule(self, schedule) if rule is AdgRule else rule(self)
        steps = max(plan.n_steps, 1)
        per_step = max(30.0, config.step_period or 0.0)
        self.max_time = (config.max_time if config.max_time is not None
                         else per_step * steps + float(self.start_delay.max(initial=0.0)) + config.step_timeout + 60.0)

    def navigators(self) -> dict[str, _SimNavigator]:
        """Each robot behind the executor's ``Navigator`` protocol (``sim2real.release.AdgRule``)."""
        return {name: _SimNavigator(self, i) for i, name in enumerate(self.names)}

    # --- geometry -----------------------------------------------------------------------------------
    def believed_xy(self, i: int, cell: tuple[int, int]) -> np.ndarray:
        """(2,) where robot ``i`` is sent to stand in ``cell``: its measured centre (with calibration error)."""
        return self.believed[i, self.cell_index[cell]]

    def waypoint_world(self, i: int, x: float, y: float, cell: Any) -> np.ndarray:
        """(2,) where robot ``i`` drives for a map-frame goal (x, y) into ``cell``: the world point, moved by the
        robot's calibration error of that cell (what its measured centre is off by)."""
        k = self.cell_index[(int(cell[0]), int(cell[1]))]
        world = np.asarray(self.layout.from_map(np.array([x, y], dtype=float), self.names[i]))
        return world + (self.believed[i, k] - self.centres[i, k])

    def true_xy(self, i: int, cell: tuple[int, int]) -> np.ndarray:
        """(2,) the cell's centre for robot ``i`` as the layout declares it (where divergence is judged)."""
        return self.centres[i, self.cell_index[cell]]

    def cells_of(self, xy: np.ndarray) -> np.ndarray:
        """(n,) cell index (row * 7 + col) each robot is in (``GridLayout.locate``, vectorised); xy (n, 2)."""
        d = ((self.centres - xy[:, None, :]) ** 2).sum(axis=-1)  # (n, C)
        return self.cell_ids[d.argmin(axis=1)]

    def _event(self, level: str, text: str, step: int | None = None) -> None:
        if self.hooks is not None:
            k = max(self.step_of) if step is None else step
            self.hooks.event(t=self.t, step=k, level=level, text=f"{self.t:7.2f} s: {text}")

    # --- the loop -----------------------------------------------------------------------------------
    def run(self) -> None:
        cfg, ctrl, lab = self.config, self.ctrl, self.lab
        if self.budget is not None and not self.budget.ok:
            self._event("WARN", f"{self.budget.describe()}; run anyway (--ignore-error-budget)")
        dt = cfg.control_dt
        while True:
            true = lab.poses()
            seen = self.dist.observe(true, dt) if self.dist is not None else true
            vel = lab.velocities(true[:, 2])
            arrived = ctrl.arrived(seen, vel)
            progressed = self._navigate(seen, true, arrived)
            progressed |= self.rule.release(seen, arrived)
            self._dispatch(arrived)
            if progressed or self.rule.waiting_for_a_clock():
                self.last_progress = self.t
            self._track(true[:, :2])
            closest, new = self.safety.check(t=self.t, xy=true[:, :2], steps=self.step_of)
            for iv in new:
                self._event("ERROR", f"clearance {iv.kind} below {cfg.min_clearance:g} m: {' & '.join(iv.who)} "
                                     f"({iv.value:.3f} m)")
            if self._finished(arrived):
                break
            if self.t - self.last_progress >= cfg.step_timeout - 1e-9:
                stall(self, f"nothing progressed for {cfg.step_timeout:g} s")
                break
            if self.t >= self.max_time - 1e-9:
                stall(self, f"the time limit of {self.max_time:g} s was reached")
                break
            v, w = ctrl.update(seen, dt, odometry=true)
            lab.set_wheel_speeds(*ctrl.wheel_speeds(v, w))
            self._advance(near=closest < cfg.contact_watch)
        final_checks(self)

    def _finished(self, arrived: np.ndarray) -> bool:
        """Every move done (each was reached and settled), and every robot still."""
        all_done = all(self.next_move[i] == len(self.moves[i]) and self.nav[i] == IDLE for i in range(self.n))
        return all_done and bool(arrived.all()) and self.t > 0

    def _navigate(self, seen: np.ndarray, true: np.ndarray, arrived: np.ndarray) -> bool:
        """Each robot's navigator after a control tick: a reached goal is followed by the waypoint
        pause, then the move is done; returns whether a move was done."""
        progressed = False
        for i in range(self.n):
            state = self.nav[i]
            if state not in (DRIVING, PAUSED):
                continue
            move = self.moves[i][self.next_move[i] - 1]
            rec = self.records[(i, move.index)]
            if state == DRIVING and arrived[i]:
                rec.reached = self.t
                self.nav[i] = PAUSED
                self.nav_until[i] = self.t + self.profile.waypoint_pause
            if self.nav[i] == PAUSED and self.t >= self.nav_until[i] - 1e-9:
                self._complete(i, move, rec, true)
                progressed = True
        return progressed

    def _dispatch(self, arrived: np.ndarray) -> None:
        """Goals sent to the navigators take effect after their latency (in the tick they are sent when
        there is none); a lost goal is sent again after the retry timeout."""
        for i in range(self.n):
            if self.nav[i] != SENT or self.t < self.nav_until[i] - 1e-9:
                continue
            move = self.moves[i][self.next_move[i] - 1]
            rec = self.records[(i, move.index)]
            if self.nav_lost[i]:
                rec.retries += 1
                self._event("WARN", f"{self.names[i]}'s goal {move.dst} was lost; sent again", move.step)
                self._send(i, rec)
                continue
            if self.goal[i] is not None:  # the executor's waypoint (adg)
                xy, yaw = self.goal[i]
            else:
                xy, yaw = self.believed_xy(i, move.dst), math.atan2(-(move.dst[0] - move.src[0]),
                                                                    move.dst[1] - move.src[1])
            self.ctrl.set_target(i, xy, yaw=yaw)
            self.nav[i] = DRIVING
            rec.started = self.t
            arrived[i] = False

    def _send(self, i: int, rec: MoveRecord) -> None:
        latency, lost = self.dist.command() if self.dist is not None else (0.0, False)
        self.nav[i] = SENT
        self.nav_lost[i] = lost
        wait = self.dist.ranges.retry_timeout if lost else latency + self.profile.goal_latency
        self.nav_until[i] = self.t + wait

    def _complete(self, i: int, move: Move, rec: MoveRecord, true: np.ndarray) -> None:
        name = self.names[i]
        self.nav[i] = IDLE
        rec.done = self.t
        cell = int(self.cells_of(true[:, :2])[i])
        rec.in_cell = cell == move.dst[0] * COLS + move.dst[1]
        rec.end_xy = [round(float(v), 4) for v in true[i, :2]]
        if not rec.in_cell:
            off = float(np.hypot(*(true[i, :2] - self.true_xy(i, move.dst))))
            self.divergence.append({"robot": name, "step": move.step, "reason": f"ended its move off {move.dst}",
                                    "distance": off, "time": self.t})
            self._event("ERROR", f"divergence: {name} ended its move {off:.3f} m from {move.dst}, "
                                 f"in cell {divmod(cell, COLS)}", move.step)
        late = self.rule.late_by(move)
        if late is not None:
            rec.late_by = late
            self._event("WARN", f"{name} late: move of step {move.step} done {rec.late_by:.2f} s after its slot",
                        move.step)
        if tuple(move.dst) == GOALS[i] and rec.in_cell:
            self.arrival_time[name] = self.t
            self.physics_arrival[name] = self.rule.arrival_step(move)
            self._event("INFO", f"{name} arrived at its goal {move.dst}", move.step)
        if self.next_move[i] == len(self.moves[i]):
            self.ctrl.hold(i, self.goal[i][0] if self.goal[i] is not None else self.believed_xy(i, move.dst))

    def _start_move(self, i: int, goal: tuple[np.ndarray, float] | None = None) -> None:
        """Release robot i's next move: its navigator gets the goal (world x, y and yaw; None: the move's cell,
        as the robot believes it, facing along the move), after latency, or lost and sent again."""
        self.goal[i] = goal
        m = self.next_move[i]
        move, rec = self.moves[i][m], self.records[(i, m)]
        self.rule.on_start(i, m, rec)
        if self.blocking[i][1] and self.hooks is not None:
            self.hooks.wait(robot=self.names[i], start=self.blocking[i][0], end=self.t, step=move.step,
                            reason="; ".join(rec.waited_for))
        self.blocking[i] = (self.t, [])
        rec.released = self.t
        self.next_move[i] = m + 1
        self.step_of[i] = move.step
        self._send(i, rec)

    def _track(self, xy: np.ndarray) -> None:
        cells = self.cells_of(xy)
        if not np.array_equal(cells, self.physics_trace[-1]):
            self.physics_trace.append(cells)

    def _advance(self, *, near: bool) -> None:
        """One control tick of physics, stopping at each recording sample and, when a shell is close to
        another or to a wall, after every physics step to look for contacts."""
        cfg, lab = self.config, self.lab
        done = 0
        while done < cfg.substeps:
            chunk = cfg.substeps - done
            if self.hooks is not None:
                due = math.ceil((self.next_sample - self.t) / cfg.timestep - 1e-9) - done
                chunk = min(chunk, max(due, 0))
            for k in range(chunk if near else 1 if chunk else 0):  # one physics step at a time when near
                lab.step(1 if near else chunk)
                self._contacts(self.t + (done + (k + 1 if near else chunk)) * cfg.timestep)
            done += chunk
            if self.hooks is not None and self.t + done * cfg.timestep >= self.next_sample - 1e-9:
                self.hooks.sample(t=self.t + done * cfg.timestep, step=max(self.step_of), **lab.robot_state())
                self.next_sample += 1.0 / cfg.record_rate
        self.t += cfg.control_dt
        self.safety.tick(self.t)

    def _contacts(self, t: float) -> None:
        found = self.lab.contacts()
        if not found:
            return
        for iv in self.safety.note_contacts(t=t, found=found, steps=self.step_of):
            self._event("ERROR", f"contact {iv.kind}: {' & '.join(iv.who)} at {iv.position[:2]}")
            if self.hooks is not None:
                self.hooks.contact(t=t, step=max(self.step_of), position=np.array(iv.position))
