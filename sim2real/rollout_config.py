"""The options of one physics rollout (``RolloutConfig``), and the checks made before anything moves: the
corridor is passable (``check_passable``) and the plan's error budget holds (``error_budget``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gvdn.errors import GvdnError
from gvdn.switch import AGENT_NAMES
from gvdn_lab.adg import DependencyGraph, build_graph
from gvdn_lab.budget import STALL_RISK, BudgetVerdict, ErrorBudget, chain_length, check_error_budget, grid_walls
from gvdn_lab.error_model import ErrorModel
from gvdn_lab.facts import CONFIDENCE, DEFAULT_MIN_CLEARANCE
from gvdn_lab.layout import GridLayout
from sim2real.controller import PROFILES, ControllerProfile
from sim2real.disturbances import Disturbances, load_disturbances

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


def error_model(config: RolloutConfig) -> ErrorModel:
    """The error model (``gvdn_lab.error_model``) of a rollout: its controller's goal tolerance, tracking and
    approach, and the disturbances' localization, heading and calibration error."""
    profile, d = config.profile, config.disturbances
    tolerance, limits = profile.waypoint.position_tolerance, profile.limits
    # the controller's stopping profile: v = sqrt(2 x 0.8 a d) where it crosses its tolerance
    approach = min(limits.max_linear, math.sqrt(2 * limits.max_linear_accel * 0.8 * tolerance))
    return ErrorModel(goal_tolerance=tolerance, tracking=profile.tracking, loc_bias=d.loc_bias,
                      loc_bias_tau=d.loc_bias_tau, loc_noise=d.loc_noise, calibration=d.calibration_error,
                      heading=d.yaw_noise, approach_speed=approach, control_dt=config.control_dt,
                      tolerance_name=profile.tolerance_name)


def move_times(config: RolloutConfig, cell_size: float, *, n_moves: int) -> tuple[float, float, float]:
    """s: the longest one move of a run of ``n_moves`` may take, at the budget's stall risk (the slowest robot
    turning a quarter and driving a cell, the largest latency, and as many lost goals in a row as one of the
    run's moves may meet, ``STALL_RISK``); and the mean and standard deviation of the slowest robot's move
    (its latency uniform, its lost goals geometric)."""
    profile, d = config.profile, config.disturbances
    speed = 1 - d.slowdown
    drive = (cell_size / profile.limits.max_linear + (math.pi / 2) / profile.limits.max_angular) / speed
    fixed = profile.goal_latency + drive + profile.waypoint_pause
    lost = 0
    if d.drop_rate > 0:
        lost = math.ceil(math.log(STALL_RISK / max(n_moves, 1)) / math.log(d.drop_rate))
    losses = d.drop_rate / (1 - d.drop_rate)  # lost goals per move, on average (geometric)
    spread = math.sqrt(d.latency ** 2 / 12 + d.retry_timeout ** 2 * losses / (1 - d.drop_rate))
    return (fixed + d.latency + lost * d.retry_timeout, fixed + d.latency / 2 + losses * d.retry_timeout, spread)


def error_budget(graph: DependencyGraph, starts: np.ndarray, *, config: RolloutConfig, layout: GridLayout,
                 radius: float) -> BudgetVerdict:
    """The error budget of a plan under ``config`` in ``layout`` (each robot's cell centres, the walls of its
    nominal grid), with the rollout's ``error_model`` and its step timeout as the waiters' patience."""
    longest, mean, spread = move_times(config, layout.cell_size, n_moves=sum(map(len, graph.moves)))
    chain = chain_length(graph)
    steps = max((m.step for ms in graph.moves for m in ms), default=1)  # the plan's last step with a move
    limit = (config.max_time if config.max_time is not None else max(30.0, config.step_period or 0.0) * steps
             + config.step_timeout + 60.0)  # as the run's own (``sim2real.run.Run.max_time``), less start delays
    budget = ErrorBudget(cell_size=layout.cell_size, errors=error_model(config), radius=radius,
                         margin=config.min_clearance, patience=config.step_timeout,
                         patience_name="--step-timeout", move_time=longest,
                         run_time=chain * mean + CONFIDENCE * math.sqrt(chain) * spread, time_limit=limit)
    return check_error_budget(graph, starts, budget,
                              centre=lambda i, cell: layout.cell_to_world(*cell, robot=AGENT_NAMES[i]),
                              walls=grid_walls(layout.cell_size, layout.origin))


LAB_CONTROLLER, LAB_DISTURBANCES = "tb4-nav2", "harsh"
"""What an exported plan is verified for unless told otherwise: TurtleBot4's nav2 on a bad day."""


def verify_plan(trace: np.ndarray, layout: GridLayout, *, radius: float, controller: str = LAB_CONTROLLER,
                disturb: str = LAB_DISTURBANCES) -> dict[str, Any]:
    """The error budget of a plan's cell trace (T + 1, n, 2) in ``layout`` under ``controller`` and the
    disturbances ``disturb`` (a level or a TOML file), as a schedule records it (``BudgetVerdict.record``);
    a plan whose budget fails is refused (``GvdnError``, one line)."""
    config = RolloutConfig(controller=controller, disturbances=load_disturbances(disturb))
    verdict = error_budget(build_graph(trace), trace[0], config=config, layout=layout, radius=radius)
    if not verdict.ok:
        raise GvdnError(f"{verdict.describe()} (under --controller {controller} --disturb {disturb}: a plan is "
                        "exported only for a lab it is verified for)")
    return verdict.record(controller=controller, disturbances=disturb)
