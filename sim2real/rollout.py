"""Run a grid policy through the physics: the grid decides the plan, the robots execute it and are judged.

The policy is played in ``gvdn.Switch`` (the grid is the source of truth, and the game is
deterministic), which gives every robot's cell sequence. The robots then drive it in the MuJoCo
lab, each through its own navigator (goal latency, lost goals sent again, a waypoint pause), under
one of three ways of deciding when a robot may start its next move:

- ``barrier``: grid step k starts when every robot has finished step k - 1 and stands still; a
  robot following another into the cell it leaves waits for the dependency graph's edge.
- ``period``: time-triggered; each robot starts its move of step k at (k - 1) x ``step_period`` on its
  own clock (skewed by its start delay), once its earlier moves are done and no other robot is
  within ``2 r + min_clearance`` of its target (the follow lock). Late moves are reported.
- ``adg``: the Action Dependency Graph (``gvdn_lab.adg``); no clock: a robot starts a move as soon
  as every robot that occupies the target cell earlier in the plan has left it, i.e. its shell (as
  its localization reports it) is clear of the cell by ``min_clearance``.

Judged on the true poses (``sim2real.safety``): contact intervals, clearance violations below
``min_clearance``, a stall when nothing progresses for ``step_timeout`` s (who waits for whom since
when), moves that end off their grid cell (divergence), late moves (period), the makespan, and
the crossing order (``gvdn.analysis.crossing_order`` of the grid's trace and the physical one, where
a robot is in the cell whose centre for that robot is nearest, ``GridLayout.locate``), all of it
recorded in a ``sim2real.report.RolloutReport``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from gvdn.analysis import crossing_order
from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES, COLS, GOALS
from gvdn_lab.adg import DependencyGraph, Move, build_graph, has_left
from gvdn_lab.budget import BudgetVerdict, ErrorBudget, check_error_budget
from gvdn_lab.executor import ACTIVE, SUCCEEDED, ExecutorConfig, ScheduleExecutor, layout_of
from gvdn_lab.executor import IDLE as NAV_IDLE
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE, SETTLED_SPEED
from gvdn_lab.geometry import square_clearance
from gvdn_lab.grid import start_yaw
from gvdn_lab.layout import GridLayout
from sim2real.controller import PROFILES, ControllerProfile, WaypointController
from sim2real.disturbances import Disturbances, TrialDisturbance
from sim2real.executor import plan_of
from sim2real.lab import Lab, LabConfig
from sim2real.plan import GridPlan, PolicyLike, play_grid
from sim2real.report import (
    Hooks,
    MoveRecord,
    RolloutReport,
    Stall,
    StepRecord,
    send_intervals,
    send_steps,
    step_records,
)
from sim2real.safety import Interval, SafetyMonitor, wall_rects
from sim2real.schedule import build_schedule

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
    report = run.report(graph=graph, policy_label=policy_label, wall_start=wall_start)
    report.config = _config_dict(config, layout, env_kwargs)
    if progress is not None:
        for step in report.steps:
            progress(step.step, step)
    return report


IDLE, SENT, DRIVING, PAUSED = range(4)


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
        self.budget: BudgetVerdict | None = None
        if config.execution != "period":  # the budget is of dependency-graph execution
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
        self.satisfied: set[tuple[int, int, int, int]] = set()  # (robot, move, waiting robot, its move) done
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
        # barrier mode: the grid step in progress and when each began
        self.barrier_step = 1
        self.step_start: dict[int, float] = {1: 0.0}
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
        self.executor: ScheduleExecutor | None = None
        if config.execution == "adg":  # the same executor that runs an exported schedule in the lab
            if schedule is None:
                schedule = build_schedule(plan, layout, network=RelationalNetwork(np.eye(n)), graph_name="rollout",
                                          policy_label="", policy_file=None)
            self.executor = ScheduleExecutor(
                schedule, {name: _SimNavigator(self, i) for i, name in enumerate(self.names)},
                config=ExecutorConfig(min_clearance=config.min_clearance, radius=self.radius, goal_timeout=math.inf,
                                      tracking=self.profile.tracking, calibration_sigma=d.calibration_error),
                start_at={name: float(self.start_delay[i]) for i, name in enumerate(self.names)},
                log=lambda level, text: self._event(level, text), on_release=self._audit_waypoint,
                target=lambda robot, w: self.waypoint_world(self.names.index(robot), w["x"], w["y"], w["to"]))
        steps = max(plan.n_steps, 1)
        per_step = max(30.0, config.step_period or 0.0)
        self.max_time = (config.max_time if config.max_time is not None
                         else per_step * steps + float(self.start_delay.max(initial=0.0)) + config.step_timeout + 60.0)
        self.follow_lock = 2 * self.radius + config.min_clearance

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
            progressed |= self._release(seen, arrived)
            self._dispatch(arrived)
            if progressed or self._waiting_for_a_clock():
                self.last_progress = self.t
            self._track(true[:, :2])
            closest, new = self.safety.check(t=self.t, xy=true[:, :2], steps=self.step_of)
            for iv in new:
                self._event("ERROR", f"clearance {iv.kind} below {cfg.min_clearance:g} m: {' & '.join(iv.who)} "
                                     f"({iv.value:.3f} m)")
            if self._finished(arrived):
                break
            if self.t - self.last_progress >= cfg.step_timeout - 1e-9:
                self._stalled(f"nothing progressed for {cfg.step_timeout:g} s")
                break
            if self.t >= self.max_time - 1e-9:
                self._stalled(f"the time limit of {self.max_time:g} s was reached")
                break
            v, w = ctrl.update(seen, dt, odometry=true)
            lab.set_wheel_speeds(*ctrl.wheel_speeds(v, w))
            self._advance(near=closest < cfg.contact_watch)
        self._final_checks()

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

    def _waiting_for_a_clock(self) -> bool:
        """Whether an unfinished robot waits for a time (its executor's start, its period slot): waiting
        for the clock is the plan, not a stall."""
        cfg = self.config
        for i in range(self.n):
            m = self.next_move[i]
            if self.nav[i] != IDLE or m == len(self.moves[i]):
                continue
            due = self.start_delay[i]
            if cfg.execution == "period":
                due += (self.moves[i][m].step - 1) * cfg.step_period
            if self.t < due - 1e-9:
                return True
        return False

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
        if self.config.execution == "period":
            slot_end = move.step * self.config.step_period
            if self.t > slot_end + 1e-9:
                rec.late_by = self.t - slot_end
                self._event("WARN", f"{name} late: move of step {move.step} done {rec.late_by:.2f} s after its slot",
                            move.step)
        if tuple(move.dst) == GOALS[i] and rec.in_cell:
            self.arrival_time[name] = self.t
            self.physics_arrival[name] = self._step_now(move)
            self._event("INFO", f"{name} arrived at its goal {move.dst}", move.step)
        if self.next_move[i] == len(self.moves[i]):
            self.ctrl.hold(i, self.goal[i][0] if self.goal[i] is not None else self.believed_xy(i, move.dst))

    def _step_now(self, move: Move) -> int:
        """The grid step a robot's arrival counts for: the barrier's step, the period's slot, or (adg,
        where steps have no common clock) the step of the move itself."""
        if self.config.execution == "barrier":
            return self.barrier_step
        if self.config.execution == "period":
            return max(1, math.ceil(self.t / self.config.step_period - 1e-9))
        return move.step

    def _release(self, seen: np.ndarray, arrived: np.ndarray) -> bool:
        """Start each robot's next move when the mode's rule allows it (adg: the schedule executor)."""
        cfg, progressed = self.config, False
        if self.executor is not None:
            self.seen = seen
            progressed = self.executor.poll(self.t)
            for i, name in enumerate(self.names):
                blockers = self.executor.blocked(name)
                if blockers:
                    self.blocking[i] = (self.blocking[i][0] if self.blocking[i][1] else self.t, blockers)
            return progressed
        self._satisfy(seen)
        if cfg.execution == "barrier":
            progressed |= self._advance_barrier(arrived)
        for i in range(self.n):
            m = self.next_move[i]
            if self.nav[i] != IDLE or m == len(self.moves[i]):
                continue
            move = self.moves[i][m]
            if self._gate(i, move) is not None:
                continue
            rec = self.records[(i, m)]
            if rec.ready is None:
                rec.ready = self.t
            blockers = self._blockers(i, move, seen)
            if blockers:
                if blockers != self.blocking[i][1]:
                    if not self.blocking[i][1]:
                        self.blocking[i] = (self.t, blockers)
                        self._event("INFO", f"{self.names[i]} waits: {'; '.join(blockers)}", move.step)
                    else:
                        self.blocking[i] = (self.blocking[i][0], blockers)
                    for b in blockers:
                        if b not in rec.waited_for:
                            rec.waited_for.append(b)
                continue
            self._start_move(i)
            progressed = True
        return progressed

    def _start_move(self, i: int, goal: tuple[np.ndarray, float] | None = None) -> None:
        """Release robot i's next move: its navigator gets the goal (world x, y and yaw; None: the move's cell,
        as the robot believes it, facing along the move), after latency, or lost and sent again."""
        self.goal[i] = goal
        m = self.next_move[i]
        move, rec = self.moves[i][m], self.records[(i, m)]
        if self.executor is None:  # barrier, period: audit the release here (adg: the executor's on_release)
            for dep in self.graph.deps.get((i, m), ()):
                self._audit_release(dep.before, i, dep.cell)
        if self.executor is not None:
            log = self.executor.logs[self.names[i]][m]
            rec.ready, rec.waited_for = log.ready, list(log.waited_for)
        if self.blocking[i][1] and self.hooks is not None:
            self.hooks.wait(robot=self.names[i], start=self.blocking[i][0], end=self.t, step=move.step,
                            reason="; ".join(rec.waited_for))
        self.blocking[i] = (self.t, [])
        rec.released = self.t
        self.next_move[i] = m + 1
        self.step_of[i] = move.step
        self._send(i, rec)

    def _gate(self, i: int, move: Move) -> str | None:
        """Why robot i's next move is not due yet (its executor has not started, its clock, the barrier),
        or None once it is: from then on it is ready, and anything else that holds it is a wait."""
        cfg = self.config
        if self.t < self.start_delay[i] - 1e-9:
            return f"its executor, which starts at {self.start_delay[i]:.2f} s"
        if cfg.execution == "period":
            slot = self.start_delay[i] + (move.step - 1) * cfg.step_period
            if self.t < slot - 1e-9:
                return f"its clock: step {move.step} starts at {slot:.2f} s"
        if cfg.execution == "barrier" and move.step > self.barrier_step:
            late = [self.names[j] for j in range(self.n) if self._step_open(j, self.barrier_step)]
            return f"the barrier of step {self.barrier_step}" + (f" ({', '.join(late)} not done)" if late else "")
        return None

    def _blockers(self, i: int, move: Move, seen: np.ndarray) -> list[str]:
        """What holds robot i's due move back now (empty: it may go): the follow lock (period) or the
        dependency graph's edges (barrier, adg)."""
        if self.config.execution == "period":
            target = self.believed_xy(i, move.dst)
            d = np.hypot(*(seen[:, :2] - target).T)
            d[i] = np.inf
            near = [self.names[j] for j in np.flatnonzero(d < self.follow_lock)]
            return [f"{self.names[i]} waits until {j} is at least {self.follow_lock:.2f} m from {move.dst}"
                    for j in near]
        return [dep.describe() for dep in self.graph.deps.get((i, move.index), ())
                if (dep.before.robot, dep.before.index, i, move.index) not in self.satisfied]

    def _satisfy(self, seen: np.ndarray) -> None:
        """Barrier: mark the departures that have happened (``gvdn_lab.adg.has_left``), for each robot
        whose next move waits for one (a follower in the step its leader leaves the cell)."""
        for j in range(self.n):
            m = self.next_move[j]
            if self.nav[j] != IDLE or m == len(self.moves[j]):
                continue
            for dep in self.graph.deps.get((j, m), ()):
                b = dep.before
                key = (b.robot, b.index, j, m)
                if key in self.satisfied or self.next_move[b.robot] <= b.index:
                    continue
                if has_left(seen[b.robot, :2], seen[j, :2], self.believed_xy(j, dep.cell),
                            leaver_done=self.records[(b.robot, b.index)].done is not None,
                            cell_size=self.layout.cell_size, radius=self.radius,
                            margin=self.config.min_clearance + self.profile.tracking,
                            sigma=math.sqrt(2) * self.cell_sigma, leaver_sigma=self.cell_sigma):
                    self.satisfied.add(key)

    def _audit_waypoint(self, robot: str, k: int) -> None:
        """adg: the executor releases ``robot``'s move k; audit it against each robot it waited for."""
        j = self.names.index(robot)
        for dep in self.graph.deps.get((j, k), ()):
            self._audit_release(dep.before, j, dep.cell)

    def _audit_release(self, leaver: Move, j: int, cell: tuple[int, int]) -> None:
        """Where the leaver truly is as robot j's move into ``cell`` is released: its shell's clearance from the
        cell (``MoveRecord.leaver_clearance``), judged on the true poses as every clearance is."""
        true = self.lab.poses()
        clear = square_clearance(true[leaver.robot, :2], self.true_xy(j, cell), self.layout.cell_size / 2,
                                 self.radius)
        rec = self.records[(j, self.next_move[j])]
        rec.leaver_clearance = clear if rec.leaver_clearance is None else min(rec.leaver_clearance, clear)
        if clear < 0:
            self._event("ERROR", f"{self.names[j]} released into {cell} while {self.names[leaver.robot]}'s shell "
                                 f"still overlaps it by {-clear:.3f} m")

    def _attribute(self, iv: Interval) -> str:
        """What brought two robots of a robot-robot interval together: a move still driving into a cell after
        the other robot left it (released by a dependency, which must not bring them together), or robots in
        adjacent cells with no dependency between the moves they were on (the error budget's domain)."""
        a, b = (self.names.index(w) for w in iv.who)

        def move_at(i: int) -> MoveRecord | None:
            """Robot i's latest move released by the interval's start (in progress, or done: it stands)."""
            recs = [r for (k, _), r in self.records.items()
                    if k == i and r.released is not None and r.released <= iv.start + 1e-9]
            return max(recs, key=lambda r: r.index) if recs else None

        def driving(m: MoveRecord | None) -> bool:
            return m is not None and (m.done is None or m.done > iv.start)

        ma, mb = move_at(a), move_at(b)
        if self.config.execution != "period":  # the clock releases period's moves, not the graph
            for (w, mw), o in (((a, ma), b), ((b, mb), a)):
                if not driving(mw):
                    continue
                for dep in self.graph.deps.get((w, mw.index), ()):
                    if dep.before.robot == o:
                        return (f"released move: {self.names[w]}'s move into {dep.cell} after {self.names[o]} "
                                f"left it (released {mw.released:.2f} s)")

        def where(i: int, m: MoveRecord | None) -> str:
            if m is None:
                return f"{self.names[i]} in its start cell"
            return f"{self.names[i]} into {tuple(m.dst)}" if driving(m) else f"{self.names[i]} in {tuple(m.dst)}"

        return f"adjacent cells, no dependency: {where(a, ma)}, {where(b, mb)}"

    def _step_open(self, j: int, k: int) -> bool:
        """Whether robot j still has an unfinished move of grid step k."""
        return any(m.step == k and self.records[(j, m.index)].done is None for m in self.moves[j])

    def _advance_barrier(self, arrived: np.ndarray) -> bool:
        """Barrier: step k ends when its moves are done and every robot stands still; then k + 1 begins."""
        progressed = False
        while self.barrier_step <= self.plan.n_steps:
            k = self.barrier_step
            if any(self._step_open(j, k) for j in range(self.n)) or not arrived.all():
                break
            if self.t <= self.step_start[k]:
                break
            self._check_barrier_cells(k)
            self.barrier_step = k + 1
            self.step_start[k + 1] = self.t
            progressed = True
        return progressed

    def _check_barrier_cells(self, k: int) -> None:
        """Barrier mode: check every robot at the end of step k, as the grid has them (holders pushed away)."""
        poses = self.lab.poses()
        cells = self.cells_of(poses[:, :2])
        for i in range(self.n):
            r, c = map(int, self.plan.trace[k, i])
            if int(cells[i]) != r * COLS + c and not any(d["robot"] == self.names[i] and d["step"] == k
                                                         for d in self.divergence):
                off = float(np.hypot(*(poses[i, :2] - self.true_xy(i, (r, c)))))
                self.divergence.append({"robot": self.names[i], "step": k, "reason": f"not in {(r, c)} at the barrier",
                                        "distance": off, "time": self.t})
                self._event("ERROR", f"divergence: {self.names[i]} not in {(r, c)} at the end of step {k}", k)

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

    def _stalled(self, reason: str) -> None:
        """The run cannot finish: name each unfinished robot, what it waits for or cannot reach, since when."""
        poses = self.lab.poses()
        vel = self.lab.velocities(poses[:, 2])
        robots = []
        for i in range(self.n):
            m = self.next_move[i]
            if self.nav[i] != IDLE:
                move = self.moves[i][m - 1]
                away = float(np.hypot(*(poses[i, :2] - self.true_xy(i, move.dst))))
                state = (f"has not reached {move.dst} ({away:.2f} m away)" if self.nav[i] in (DRIVING, PAUSED)
                         else f"has not started its move to {move.dst}")
                since = self.records[(i, move.index)].released
            elif m < len(self.moves[i]):
                gate = self._gate(i, self.moves[i][m])
                if gate is not None:
                    state, since = f"waits for {gate}", self.last_progress
                else:
                    state, since = f"waits: {'; '.join(self.blocking[i][1]) or 'nothing'}", self.blocking[i][0]
            elif abs(vel[i, 0]) >= self.ctrl.config.settle_speed or abs(vel[i, 1]) >= self.ctrl.config.settle_turn:
                state = f"is not settled (moving at {vel[i, 0]:.2f} m/s, {vel[i, 1]:.2f} rad/s)"
                since = self.last_progress
            else:
                continue
            robots.append({"robot": self.names[i], "state": state, "since": since or 0.0,
                           "next_move": m, "step": self.moves[i][min(m, len(self.moves[i]) - 1)].step
                           if self.moves[i] else 0})
        self.stall = Stall(time=self.t, since=self.last_progress, reason=reason, robots=robots)
        self._event("ERROR", f"STALL: {reason}: {self.stall.describe()}")

    def _final_checks(self) -> None:
        """Every robot that finished its moves must stand still in its final cell."""
        poses = self.lab.poses()
        vel = self.lab.velocities(poses[:, 2])
        cells = self.cells_of(poses[:, :2])
        final = self.plan.trace[-1]
        for i in range(self.n):
            if self.next_move[i] < len(self.moves[i]) or self.nav[i] != IDLE:
                continue
            r, c = map(int, final[i])
            moving = abs(vel[i, 0]) > SETTLED_SPEED
            if int(cells[i]) != r * COLS + c or moving:
                reason = "not settled at the end" if int(cells[i]) == r * COLS + c else f"not in {(r, c)} at the end"
                off = float(np.hypot(*(poses[i, :2] - self.true_xy(i, (r, c)))))
                self.divergence.append({"robot": self.names[i], "step": self.plan.n_steps, "reason": reason,
                                        "distance": off, "time": self.t})

    # --- the report ---------------------------------------------------------------------------------
    def report(self, *, graph: str, policy_label: str, wall_start: float) -> RolloutReport:
        cfg, n = self.config, self.n
        for iv in (*self.safety.contacts.all(), *self.safety.violations.all()):
            if iv.kind == "robot-robot" and not iv.cause:
                iv.cause = self._attribute(iv)
        if self.executor is not None:  # what the moves never released waited for
            for (i, m), rec in self.records.items():
                if rec.released is None:
                    log = self.executor.logs[self.names[i]][m]
                    rec.ready, rec.waited_for = log.ready, list(log.waited_for)
        steps = step_records(self.plan, self.records, execution=cfg.execution, step_start=self.step_start,
                             step_period=cfg.step_period)
        if self.hooks is not None:
            send_steps(self.hooks, self.plan, steps, target=self.believed_xy)
            send_intervals(self.hooks, self.safety)
        done = [m.done for m in self.records.values()]
        makespan = max(done) if done and all(d is not None for d in done) else None
        if not done:
            makespan = 0.0
        grid_trace = self.plan.trace
        physics_trace = np.stack([np.stack(divmod(c, COLS), axis=-1) for c in self.physics_trace])
        moves = sorted(self.records.values(), key=lambda m: (m.step, AGENT_NAMES.index(m.robot)))
        return RolloutReport(
            graph=graph, policy=policy_label, n_agents=n, mode=cfg.label, controller=cfg.controller,
            cell_size=self.layout.cell_size, step_period=cfg.step_period, seed=cfg.seed, steps=steps, moves=moves,
            contacts=self.safety.contacts.all(), violations=self.safety.violations.all(), stall=self.stall,
            grid_arrival_step=dict(self.plan.arrival_step), physics_arrival_step=self.physics_arrival,
            arrival_time=self.arrival_time,
            grid_crossing_order=list(crossing_order(grid_trace, n)),
            physics_crossing_order=list(crossing_order(physics_trace, n)),
            divergence=self.divergence, min_pair_clearance=self.safety.min_pair,
            min_wall_clearance=self.safety.min_wall, makespan=makespan, sim_time=self.t,
            wall_time=time.perf_counter() - wall_start, warnings=self.lab.warnings(),
            min_clearance=cfg.min_clearance,
            disturbance={"ranges": cfg.disturbances.to_dict(),
                         **(self.dist.summary() if self.dist is not None else {})},
            error_budget={} if self.budget is None else {
                "holds": self.budget.ok, "clearance": self.budget.clearance, "need": self.budget.budget.need,
                "where": self.budget.where, "line": self.budget.describe()},
            dependencies=[{"robot": AGENT_NAMES[d.after.robot], "step": d.after.step, "move": d.after.index,
                           "waits_for": AGENT_NAMES[d.before.robot], "leaving": list(d.cell),
                           "their_move": d.before.index} for d in self.graph.edges],
        )
