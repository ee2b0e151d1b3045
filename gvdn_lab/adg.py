"""The Action Dependency Graph of a grid plan (Hönig et al., "Persistent and Robust Execution of MAPF
Schedules in Warehouses", RA-L 2019): what each robot must wait for, with no global clock.

The grid's cell trace is the plan. Each robot's moves (a change of cell; waits and no-ops are not
moves) are the graph's nodes, in order per robot. An edge says "robot A must have left cell c
before robot B's move into c": for every move of B into c, each other robot that occupied c
earlier in the plan must first have made the move that took it out of c. Only the latest such
departure per robot is kept (its earlier ones precede it along its own sequence). Executing the
graph keeps the plan's order of visits to every cell, whatever the robots' speeds, so two robots
are never sent into one cell; a cycle (a swap) cannot be executed and is refused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gvdn_lab.errors import GvdnError
from gvdn_lab.facts import CONFIDENCE, CONFIRM_DWELL
from gvdn_lab.geometry import capsule_clearance, square_clearance
from gvdn_lab.grid import AGENT_NAMES

Cell = tuple[int, int]


@dataclass(frozen=True)
class Move:
    """Robot ``robot``'s ``index``-th move: from ``src`` to ``dst`` at grid step ``step`` (1-based)."""

    robot: int
    index: int
    step: int
    src: Cell
    dst: Cell

    @property
    def name(self) -> str:
        """``"blue#3"``: robot colour and move index."""
        return f"{AGENT_NAMES[self.robot]}#{self.index}"


@dataclass(frozen=True)
class Dependency:
    """``after`` may start only once robot ``before.robot`` has left cell ``cell`` by ``before``."""

    before: Move
    after: Move

    @property
    def cell(self) -> Cell:
        """The cell the earlier robot must have left (its move's source, the later one's target)."""
        return self.before.src

    def describe(self) -> str:
        """``"green waits until blue has left (1, 3)"``."""
        return f"{AGENT_NAMES[self.after.robot]} waits until {AGENT_NAMES[self.before.robot]} has left {self.cell}"


@dataclass(frozen=True)
class DependencyGraph:
    """Nodes: each robot's moves in order (``moves[i]``); edges: ``deps[(i, m)]``, the moves that
    robot i's move m waits for (other robots leaving its target cell)."""

    moves: tuple[tuple[Move, ...], ...]
    deps: dict[tuple[int, int], tuple[Dependency, ...]]

    @property
    def n_robots(self) -> int:
        """Number of robots in the plan."""
        return len(self.moves)

    @property
    def edges(self) -> list[Dependency]:
        """Every cross-robot edge, ordered by the waiting move's step and robot."""
        return sorted((d for ds in self.deps.values() for d in ds), key=lambda d: (d.after.step, d.after.robot))

    def topological_order(self) -> list[Move]:
        """Every move, each after all it waits for (its robot's earlier moves and its edges).

        Raises ``GvdnError`` naming the moves on a cycle: such a plan cannot be executed.
        """
        pending = {(m.robot, m.index): m for ms in self.moves for m in ms}
        indegree = {key: len(self.deps.get(key, ())) + (key[1] > 0) for key in pending}
        children: dict[tuple[int, int], list[tuple[int, int]]] = {key: [] for key in pending}
        for key, ds in self.deps.items():
            for d in ds:
                children[(d.before.robot, d.before.index)].append(key)
        for robot, ms in enumerate(self.moves):
            for m in ms[1:]:
                children[(robot, m.index - 1)].append((robot, m.index))
        ready = sorted((key for key, deg in indegree.items() if deg == 0), key=lambda k: (pending[k].step, k))
        order: list[Move] = []
        while ready:
            key = ready.pop(0)
            order.append(pending.pop(key))
            for child in children[key]:
                indegree[child] -= 1
                if indegree[child] == 0:
                    ready.append(child)
            ready.sort(key=lambda k: (pending[k].step, k))
        if pending:
            stuck = ", ".join(m.name + f" {m.src}->{m.dst} (step {m.step})" for m in pending.values())
            raise GvdnError(f"the plan's dependency graph has a cycle (robots swap cells?): {stuck}")
        return order


def build_graph(trace: Sequence | np.ndarray) -> DependencyGraph:
    """The dependency graph of a cell trace (T + 1, n, 2): the cells of n robots after each grid step.

    Raises ``GvdnError`` for a trace two robots share a cell in, one with a jump of more than one
    cell, or one whose graph has a cycle.
    """
    cells = np.asarray(trace, dtype=np.int64)
    if cells.ndim != 3 or cells.shape[2] != 2 or len(cells) < 1:
        raise GvdnError(f"a cell trace is (T + 1, n, 2) cells, got shape {cells.shape}")
    steps, n = len(cells) - 1, cells.shape[1]
    for t in range(steps + 1):
        seen = {tuple(c) for c in cells[t]}
        if len(seen) < n:
            raise GvdnError(f"two robots share a cell after grid step {t}: {cells[t].tolist()}")
    moves: list[list[Move]] = [[] for _ in range(n)]
    for t in range(1, steps + 1):
        for i in range(n):
            src, dst = tuple(map(int, cells[t - 1, i])), tuple(map(int, cells[t, i]))
            if src != dst:
                if abs(src[0] - dst[0]) + abs(src[1] - dst[1]) != 1:
                    raise GvdnError(f"{AGENT_NAMES[i]} jumps from {src} to {dst} at grid step {t}")
                moves[i].append(Move(robot=i, index=len(moves[i]), step=t, src=src, dst=dst))
    deps: dict[tuple[int, int], tuple[Dependency, ...]] = {}
    for j in range(n):
        for move in moves[j]:
            found = []
            for i in range(n):
                if i == j:
                    continue
                # i's latest departure from move.dst at or before this step (i was there earlier).
                leaving = [m for m in moves[i] if m.src == move.dst and m.step <= move.step]
                if leaving:
                    found.append(Dependency(before=leaving[-1], after=move))
            if found:
                deps[(j, move.index)] = tuple(found)
    graph = DependencyGraph(moves=tuple(tuple(ms) for ms in moves), deps=deps)
    graph.topological_order()  # refuse a cycle now
    return graph


def dispatch_order(graph: DependencyGraph, n_steps: int) -> list[dict[str, Any]]:
    """Per grid step 1..n_steps: its moves in the graph's topological order, and its leader/follower pairs."""
    order = graph.topological_order()
    out = []
    for step in range(1, n_steps + 1):
        follows = [{"leader": d.before.name, "follower": d.after.name, "cell": [int(d.cell[0]), int(d.cell[1])]}
                   for d in graph.edges if d.after.step == step and d.before.step == step]
        out.append({"step": step, "order": [m.name for m in order if m.step == step], "follows": follows})
    return out


def release_clearance(leaver_xy: np.ndarray, waiter_xy: np.ndarray, target_xy: np.ndarray, *,
                      radius: float) -> float:
    """m between a leaver's shell at ``leaver_xy`` and the region the waiting robot sweeps on its way into
    the cell: the capsule from where it stands (``waiter_xy``) to where it will stand (``target_xy``), world
    x, y (2,). A round robot turning in place sweeps only its own disc, so the turns at either end add nothing."""
    return capsule_clearance(leaver_xy, waiter_xy, target_xy, radius)


def has_left(leaver_xy: np.ndarray, waiter_xy: np.ndarray, target_xy: np.ndarray, *, leaver_done: bool,
             cell_size: float, radius: float, margin: float, sigma: float = 0.0, leaver_sigma: float = 0.0,
             confidence: float = CONFIDENCE) -> bool:
    """Whether a robot that was sent out of a cell has left it, for a robot waiting to enter it, with confidence.

    ADG's rule (Hönig et al. 2019), on reported poses: the move out is completed (``leaver_done``: its
    navigator reported it done); the leaver's shell is out of the cell (a square of ``cell_size`` centred
    on ``target_xy``) by ``confidence`` times its own position uncertainty ``leaver_sigma``; and it is clear
    of the waiting robot's path into the cell (``release_clearance``) by ``margin`` plus ``confidence``
    times ``sigma``, the 1-sigma uncertainty of the distance between the two robots (both position errors
    combined, m). A leaver that cannot be confirmed keeps the waiter waiting: safety is never traded for
    progress.
    """
    if not leaver_done or not (math.isfinite(sigma) and math.isfinite(leaver_sigma)):
        return False  # an unknown uncertainty confirms nothing (and 0 x inf is nan)
    if not square_clearance(leaver_xy, target_xy, cell_size / 2, radius) >= confidence * leaver_sigma:
        return False
    return release_clearance(leaver_xy, waiter_xy, target_xy, radius=radius) >= margin + confidence * sigma


class Dwell:
    """Since when each test (by key) has held without a break: ``held`` is true once it has for ``seconds``.

    Why: a stopped leaver's reported pose wanders with its localization error, and a test repeated every tick
    passes by chance sooner or later; asking that it keep passing for ``seconds`` lets only an error excursion
    that long through (and a robot that is clear passes it once, ``seconds`` after it first did).
    """

    def __init__(self, seconds: float = CONFIRM_DWELL) -> None:
        if not (math.isfinite(seconds) and seconds >= 0):
            raise GvdnError(f"a confirmation dwell must be a finite number of seconds >= 0, got {seconds!r}")
        self.seconds = seconds
        self.since: dict[object, float] = {}

    def held(self, key: object, ok: bool, t: float) -> bool:
        """Record the test ``key`` passing (``ok``) or not at time ``t``; whether it has held for ``seconds``."""
        if not ok:
            self.since.pop(key, None)
            return False
        return t - self.since.setdefault(key, t) >= self.seconds - 1e-9


class RecentMean:
    """Each robot's reported position averaged over the last ``seconds`` (by key): what a leaver is tested on,
    so that one noisy sample neither confirms it nor resets its confirmation (``Dwell``). Feed it every tick."""

    def __init__(self, seconds: float = CONFIRM_DWELL) -> None:
        self.seconds = seconds
        self.track: dict[object, list[tuple[float, np.ndarray]]] = {}

    def update(self, key: object, t: float, xy: np.ndarray) -> np.ndarray:
        """Add the position ``xy`` (2,) reported at time ``t``; the mean (2,) over the last ``seconds``, it included."""
        track = self.track.setdefault(key, [])
        track.append((t, xy))
        while track and track[0][0] < t - self.seconds - 1e-9:
            track.pop(0)
        return np.mean([p for _, p in track], axis=0)
