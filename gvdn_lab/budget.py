"""The error budget of a plan on a lab, checked before anything moves: given where navigators may stop and
how well robots know where they are (``gvdn_lab.error_model.ErrorModel``), will the run keep robots apart,
keep them off the walls, and finish?

A run is cut into *pieces*: a robot standing in a cell, or driving from one cell into the next. A robot
stops within its goal tolerance short of a cell's centre along the way it came, and strays off its line by
its tracking error and the drift its heading error gives a move (a standing robot: tracking, and its
stop's place on the tolerance circle). Its true position differs from the reported one by its position
error (1-sigma ``sigma`` per axis). The budget holds when all six terms do:

- **separation**: every two pieces the dependency graph lets coincide in time, in cells next to each
  other, keep the margin between their swept shells, the independent errors added root-sum-square at
  ``confidence`` sigmas (a tolerance stack-up's rule) and the margin on top (the worst pair is printed);
- **walls**: at most ``wall_risk`` of runs touch a wall (wall cells and the grid's edge), by the union
  bound over the run's pieces; a standing robot whose navigator follows its drifting bias draws again
  every correlation time;
- **liveness**: the release rule (``gvdn_lab.adg.has_left``, with the rule's own arithmetic: ``confidence``
  of the leaver's sigma out of the cell, the margin, tracking and both sigmas clear of the waiter's path)
  confirms each leaver the plan waits for before the waiter's patience runs out, with at most ``stall_risk``
  of runs stalling. A leaver stops short of its nominal stop when white noise makes it stop on the first
  report inside its tolerance; two robots' calibration errors shift the cell between them for good; a
  slow bias drifts and so may confirm a leaver later (Siegert's mean first-passage time of an
  Ornstein-Uhlenbeck process, over a seeded draw of the rest);
- **heading**: the heading error at ``confidence`` sigmas stays under 90 degrees (else a robot circles its
  goal);
- **timing**: the slowest move (latency, lost goals sent again, a slow robot) fits in the patience;
- **pace**: the plan's longest chain of moves, at ``confidence`` sigmas of its time, ends within the time limit.

The separation's worst pair less its error stack is the plan's *certificate*: the smallest true distance
between two shells that the graph lets stand or drive side by side, at ``confidence`` sigmas.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gvdn_lab.adg import DependencyGraph, release_clearance
from gvdn_lab.error_model import ErrorModel
from gvdn_lab.facts import CONFIRM_DWELL, DEFAULT_MIN_CLEARANCE, ROBOT_RADIUS
from gvdn_lab.geometry import square_clearance
from gvdn_lab.grid import AGENT_NAMES, COLS, ROWS, is_open

Cell = tuple[int, int]
STALL_RISK = 0.03
"""The largest share of runs the liveness term accepts to stall (a waiter never released): inside the
completion of at least 95 % that an accepted point must show, with room for the model's error."""
WALL_RISK = 0.005
"""The largest share of runs the walls term accepts to touch a wall."""
_DRAWS = 4000  # draws of the static errors per dependency (seeded: the budget is deterministic)


@dataclass(frozen=True)
class ErrorBudget:
    """What the budget is made of (metres, seconds)."""

    cell_size: float
    """The side of a grid cell."""
    errors: ErrorModel
    """The position, heading and controller errors."""
    radius: float = ROBOT_RADIUS
    margin: float = DEFAULT_MIN_CLEARANCE
    patience: float = 120.0
    """s: how long a waiter may wait for a confirmation before the run counts as stalled."""
    patience_name: str = "step timeout"
    """How the patience is set where the budget is checked (``--idle-timeout`` in the lab)."""
    stall_risk: float = STALL_RISK
    wall_risk: float = WALL_RISK
    move_time: float = 0.0
    """s: the longest one move may take at the budget's confidence (latency, lost goals sent again, a slow
    robot): it must fit in ``patience``, or a run waiting on that move counts as stalled."""
    run_time: float = 0.0
    """s: how long the plan's longest chain of moves (through the graph) may take, at the budget's confidence."""
    time_limit: float = math.inf
    """s: the run's time limit, by which ``run_time`` must be done."""
    start_offsets: tuple[float, ...] = ()
    """m each robot stands off its start cell's centre before its first move (the lab's preflight measures it;
    empty: none, as in the simulation, whose robots settle on their start)."""

    @property
    def pair_sigma(self) -> float:
        """m: ``confidence`` sigmas of the distance between two robots (both position errors)."""
        return self.errors.confidence * math.sqrt(2) * self.errors.sigma


@dataclass(frozen=True)
class Term:
    """One term of the budget: a value against what it needs, where it is tightest."""

    name: str
    """separation, walls, liveness, heading, timing or pace."""
    value: float
    need: float
    where: str
    detail: str
    at_most: bool = False
    """Whether the value must stay at or under ``need`` (a risk, an angle) rather than reach it."""

    @property
    def holds(self) -> bool:
        return self.value <= self.need + 1e-12 if self.at_most else self.value >= self.need - 1e-9

    def text(self) -> str:
        return f"{self.name}: {self.where}: {self.detail}"


@dataclass(frozen=True)
class BudgetVerdict:
    """Every term of the budget, and whether it holds."""

    budget: ErrorBudget
    terms: tuple[Term, ...]
    max_tolerance: float | None = None
    """When it fails: the largest goal tolerance (m, to 1 mm) with which it would hold (None: none would)."""

    def term(self, name: str) -> Term:
        return next(t for t in self.terms if t.name == name)

    @property
    def clearance(self) -> float:
        """m: the smallest distance between two shells that may be side by side, as planned."""
        return self.term("separation").value

    @property
    def where(self) -> str:
        return self.term("separation").where

    @property
    def need(self) -> float:
        """m: what the tightest pair needs."""
        return self.term("separation").need

    @property
    def certified(self) -> float:
        """m: the smallest true shell-to-shell distance of two robots side by side, at ``confidence`` sigmas."""
        sep = self.term("separation")
        return sep.value - (sep.need - self.budget.margin)

    @property
    def apart(self) -> bool:
        return self.term("separation").holds

    @property
    def ok(self) -> bool:
        return all(t.holds for t in self.terms)

    @property
    def failing(self) -> list[str]:
        """The names of the terms that fail."""
        return [t.name for t in self.terms if not t.holds]

    def record(self, *, controller: str, disturbances: str) -> dict[str, Any]:
        """What a schedule keeps of the budget its plan was verified with (``error_budget`` in its schema)."""
        b = self.budget
        return {"controller": controller, "disturbances": disturbances, "errors": b.errors.to_dict(),
                "margin": b.margin, "patience": b.patience, "line": self.describe()}

    def describe(self) -> str:
        """One line: every term's numbers; when it fails, the failing terms first, by how much, and what to change."""
        b, sep, walls, live = self.budget, self.term("separation"), self.term("walls"), self.term("liveness")
        if self.ok:
            return (f"error budget holds: {sep.where}: {sep.value:.3f} m between shells, {sep.need:.3f} m needed "
                    f"(certified {self.certified:.3f} m apart at {b.errors.confidence:g} sigma); wall risk "
                    f"{_percent(walls.value)}, stall risk {_percent(live.value)}")
        failing = [t for t in self.terms if not t.holds]
        names = {t.name for t in failing}
        fixes = []
        if self.max_tolerance is not None:
            fixes.append(f"{b.errors.tolerance_name} <= {self.max_tolerance:.3f} m (now {b.errors.goal_tolerance:g} m)")
        if names & {"separation", "walls", "liveness"}:
            fixes.append("better localization, calibration or heading, or larger cells")
        if "liveness" in names:
            fixes.append(f"a longer {b.patience_name} than {b.patience:g} s")
        if "heading" in names:
            fixes.append("a better heading estimate")
        if "timing" in names:
            fixes.append(f"a longer {b.patience_name} than {b.patience:g} s (or faster, surer goals)")
        if "pace" in names:
            fixes.append(f"a longer time limit than {b.time_limit:g} s")
        return f"error budget fails: {'; '.join(t.text() for t in failing)}: use {' or '.join(fixes)}"


def grid_walls(cell_size: float, origin: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(k, 4) rectangles (centre x, y, half-widths x, y) of the walls: every closed cell of the grid and a
    ring of cells round it, on the nominal grid (world frame)."""
    half = cell_size / 2
    return np.array([[origin[0] + c * cell_size, origin[1] - r * cell_size, half, half]
                     for r in range(-1, ROWS + 1) for c in range(-1, COLS + 1) if not is_open(r, c)])


def check_error_budget(graph: DependencyGraph, starts: np.ndarray, budget: ErrorBudget,
                       centre: Callable[[int, Cell], np.ndarray] | None = None,
                       walls: np.ndarray | None = None) -> BudgetVerdict:
    """The budget of a plan: its dependency graph and its robots' start cells (n, 2). ``centre(robot, cell)``
    is where that robot stands in a cell (world x, y (2,); default: the nominal grid of ``budget.cell_size``),
    so that a calibrated layout's per-robot centres count; ``walls`` (k, 4) as ``grid_walls`` (its default)."""
    at = centre or (lambda i, c: np.array([c[1] * budget.cell_size, -c[0] * budget.cell_size]))
    rects = grid_walls(budget.cell_size) if walls is None else np.asarray(walls, dtype=float)
    after = _precedence(graph)
    verdict = _verdict(graph, starts, budget, after, at, rects)
    if verdict.ok:
        return verdict
    lo, hi = 0.0, budget.errors.goal_tolerance  # the largest tolerance that holds, to 1 mm

    def holds(tolerance: float) -> bool:
        return _verdict(graph, starts, replace(budget, errors=replace(budget.errors, goal_tolerance=tolerance)),
                        after, at, rects).ok

    if not holds(lo):
        return verdict
    while hi - lo > 0.001:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return replace(verdict, max_tolerance=math.floor(lo * 1000) / 1000)


def _verdict(graph: DependencyGraph, starts: np.ndarray, budget: ErrorBudget,
             after: dict[tuple[int, int], set[tuple[int, int]]], at: Callable[[int, Cell], np.ndarray],
             walls: np.ndarray) -> BudgetVerdict:
    pieces = [_pieces(graph, i, tuple(map(int, starts[i])), budget, at) for i in range(graph.n_robots)]
    e = budget.errors
    bound = e.heading_bound
    heading = Term("heading", bound, math.pi / 2, "every robot", f"a {e.confidence:g}-sigma heading error of "
                   f"{bound:.2f} rad, under {math.pi / 2:.2f} rad needed (else a robot circles its goal)",
                   at_most=True)
    timing = Term("timing", budget.move_time, budget.patience, "the slowest move",
                  f"{budget.move_time:.1f} s at most for one move (latency, lost goals, a slow robot), "
                  f"{budget.patience:g} s of patience", at_most=True)
    pace = Term("pace", budget.run_time, budget.time_limit, "the longest chain of moves",
                f"{budget.run_time:.0f} s for the plan's longest chain of moves at {e.confidence:g} sigma, "
                f"{budget.time_limit:g} s of time limit", at_most=True)
    terms = (_separation(graph, pieces, budget, after), _walls(pieces, budget, walls),
             _liveness(graph, budget, at, after), heading, timing, pace)
    return BudgetVerdict(budget=budget, terms=terms)


def chain_length(graph: DependencyGraph) -> int:
    """The most moves in one chain of the graph (each waiting for the one before: its robot's or an edge's)."""
    depth: dict[tuple[int, int], int] = {}
    for m in graph.topological_order():
        before = [(m.robot, m.index - 1)] if m.index else []
        before += [(d.before.robot, d.before.index) for d in graph.deps.get((m.robot, m.index), ())]
        depth[(m.robot, m.index)] = 1 + max((depth[b] for b in before), default=0)
    return max(depth.values(), default=0)


def _stack(*errors: float) -> float:
    """Independent errors at the same confidence, root-sum-square (inf stays inf)."""
    return math.inf if any(math.isinf(x) for x in errors) else math.sqrt(sum(x * x for x in errors))


def _separation(graph: DependencyGraph, pieces: list[list[_Piece]], budget: ErrorBudget,
                after: dict[tuple[int, int], set[tuple[int, int]]]) -> Term:
    best: tuple[float, float, str] = (math.inf, math.inf, "no two robots are ever side by side")
    worst_slack = math.inf
    for i in range(graph.n_robots):
        for j in range(i + 1, graph.n_robots):
            for p in pieces[i]:
                for q in pieces[j]:
                    if not _near(p.cells, q.cells) or _ordered(p, q, after) or _ordered(q, p, after):
                        continue
                    d = (min(_segment_distance(*a, *c) for a in p.segments for c in q.segments) - 2 * budget.radius
                         - p.offset - q.offset)
                    need = budget.margin + _stack(p.swell, q.swell, budget.pair_sigma)
                    if d - need < worst_slack - 1e-12:
                        worst_slack = d - need
                        best = (d, need, f"{AGENT_NAMES[i]} {p.what}, {AGENT_NAMES[j]} {q.what}")
    d, need, where = best
    if math.isinf(d):
        need = budget.margin
    e = budget.errors
    return Term("separation", d, need, where,
                f"{d:.3f} m between shells, {need:.3f} m needed ({budget.margin:g} m margin + both robots' "
                f"tracking and drift and {e.confidence:g} x {math.sqrt(2) * e.sigma:.3f} m of two robots' position "
                f"error, root-sum-square; sigma {e.sigma:.3f} m each)")


def _walls(pieces: list[list[_Piece]], budget: ErrorBudget, walls: np.ndarray) -> Term:
    """The share of runs in which a shell touches a wall, by the union bound over the run's pieces and the walls
    round each: a piece touches a wall with the chance that its error towards that wall
    (``ErrorModel.path_sigma``) exceeds its planned distance (both walls of a corridor count). The margin is
    not asked here: a clearance under it is a near miss the judge reports, not a contact."""
    e = budget.errors
    risk, tightest = 0.0, (math.inf, "no walls")
    for i, own in enumerate(pieces):
        for p in own:
            d = np.min([_wall_distances(a, c, walls) for a, c in p.segments], axis=0) - budget.radius - p.offset
            sigma = e.path_sigma(p.length, standing=p.standing)
            risk += sum(_tail(x / sigma) if sigma > 0 else float(x <= 0) for x in d if x < 12 * sigma + 1e-9)
            if float(d.min()) < tightest[0]:
                tightest = (float(d.min()), f"{AGENT_NAMES[i]} {p.what}")
    d, where = tightest
    risk = min(risk, 1.0)
    return Term("walls", risk, budget.wall_risk, where,
                f"{_percent(risk)} of runs touch a wall, at most {_percent(budget.wall_risk)} accepted (tightest "
                f"{d:.3f} m from a wall as planned; tracking {e.tracking:g} m, heading {e.heading:g} rad, position "
                f"sigma {e.sigma:.3f} m)", at_most=True)


def _tail(z: float) -> float:
    """P(N(0, 1) > z)."""
    return 0.5 * math.erfc(z / math.sqrt(2))


def _wall_distances(a: np.ndarray, c: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """(k,) m from the segment a-c (a point when equal) to each wall rectangle, sampled every 5 mm."""
    n = max(2, math.ceil(float(np.hypot(*(c - a))) / 0.005) + 1)
    xy = a + np.linspace(0.0, 1.0, n)[:, None] * (c - a)
    d = np.maximum(np.abs(xy[:, None, :] - walls[None, :, :2]) - walls[None, :, 2:], 0.0)
    return np.hypot(d[..., 0], d[..., 1]).min(axis=0)


def _liveness(graph: DependencyGraph, budget: ErrorBudget, at: Callable[[int, Cell], np.ndarray],
              after: dict[tuple[int, int], set[tuple[int, int]]]) -> Term:
    """The share of runs in which some waiter is never released (see the module docstring). A leaver that
    moves on by itself is confirmed in the end; the leavers that count are those parked where they stopped
    until the waiter has gone (their next move comes after the waiter's, or they have none). The waiter
    stands where it stopped. The rule's mean must also stay confirmed for the dwell, which the first-passage
    time leaves out (the frontier measures what that costs)."""
    e, conf = budget.errors, budget.errors.confidence
    rng = np.random.default_rng(0)
    calibration = math.sqrt(2) * e.calibration * rng.standard_normal(_DRAWS)  # two robots' centres, along the way
    shortfall = _stop_shortfall(e, rng)
    sigma_y = e.mean_sigma(CONFIRM_DWELL)  # the rule's mean of the leaver's reports, as it wanders
    tau_y = max(e.loc_bias_tau if e.loc_bias > 0 else 0.0, CONFIRM_DWELL)
    y0 = sigma_y * rng.standard_normal(_DRAWS)
    path_need = budget.margin + e.tracking + conf * math.sqrt(2) * e.sigma
    free, worst = 1.0, (0.0, "no robot waits for another")
    for (j, m), deps in sorted(graph.deps.items()):
        waiter = graph.moves[j][m]
        for dep in deps:
            i, k = dep.before.robot, dep.before.index
            if k + 1 < len(graph.moves[i]) and (i, k + 1) not in after[(j, m)]:
                continue  # it moves on by itself
            stop = _stop(graph, i, k, at, e.goal_tolerance)
            waiting = _stop(graph, j, m - 1, at, e.goal_tolerance) if m > 0 else at(j, waiter.src)
            target = at(j, waiter.dst)
            slack = min(square_clearance(stop, target, budget.cell_size / 2, budget.radius) - conf * e.sigma,
                        release_clearance(stop, waiting, target, radius=budget.radius) - path_need)
            gap = -(slack + calibration - shortfall)  # m the leaver's reported position must still drift on
            risk = float(np.mean(_never_confirmed(gap, y0, sigma_y, tau_y, budget.patience)))
            free *= 1 - risk
            if risk >= worst[0]:
                worst = (risk, f"{AGENT_NAMES[j]} waiting for {AGENT_NAMES[i]} to leave {dep.cell}")
    stall = 1 - free
    return Term("liveness", stall, budget.stall_risk, worst[1],
                f"{_percent(stall)} of runs stall, at most {_percent(budget.stall_risk)} accepted (the release rule "
                f"may not confirm this leaver within {budget.patience:g} s: stopped up to {e.goal_tolerance:g} m "
                f"short, calibration {e.calibration:g} m, white noise {e.white:.3f} m, drifting bias "
                f"{e.slow:.3f} m)", at_most=True)


def _stop(graph: DependencyGraph, robot: int, k: int, at: Callable[[int, Cell], np.ndarray],
          tolerance: float) -> np.ndarray:
    """(2,) where ``robot`` stands after its move k: its tolerance short of the cell, along the way it came."""
    move = graph.moves[robot][k]
    way = at(robot, move.dst) - at(robot, move.src)
    return at(robot, move.dst) - tolerance * way / np.linalg.norm(way)


def _percent(x: float) -> str:
    if x == 0:
        return "0 %"
    if x < 1e-4:
        return "under 0.01 %"
    return f"{100 * x:.2g} %" if x < 0.1 else f"{100 * x:.0f} %"


def _stop_shortfall(e: ErrorModel, rng: np.random.Generator) -> np.ndarray:
    """(draws,) m a robot truly stops short of where it reports its tolerance crossed: it closes on its goal
    ``approach_speed * control_dt`` per report and stops on the first report inside its tolerance, so a white
    error that happens to point ahead stops it early (a selection: more reports, the earlier)."""
    if e.white == 0:
        return np.zeros(_DRAWS)
    step = max(e.approach_speed * e.control_dt, e.white / 500)  # at most a few thousand reports matter
    ks = np.arange(math.ceil(8 * e.white / step) + 2, -math.ceil(8 * e.white / step) - 3, -1)
    erf = np.frompyfunc(math.erf, 1, 1)
    stop_here = 0.5 * (1 - erf(ks * step / (e.white * math.sqrt(2))).astype(float))  # P(the report is inside)
    reach = np.concatenate([[1.0], np.cumprod(1 - stop_here)[:-1]])  # P(not stopped before)
    p = reach * stop_here
    return rng.choice(ks * step, size=_DRAWS, p=p / p.sum())


_Z = np.linspace(-10.0, 12.0, 4401)
_DZ = _Z[1] - _Z[0]


def _siegert() -> np.ndarray:
    """F(z) with F' = sqrt(2 pi) Phi(z) exp(z^2 / 2): an OU process of unit variance and time constant 1 takes
    F(a) - F(x) on average to first reach a from x (Siegert, 1951)."""
    erf = np.frompyfunc(math.erf, 1, 1)
    phi = 0.5 * (1 + erf(_Z / math.sqrt(2)).astype(float))
    integrand = math.sqrt(2 * math.pi) * phi * np.exp(_Z * _Z / 2)
    return np.concatenate([[0.0], np.cumsum((integrand[1:] + integrand[:-1]) / 2) * _DZ])


_F = _siegert()


def _never_confirmed(gap: np.ndarray, y0: np.ndarray, sigma: float, tau: float, patience: float) -> np.ndarray:
    """(draws,) probability that a process starting at ``y0`` (stationary OU, ``sigma``, ``tau``) has not yet risen
    by ``gap`` after ``patience`` s (exponential first-passage law at Siegert's mean time); 0 where gap <= 0."""
    out = np.zeros_like(gap)
    need = gap > 0
    if not need.any():
        return out
    if sigma == 0:
        out[need] = 1.0
        return out
    a = np.clip((y0[need] + gap[need]) / sigma, _Z[0], _Z[-1])
    x = np.clip(y0[need] / sigma, _Z[0], _Z[-1])
    mean_time = tau * (np.interp(a, _Z, _F) - np.interp(x, _Z, _F))
    out[need] = np.exp(-patience / np.maximum(mean_time, 1e-12))
    return out


@dataclass(frozen=True)
class _Piece:
    """A stretch of one robot's run: standing in a cell or driving between two. It begins with move ``begins``
    (released: driving; done: standing; None: the start) and ends with move ``ends`` (None: never)."""

    cells: frozenset[Cell]
    segments: tuple[tuple[np.ndarray, np.ndarray], ...]
    what: str
    begins: tuple[int, int] | None
    ends: tuple[int, int] | None
    swell: float
    """m the robot may be off these segments (tracking, heading drift), at the budget's confidence."""
    standing: bool = False
    length: float = 0.0
    """m: the length of the move it drives, or of the one it stands after (0: the start)."""
    offset: float = 0.0
    """m it may stand off these segments besides (the lab's measured start offset)."""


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

    e = b.errors
    moves = graph.moves[i]
    here = centre(start)
    stop = (here, here)  # the start: at the cell's centre
    first = (i, 0) if moves else None
    offset = b.start_offsets[i] if i < len(b.start_offsets) else 0.0
    out = [_Piece(frozenset({start}), (stop,), f"standing in {start}", None, first, e.tracking, True,
                  offset=offset)]
    for m in moves:
        dst = centre(m.dst)
        way = dst - centre(m.src)
        length = float(np.linalg.norm(way))
        way = way / length
        new_stop = (dst - e.goal_tolerance * way, dst)  # anywhere from its tolerance short of the centre to it
        # from wherever it stood to wherever it may stop: the triangle of its old stop and the new centre
        out.append(_Piece(frozenset({m.src, m.dst}), ((stop[0], dst), (stop[1], dst), stop),
                          f"driving {m.src} -> {m.dst}", (i, m.index), (i, m.index), e.swell(length),
                          length=length))
        following = (i, m.index + 1) if m.index + 1 < len(moves) else None
        out.append(_Piece(frozenset({m.dst}), (new_stop,), f"standing in {m.dst} (from {m.src})", (i, m.index),
                          following, e.stop_swell(length), True, length=length))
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
