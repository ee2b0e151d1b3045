"""What a run produced, judged: each move and grid step, the stall, the verdict's evidence, and the
recording callbacks of the simulated rollout (``sim2real.rollout``); a lab run's report is
``gvdn_lab.runner``'s.

``RolloutReport`` is the one record of a run: ``rollout-physics`` prints it and writes it as JSON,
``sweep-physics`` tabulates its ``summary``, and its properties are the verdict (``unsafe``,
``completed``, ``agrees``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from gvdn.switch import ACTION_NAMES, AGENT_NAMES
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE, NEAR_MISS
from sim2real.plan import GridPlan
from sim2real.safety import Interval, SafetyMonitor


@dataclass
class MoveRecord:
    """One robot's move from ``src`` to ``dst`` (grid step ``step``); times in s of simulated time.

    ``ready``: it was due (its earlier moves done, its executor started, and its period slot or the
    barrier's step begun); ``released``: the executor sent the
    goal; ``started``: the robot acted on it (after latency and lost goals); ``reached``: the
    navigator reported success; ``done``: after the waypoint pause. ``waited_for``: what held it
    between ready and released. ``in_cell``: the true pose was in ``dst`` when it was reached.
    """

    robot: str
    index: int
    step: int
    src: list[int]
    dst: list[int]
    ready: float | None = None
    released: float | None = None
    started: float | None = None
    reached: float | None = None
    done: float | None = None
    retries: int = 0
    waited_for: list[str] = field(default_factory=list)
    in_cell: bool | None = None
    end_xy: list[float] | None = None
    """The true world x, y (m) where it stood when done."""
    late_by: float | None = None
    """Period: seconds after the end of its grid step's slot that the move was done (None: on time)."""
    leaver_clearance: float | None = None
    """Released after another robot left ``dst``: the true clearance (m) then between that robot's shell and
    the cell ``dst`` (the smallest over the robots it waited for; negative: the leaver still overlapped it)."""

    @property
    def wait(self) -> float:
        """Seconds between ready and released."""
        return (self.released - self.ready) if self.released is not None and self.ready is not None else 0.0


@dataclass
class StepRecord:
    """One grid step: its moves and what happened to them (times absolute, s).

    ``start``: barrier: when the step began; period: its slot (k - 1) x period; adg: the first
    release of its moves (steps have no common start there). ``end``: the last of its moves done.
    """

    step: int
    start: float
    end: float
    actions: dict[str, str]
    cells: dict[str, list[int]]
    moved: list[str]
    blocked: list[str]
    followers: list[list[str]]
    """[follower, leader]: the follower enters the cell the leader leaves in this step."""
    arrival: dict[str, float | None]
    """Each mover's seconds from its release to done (None: never done)."""
    waits: dict[str, float] = field(default_factory=dict)
    late: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """end - start."""
        return self.end - self.start


@dataclass
class Stall:
    """The run could not finish (``reason``: nothing progressed for ``step_timeout``, or the time limit):
    each unfinished robot, what it waits for or cannot reach, since when."""

    time: float
    since: float
    reason: str
    robots: list[dict[str, Any]]

    def describe(self) -> str:
        """One clause per robot: ``green waits: green waits until blue has left (1, 3) since 41.20 s``."""
        return "; ".join(f"{r['robot']} {r['state']} since {r['since']:.2f} s" for r in self.robots)


@dataclass
class RolloutReport:
    """The whole run: the plan, each move and grid step, and the verdict's evidence."""

    graph: str
    policy: str
    n_agents: int
    mode: str
    controller: str
    cell_size: float
    step_period: float | None
    seed: int
    steps: list[StepRecord]
    moves: list[MoveRecord]
    contacts: list[Interval]
    violations: list[Interval]
    stall: Stall | None
    grid_arrival_step: dict[str, int | None]
    physics_arrival_step: dict[str, int | None]
    arrival_time: dict[str, float | None]
    grid_crossing_order: list[str]
    physics_crossing_order: list[str]
    divergence: list[dict[str, Any]]
    min_pair_clearance: dict[str, float]
    min_wall_clearance: dict[str, float]
    makespan: float | None
    sim_time: float
    wall_time: float
    warnings: dict[str, int]
    min_clearance: float = DEFAULT_MIN_CLEARANCE
    disturbance: dict[str, Any] = field(default_factory=dict)
    dependencies: list[dict[str, Any]] = field(default_factory=list)
    error_budget: dict[str, Any] = field(default_factory=dict)
    """The plan's error budget (``gvdn_lab.budget``): whether it holds, its tightest pair, the line."""
    config: dict[str, Any] = field(default_factory=dict)
    """The rollout options, the layout (with calibration tables) and the grid env's options."""
    recording: str | None = None

    @property
    def collisions(self) -> int:
        """Contact intervals of all kinds (robot-robot and robot-wall), each once however long."""
        return len(self.contacts)

    @property
    def robot_collisions(self) -> int:
        """Robot-robot contact intervals."""
        return sum(c.kind == "robot-robot" for c in self.contacts)

    @property
    def divergences(self) -> int:
        """Moves that ended off their grid cell, and robots not settled in their final cell at the end."""
        return len(self.divergence)

    @property
    def overlapping_releases(self) -> int:
        """Moves released into a cell whose leaver's true shell still overlapped it (must be 0: ADG's rule)."""
        return sum(m.leaver_clearance is not None and m.leaver_clearance < 0 for m in self.moves)

    @property
    def late_moves(self) -> int:
        """Period mode: moves done after the end of their grid step's slot."""
        return sum(m.late_by is not None for m in self.moves)

    @property
    def min_robot_clearance(self) -> float:
        """The smallest shell-to-shell clearance (m)."""
        return min(self.min_pair_clearance.values(), default=math.inf)

    @property
    def min_wall(self) -> float:
        """The smallest shell-to-wall clearance (m)."""
        return min(self.min_wall_clearance.values(), default=math.inf)

    @property
    def unsafe(self) -> bool:
        """A contact, or a clearance below ``min_clearance``."""
        return bool(self.contacts or self.violations)

    @property
    def completed(self) -> bool:
        """Every move done, no stall."""
        return self.stall is None and all(m.done is not None for m in self.moves)

    @property
    def agrees(self) -> bool:
        """Safe, complete, no divergence, the same crossing order and the same goal-arrival steps."""
        return (not self.unsafe and self.completed and not self.divergence
                and self.grid_crossing_order == self.physics_crossing_order
                and self.grid_arrival_step == self.physics_arrival_step)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the rollout."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        """The figures a sweep tabulates and ``--strict`` judges."""
        return {
            "grid_steps": len(self.steps),
            "makespan": self.makespan,
            "completed": self.completed,
            "stalled": self.stall is not None,
            "unsafe": self.unsafe,
            "collisions": self.collisions,
            "robot_robot_collisions": self.robot_collisions,
            "clearance_violations": len(self.violations),
            "near_miss": self.min_robot_clearance < NEAR_MISS or self.min_wall < NEAR_MISS,
            "divergences": self.divergences,
            "late_moves": self.late_moves,
            "overlapping_releases": self.overlapping_releases,
            "retries": sum(m.retries for m in self.moves),
            "order_agrees": self.grid_crossing_order == self.physics_crossing_order,
            "agrees_with_grid": self.agrees,
            "real_time_factor": self.real_time_factor,
            "min_robot_clearance": self.min_robot_clearance,
            "min_wall_clearance": self.min_wall,
        }

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-ready data: every field and a ``summary``; floats rounded, inf -> None."""

        def clean(x: Any) -> Any:
            if isinstance(x, float):
                return None if not math.isfinite(x) else round(x, 4)
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, list | tuple):
                return [clean(v) for v in x]
            if hasattr(x, "__dataclass_fields__"):
                return clean(asdict(x))
            return x

        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["summary"] = self.summary()
        return clean(out)


class Hooks(Protocol):
    """Recording callbacks (``sim2real.recording.Recorder`` implements them)."""

    def sample(self, *, t: float, step: int, position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
               yaw_rate: np.ndarray, wheels: np.ndarray) -> None:
        """A physics sample at ``record_rate``: the robots' state at sim time ``t`` as plain arrays
        (``Lab.robot_state``: positions, x y z w quaternions, world velocities, yaw rates, wheel speeds)."""

    def grid_step(self, *, t: float, step: int, before: list, after: list, actions: np.ndarray,
                  blocked: list[int], targets: np.ndarray) -> None:
        """A grid step: the agents' cells before and after, actions, blocked agents, targets (n, 2)."""

    def step_done(self, *, t: float, record: StepRecord) -> None:
        """A grid step has ended, with its record."""

    def event(self, *, t: float, step: int, text: str, level: str) -> None:
        """A line for the event log (released, waits, arrived, contact, stall, ...)."""

    def contact(self, *, t: float, step: int, position: np.ndarray) -> None:
        """A new contact at ``position`` (3,)."""

    def interval(self, *, what: str, interval: Interval) -> None:
        """A finished contact or clearance-violation interval (``what``: contact or clearance)."""

    def wait(self, *, robot: str, start: float, end: float, step: int, reason: str) -> None:
        """A robot held from ``start`` to ``end`` (s) before its move of grid step ``step``."""

    def move(self, *, record: MoveRecord) -> None:
        """One robot's move as it was executed (released, done; None: never), once the run is over."""


def step_records(plan: GridPlan, records: Mapping[tuple[int, int], MoveRecord], *, execution: str = "adg",
                 step_start: Mapping[int, float] | None = None, step_period: float | None = None) -> list[StepRecord]:
    """Each grid step of ``plan`` from its moves' records (keyed by robot index and move index): when it
    began (see ``StepRecord``; barrier: ``step_start``, period: its slot), ended, who moved and waited."""
    n = plan.trace.shape[1]
    names = AGENT_NAMES[:n]
    step_start = step_start or {}
    out: list[StepRecord] = []
    prev_end = 0.0
    for k in range(1, plan.n_steps + 1):
        before, after = plan.trace[k - 1], plan.trace[k]
        moved = [i for i in range(n) if tuple(after[i]) != tuple(before[i])]
        recs = {i: next(r for (j, _), r in records.items() if j == i and r.step == k) for i in moved}
        if execution == "barrier":
            start = step_start.get(k, prev_end)
        elif execution == "period":
            start = (k - 1) * float(step_period or 0.0)
        else:
            released = [r.released for r in recs.values() if r.released is not None]
            start = min(released) if released else prev_end
        done = [r.done for r in recs.values() if r.done is not None]
        end = step_start.get(k + 1, max(done, default=start)) if execution == "barrier" else max(done, default=start)
        out.append(StepRecord(
            step=k, start=start, end=max(end, start),
            actions={names[i]: ACTION_NAMES[plan.actions[k - 1, i]] for i in range(n)},
            cells={names[i]: after[i].tolist() for i in range(n)},
            moved=[names[i] for i in moved],
            blocked=[names[i] for i in plan.blocked[k - 1]],
            followers=[[names[i], names[j]] for i in moved for j in moved
                       if j != i and tuple(after[i]) == tuple(before[j])],
            arrival={names[i]: (r.done - r.released if r.done is not None and r.released is not None else None)
                     for i, r in recs.items()},
            waits={names[i]: r.wait for i, r in recs.items() if r.wait > 1e-9 and r.waited_for},
            late=[names[i] for i, r in recs.items() if r.late_by is not None],
        ))
        prev_end = max(end, start)
    return out


def send_steps(hooks: Hooks, plan: GridPlan, steps: Sequence[StepRecord], *,
               target: Callable[[int, tuple[int, int]], np.ndarray]) -> None:
    """Each grid step to ``hooks``: its cells, actions and blocked agents at its start, with each robot's
    waypoint ``target(robot index, cell)`` (world x, y), and its end."""
    n = plan.trace.shape[1]
    for s in steps:
        k = s.step
        targets = np.array([target(i, (int(plan.trace[k, i, 0]), int(plan.trace[k, i, 1]))) for i in range(n)])
        hooks.grid_step(t=s.start, step=k, before=[tuple(c) for c in plan.trace[k - 1].tolist()],
                        after=[tuple(c) for c in plan.trace[k].tolist()], actions=plan.actions[k - 1],
                        blocked=plan.blocked[k - 1], targets=targets)
        hooks.step_done(t=s.end, record=s)


def send_moves(hooks: Hooks, moves: Sequence[MoveRecord]) -> None:
    """Every executed move to ``hooks`` (the grid layer shows agents where the executed run has them)."""
    for m in moves:
        hooks.move(record=m)


def send_intervals(hooks: Hooks, safety: SafetyMonitor) -> None:
    """The run's contact and clearance intervals to ``hooks``."""
    for iv in safety.contacts.all():
        hooks.interval(what="contact", interval=iv)
    for iv in safety.violations.all():
        hooks.interval(what="clearance", interval=iv)
