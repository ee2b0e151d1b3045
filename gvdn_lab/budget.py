"""The error budget of a plan on a lab, checked before anything moves: can robots that the dependency
graph lets stand or drive side by side stay apart, given where their navigators may stop and how well
they know where they are?

A robot stops within its goal tolerance of a cell's centre, short of it along the way it came (a
navigator that has reached its tolerance stops), and off its line by its tracking error; its true
position differs from the reported one by its localization and calibration error (1-sigma ``sigma``
per robot and axis). Under ADG execution two robots are never in one cell together, but any two
of their *pieces* (a robot standing in a cell, or driving from one cell into the next) may coincide
in time unless the graph orders them (one ends with a move that precedes, through the graph's edges
and the robots' own sequences, the move that begins the other). The budget holds when, for every
pair that may coincide in cells next to each other,
the worst reported distance between the two shells along the plan's own moves and approach
directions leaves the safety margin, both robots' tracking errors and ``confidence`` sigmas of their
combined position error. It is a check of the layout and the navigator's settings, not of one run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from gvdn_lab.adg import DependencyGraph
from gvdn_lab.facts import CONFIDENCE, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.grid import AGENT_NAMES

Cell = tuple[int, int]


@dataclass(frozen=True)
class ErrorBudget:
    """What the budget is made of (metres)."""

    cell_size: float
    """The side of a grid cell."""
    goal_tolerance: float
    """How far from a cell's centre a navigator may stop (nav2: the goal checker's ``xy_goal_tolerance``)."""
    tracking: float
    """How far off the straight line between cell centres a robot may drive or stop."""
    sigma: float
    """1-sigma of each robot's true position about its reported one, per axis (localization and calibration)."""
    radius: float = ROBOT_RADIUS
    margin: float = DEFAULT_MIN_CLEARANCE
    confidence: float = CONFIDENCE
    tolerance_name: str = "goal tolerance"
    """How the goal tolerance is called where it is set (``nav2's xy_goal_tolerance``)."""

    @property
    def need(self) -> float:
        """m between two shells (as reported) that keeps the margin with confidence."""
        return self.margin + 2 * self.tracking + self.confidence * math.sqrt(2) * self.sigma

    @property
    def out_of_cell(self) -> float:
        """m by which the shell of a robot stopped its goal tolerance short in the next cell is out of the cell
        it left: what the release rule has to confirm it out (else the robot waiting for that cell waits on)."""
        return self.cell_size / 2 - self.goal_tolerance - self.radius


@dataclass(frozen=True)
class BudgetVerdict:
    """The tightest pair of the plan, and whether the budget holds there."""

    budget: ErrorBudget
    clearance: float
    """m: the smallest worst-case distance between two shells that may be side by side, as reported."""
    where: str
    """Who and where: ``green standing in (1, 2), blue driving (1, 4) -> (1, 3)``."""
    max_tolerance: float | None = None
    """When it fails: the largest goal tolerance (m, to 5 mm) with which it would hold (None: none would)."""

    @property
    def apart(self) -> bool:
        """The tightest pair keeps the margin, the tracking errors and ``confidence`` sigmas."""
        return self.clearance >= self.budget.need - 1e-9

    @property
    def confirmable(self) -> bool:
        """A leaver stopped in the next cell can be confirmed out of the cell it left (``confidence`` sigmas), at
        its nominal stop: a navigator stops where its own estimate is within tolerance, so the estimate starts
        there; as it drifts, a waiter may wait until it drifts back (the sweeps measure how long)."""
        b = self.budget
        return b.out_of_cell >= b.confidence * b.sigma - 1e-9

    @property
    def ok(self) -> bool:
        """Robots side by side stay apart, and every leaver can be confirmed out of its cell."""
        return self.apart and self.confirmable

    def describe(self) -> str:
        """One line: the numbers, and (when it fails) what to change."""
        b = self.budget
        parts = (f"{b.margin:g} m margin + 2 x {b.tracking:g} m tracking + {b.confidence:g} x "
                 f"{math.sqrt(2) * b.sigma:.3f} m of two robots' position error (sigma {b.sigma:.3f} m each)")
        head = (f"error budget {'holds' if self.ok else 'fails'}: {self.where}: {self.clearance:.3f} m between shells, "
                f"{b.need:.3f} m needed ({parts})")
        if not self.confirmable:
            head += (f"; a robot stopped {b.goal_tolerance:g} m short in the next cell is {b.out_of_cell:.3f} m out of "
                     f"the cell it left, {b.confidence * b.sigma:.3f} m needed to confirm it out (the next robot "
                     f"in would wait on)")
        elif self.ok:
            return head
        # the pair's distance grows with the cell size one for one, the distance out of a cell by half
        short = max(b.need - self.clearance, 2 * (b.confidence * b.sigma - b.out_of_cell))
        fixes = []
        if self.max_tolerance is not None:
            fixes.append(f"{b.tolerance_name} <= {self.max_tolerance:.3f} m (now {b.goal_tolerance:g} m)")
        room = min((self.clearance - b.margin - 2 * b.tracking) / math.sqrt(2), b.out_of_cell) / max(b.confidence, 1e-9)
        if room > 0 and b.confidence > 0:
            fixes.append(f"localization sigma <= {room:.3f} m")
        if short >= 0.005:
            fixes.append(f"cells of about {b.cell_size + short:.2f} m")
        fixes = fixes or ["a smaller goal tolerance, better localization or larger cells"]
        return f"{head}: use {' or '.join(fixes)}"


def check_error_budget(graph: DependencyGraph, starts: np.ndarray, budget: ErrorBudget,
                       centre: Callable[[int, Cell], np.ndarray] | None = None) -> BudgetVerdict:
    """The budget of a plan: its dependency graph and its robots' start cells (n, 2), judged at the tightest
    pair of pieces (standing or driving) that the graph lets coincide in cells next to each other.
    ``centre(robot, cell)`` is where that robot stands in a cell (world x, y (2,); default: the nominal grid
    of ``budget.cell_size``), so that a calibrated layout's per-robot centres count."""
    after = _precedence(graph)
    at = centre or (lambda i, c: np.array([c[1] * budget.cell_size, -c[0] * budget.cell_size]))
    verdict = _tightest(graph, starts, budget, after, at)
    if verdict.ok:
        return verdict
    lo, hi = 0.0, budget.goal_tolerance  # the largest tolerance that holds, to 5 mm
    if not _tightest(graph, starts, replace(budget, goal_tolerance=lo), after, at).ok:
        return verdict
    while hi - lo > 0.005:
        mid = (lo + hi) / 2
        held = _tightest(graph, starts, replace(budget, goal_tolerance=mid), after, at).ok
        lo, hi = (mid, hi) if held else (lo, mid)
    return replace(verdict, max_tolerance=math.floor(lo * 1000) / 1000)


def _tightest(graph: DependencyGraph, starts: np.ndarray, budget: ErrorBudget,
              after: dict[tuple[int, int], set[tuple[int, int]]],
              at: Callable[[int, Cell], np.ndarray]) -> BudgetVerdict:
    pieces = [_pieces(graph, i, tuple(map(int, starts[i])), budget, at) for i in range(graph.n_robots)]
    best, where = math.inf, "no two robots are ever side by side"
    for i in range(graph.n_robots):
        for j in range(i + 1, graph.n_robots):
            for p in pieces[i]:
                for q in pieces[j]:
                    if not _near(p.cells, q.cells) or _ordered(p, q, after) or _ordered(q, p, after):
                        continue
                    d = min(_segment_distance(*a, *b) for a in p.segments for b in q.segments) - 2 * budget.radius
                    if d < best - 1e-12:
                        best, where = d, f"{AGENT_NAMES[i]} {p.what}, {AGENT_NAMES[j]} {q.what}"
    return BudgetVerdict(budget=budget, clearance=best, where=where)


@dataclass(frozen=True)
class _Piece:
    """A stretch of one robot's run: standing in a cell or driving between two. It begins with move ``begins``
    (released: driving; done: standing; None: the start) and ends with move ``ends`` (None: never)."""

    cells: frozenset[Cell]
    segments: tuple[tuple[np.ndarray, np.ndarray], ...]
    what: str
    begins: tuple[int, int] | None
    ends: tuple[int, int] | None


def _precedence(graph: DependencyGraph) -> dict[tuple[int, int], set[tuple[int, int]]]:
    """For each move, every move that only starts after it is done (its robot's later moves, the graph's edges)."""
    children: dict[tuple[int, int], list[tuple[int, int]]] = {(m.robot, m.index): [] for ms in graph.moves for m in ms}
    for ms in graph.moves:
        for m in ms[1:]:
            children[(m.robot, m.index - 1)].append((m.robot, m.index))
    for key, deps in graph.deps.items():
        for d in deps:
            children[(d.before.robot, d.before.index)].append(key)
    after: dict[tuple[int, int], set[tuple[int, int]]] = {}
    for m in reversed(graph.topological_order()):
        key = (m.robot, m.index)
        after[key] = set(children[key]).union(*(after[c] for c in children[key]))
    return after


def _ordered(p: _Piece, q: _Piece, after: dict[tuple[int, int], set[tuple[int, int]]]) -> bool:
    """Whether piece p always ends before piece q begins."""
    return p.ends is not None and q.begins is not None and q.begins in after[p.ends]


def _pieces(graph: DependencyGraph, i: int, start: Cell, b: ErrorBudget,
            at: Callable[[int, Cell], np.ndarray]) -> list[_Piece]:
    """Robot i's pieces, each with the segments (pairs of (2,) ends) it may be on."""
    def centre(c: Cell) -> np.ndarray:
        return np.asarray(at(i, c), dtype=float)

    moves = graph.moves[i]
    here = centre(start)
    stop = (here, here)  # the start: at the cell's centre
    first = (i, 0) if moves else None
    out = [_Piece(frozenset({start}), (stop,), f"standing in {start}", None, first)]
    for m in moves:
        dst = centre(m.dst)
        way = dst - centre(m.src)
        way = way / np.linalg.norm(way)
        new_stop = (dst - b.goal_tolerance * way, dst)  # anywhere from its tolerance short of the centre to it
        # from wherever it stood to wherever it may stop: the triangle of its old stop and the new centre
        out.append(_Piece(frozenset({m.src, m.dst}), ((stop[0], dst), (stop[1], dst), stop),
                          f"driving {m.src} -> {m.dst}", (i, m.index), (i, m.index)))
        following = (i, m.index + 1) if m.index + 1 < len(moves) else None
        out.append(_Piece(frozenset({m.dst}), (new_stop,), f"standing in {m.dst} (from {m.src})", (i, m.index),
                          following))
        stop = new_stop
    return out


def _near(a: set[Cell], b: set[Cell]) -> bool:
    return any(max(abs(p[0] - q[0]), abs(p[1] - q[1])) <= 1 for p in a for q in b)


def _segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """The distance between the segments p0-p1 and q0-q1 (points (2,); a segment may be a point)."""
    def point_seg(x: np.ndarray, a: np.ndarray, c: np.ndarray) -> float:
        seg = c - a
        length2 = float(seg @ seg)
        u = 0.0 if length2 == 0 else min(1.0, max(0.0, float((x - a) @ seg) / length2))
        return float(np.hypot(*(x - a - u * seg)))

    def cross(o: np.ndarray, a: np.ndarray, c: np.ndarray) -> float:
        return float((a[0] - o[0]) * (c[1] - o[1]) - (a[1] - o[1]) * (c[0] - o[0]))

    d1, d2, d3, d4 = cross(q0, q1, p0), cross(q0, q1, p1), cross(p0, p1, q0), cross(p0, p1, q1)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0  # they cross
    return min(point_seg(p0, q0, q1), point_seg(p1, q0, q1), point_seg(q0, p0, p1), point_seg(q1, p0, p1))
