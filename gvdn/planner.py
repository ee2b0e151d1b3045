"""The exact optimum of Switch for a relational network, by dynamic programming.

Switch is deterministic and small: a joint state is the tuple of agent cells (15 open cells,
so at most 15*14*13*12 = 32 760 tuples for 4 agents; an agent on its goal is done), and an
episode lasts at most ``max_steps`` steps (50 in the paper's game). Backward induction over
every state and step therefore gives the centrally optimal joint plan from the start,
maximizing ``sum_t gamma^t r_team`` with ``r_team = sum_j c_j r_j`` (``c`` the network's team
weights). This is the yardstick for what VDN / G-VDN *should* learn with a given network, in
the game given as ``SwitchOptions`` (only its step cost and step limit matter; the paper's game
by default): pass the options the runs were trained with.

Why it cannot drift from the env: successors are computed from ``gvdn.switch``'s own tables
(``NEXT_CELL``, ``GOAL_CELLS``) with the env's sequential move rule, and the tests replay the
plans in ``Switch`` and compare rewards.

Per crossing order (see :mod:`gvdn_lab.crossing` for the definition of crossing), the same DP runs
on states augmented with (agents crossed so far, order still to come), which gives the best
plan that crosses in exactly that order; every agent must have crossed by the step limit.

**Ties.** The DP is lexicographic: first the team value; among plans within ``TIE_TOL`` of it,
the largest plain (unweighted) sum of the agents' discounted returns, so an agent the team
does not weight still goes as fast as the others allow; remaining ties go to the successor
state with the smallest code (agent 0's cell varying fastest) and, within one successor, to
the canonical joint action (each agent's actual move, NOOP for agents that stay).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from gvdn.errors import GvdnError
from gvdn.relational import RelationalNetwork
from gvdn.switch import (
    AGENT_NAMES,
    COLS,
    DEFAULT_OPTIONS,
    DOWN,
    GOAL_CELLS,
    GOAL_REWARD,
    LEFT,
    N_CELLS,
    NEXT_CELL,
    NOOP,
    OPEN_CELLS,
    RIGHT,
    START_CELLS,
    UP,
    SwitchOptions,
    cell_rc,
)
from gvdn_lab.crossing import crossing_order, crossing_steps, goal_side_mask

TIE_TOL = 1e-9
"""Two plan values closer than this are a tie (in the paper's game, sums of at most 200 terms of size <= 20)."""

Order = tuple[str, ...]

_ACTION_OF_DELTA = {0: NOOP, COLS: DOWN, -1: LEFT, -COLS: UP, 1: RIGHT}


@dataclass(frozen=True)
class Plan:
    """One joint plan from the start state, as the env would play it.

    ``actions`` (T, n): joint action per step (T = the step the last agent arrives, or the limit);
    ``positions`` (T + 1, n) of (row, col), entry 0 the start; ``rewards`` (n,) each agent's
    undiscounted episode reward (rounded to 1e-9 to hide float noise); ``returns`` (n,) each
    agent's discounted return ``sum_t gamma^t r_j``; ``value`` ``sum_t gamma^t r_team`` =
    ``returns @ team_weights``; ``order`` the crossing order (colour names), with
    ``crossing_steps`` / ``arrival_steps`` the step (1-based) each agent crossed / reached its
    goal, None if never.
    """

    order: Order
    rewards: tuple[float, ...]
    actions: tuple[tuple[int, ...], ...]
    value: float
    returns: tuple[float, ...]
    positions: tuple[tuple[tuple[int, int], ...], ...]
    crossing_steps: tuple[int | None, ...]
    arrival_steps: tuple[int | None, ...]
    team_weights: tuple[float, ...]
    gamma: float

    @property
    def n_agents(self) -> int:
        return len(self.rewards)

    @property
    def team_reward(self) -> float:
        """Undiscounted weighted team reward ``sum_j c_j R_j``."""
        return float(np.dot(self.rewards, self.team_weights))


# ---------------------------------------------------------------------------------------
# Joint transition tables (one per agent count, network-independent)
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Tables:
    """All joint states and their distinct successors, as a CSR list.

    ``states`` (S, n) cells; ``starts`` (S,) first entry of each state; entries (E total):
    ``succ`` (E,) successor state, ``codes`` (E, n) reward code per agent, ``actions`` (E, n)
    canonical joint action, ``cross`` (E,) bitmask of agents that enter their goal-side room
    on that transition; ``goal_side`` (S, n), ``all_done`` (S,) bool; ``start`` start state.
    """

    n_agents: int
    states: np.ndarray
    starts: np.ndarray
    row_of: np.ndarray
    succ: np.ndarray
    codes: np.ndarray
    actions: np.ndarray
    cross: np.ndarray
    goal_side: np.ndarray
    all_done: np.ndarray
    start: int


def _encode(cells: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Cells (..., n) -> integer code, base 15 over open-cell indices, agent 0 fastest."""
    n = cells.shape[-1]
    return (lut[cells].astype(np.int64) * (len(OPEN_CELLS) ** np.arange(n))).sum(-1)


@functools.lru_cache(maxsize=3)
def _tables(n_agents: int) -> _Tables:
    """Build the joint transition table for ``n_agents`` (cached: ~0.5 s for 4 agents)."""
    n = n_agents
    open_cells = np.array(OPEN_CELLS)
    lut = np.full(N_CELLS, -1, dtype=np.int64)
    lut[open_cells] = np.arange(len(open_cells))
    states = np.array(list(itertools.permutations(open_cells, n)), dtype=np.int64)
    codes_of_state = _encode(states, lut)
    order = np.argsort(codes_of_state)  # state index = rank of its code
    states, codes_of_state = states[order], codes_of_state[order]
    goals = GOAL_CELLS[:n]
    done = states == goals

    # Each agent's intended moves: NOOP, then every move into an open cell; a done agent's
    # action is ignored (NOOP only). Moves into walls equal NOOP, so they are left out.
    options = np.full((N_CELLS, 5), NOOP, dtype=np.int64)
    n_options = np.zeros(N_CELLS, dtype=np.int64)
    for c in OPEN_CELLS:
        moves = [NOOP] + [a for a in range(4) if NEXT_CELL[c, a] >= 0]
        options[c, : len(moves)] = moves
        n_options[c] = len(moves)
    k = np.where(done, 1, n_options[states])
    group_key = (k * 6 ** np.arange(n)).sum(1)
    keys, group = np.unique(group_key, return_inverse=True)

    rows_all, succ_codes_all = [], []
    for g in range(len(keys)):
        rows = np.flatnonzero(group == g)
        combos = np.indices(tuple(k[rows[0]])).reshape(n, -1).T  # (P, n)
        here = states[rows]  # (G, n)
        new = np.repeat(here[:, None, :], len(combos), axis=1)  # (G, P, n)
        for i in range(n):  # the env's rule: one agent at a time, in index order
            target = NEXT_CELL[here[:, i][:, None], options[here[:, i][:, None], combos[None, :, i]]]
            free = target >= 0
            for j in range(n):
                if j != i:
                    free &= target != new[:, :, j]
            new[:, :, i] = np.where(free, target, new[:, :, i])
        succ_codes = np.sort(_encode(new, lut), axis=1)
        first = np.ones(succ_codes.shape, dtype=bool)
        first[:, 1:] = succ_codes[:, 1:] != succ_codes[:, :-1]
        rows_all.append(np.broadcast_to(rows[:, None], succ_codes.shape)[first])
        succ_codes_all.append(succ_codes[first])
    row_of = np.concatenate(rows_all)
    succ_code = np.concatenate(succ_codes_all)
    by_row = np.lexsort((succ_code, row_of))
    row_of, succ_code = row_of[by_row], succ_code[by_row]
    succ = np.searchsorted(codes_of_state, succ_code)
    assert np.array_equal(codes_of_state[succ], succ_code)
    starts = np.searchsorted(row_of, np.arange(len(states)))

    before, after = states[row_of], states[succ]
    was_done = before == goals
    codes = np.where(was_done, 0, np.where(after == goals, 2, 1)).astype(np.int8)
    delta = after - before
    actions = np.full(delta.shape, NOOP, dtype=np.int8)
    for d, a in _ACTION_OF_DELTA.items():
        actions[delta == d] = a
    goal_side = goal_side_mask(states % COLS, n)
    entered = goal_side[succ] & ~goal_side[row_of]
    cross = (entered * (1 << np.arange(n))).sum(1).astype(np.int64)
    start = int(np.searchsorted(codes_of_state, _encode(START_CELLS[:n], lut)))
    tables = _Tables(n, states, starts, row_of.astype(np.int64), succ.astype(np.int64), codes, actions, cross,
                     goal_side, done.all(1), start)
    for arr in (states, starts, tables.row_of, tables.succ, codes, actions, cross, goal_side):
        arr.setflags(write=False)
    return tables


# ---------------------------------------------------------------------------------------
# The DP, on the plain state graph or on the order-augmented one
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Graph:
    """A decision graph over rows (plain states, or (label, state) pairs).

    ``starts`` / ``counts`` (R,) first entry and number of entries per row; per entry (E,):
    ``target`` (row, or R for "forbidden"), ``base`` (the _Tables entry it stands for, None
    when entries are the _Tables entries themselves); ``terminal`` (R,) value after the last
    step (0, or -inf where an order is left unfinished); ``state`` (R,) each row's plain state.
    """

    starts: np.ndarray
    counts: np.ndarray
    target: np.ndarray
    base: np.ndarray | None
    terminal: np.ndarray
    state: np.ndarray


@functools.lru_cache(maxsize=3)
def _plain_graph(n_agents: int) -> _Graph:
    t = _tables(n_agents)
    s = len(t.states)
    return _Graph(t.starts, np.diff(np.append(t.starts, len(t.succ))), t.succ, None, np.zeros(s), np.arange(s))


def _labels(n: int) -> list[tuple[int, tuple[int, ...]]]:
    """(crossed bitmask, agent indices still to cross, in order): 65 labels for 4 agents."""
    labels = []
    for mask in range(1 << n):
        rest = [j for j in range(n) if not mask >> j & 1]
        labels += [(mask, perm) for perm in itertools.permutations(rest)]
    return labels


@functools.lru_cache(maxsize=3)
def _order_graph(n_agents: int) -> tuple[_Graph, dict[tuple[int, ...], int]]:
    """The plain graph augmented with the crossing order, and each full order's start row.

    A row (label, state) exists when the agents not yet crossed are not in their goal-side
    room. A transition that makes agents cross for the first time leads to the label with
    them removed from the front of the pending order, or is forbidden if they are not next.
    About 0.5 M rows and 35 M entries for 4 agents (~1 GB).
    """
    t = _tables(n_agents)
    n, s = n_agents, len(t.states)
    labels = _labels(n)
    index = {lab: i for i, lab in enumerate(labels)}
    next_label = np.full((len(labels), 1 << n), -1, dtype=np.int64)
    for li, (mask, pending) in enumerate(labels):
        for event in range(1 << n):
            new = [j for j in range(n) if event >> j & 1 and not mask >> j & 1]
            if not new:
                next_label[li, event] = li
            elif tuple(new) == pending[: len(new)]:
                next_label[li, event] = index[(mask | sum(1 << j for j in new), pending[len(new):])]
    pos = np.full((len(labels) + 1, s), -1, dtype=np.int64)  # last line: "forbidden"
    consistent, n_rows = [], 0
    for li, (mask, _) in enumerate(labels):
        pending_bits = np.array([not mask >> j & 1 for j in range(n)])
        ok = ~(t.goal_side & pending_bits).any(1)
        pos[li, ok] = n_rows + np.arange(ok.sum())
        n_rows += int(ok.sum())
        consistent.append(ok)
    pos[-1] = n_rows
    next_label[next_label < 0] = len(labels)
    targets, bases, states, terminal = [], [], [], []
    for li, (mask, pending) in enumerate(labels):
        base = np.flatnonzero(consistent[li][t.row_of])
        nxt = next_label[li][t.cross[base] & ~mask]
        targets.append(pos[nxt, t.succ[base]])
        bases.append(base.astype(np.int32))
        states.append(np.flatnonzero(consistent[li]))
        terminal.append(np.full(len(states[-1]), -np.inf if pending else 0.0))
    target = np.concatenate(targets)
    assert (target >= 0).all()
    state = np.concatenate(states)
    counts = np.diff(np.append(t.starts, len(t.succ)))[state]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    graph = _Graph(starts, counts, target, np.concatenate(bases), np.concatenate(terminal), state)
    order_rows = {pending: int(pos[index[(0, pending)], t.start]) for mask, pending in labels if mask == 0}
    return graph, order_rows


def _solve(graph: _Graph, r1: np.ndarray, r2: np.ndarray, gamma: float,
           horizon: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Lexicographic backward induction: the chosen entry per row for each step, and the
    primary value (R,) of each row with ``horizon`` steps to go.

    ``r1``/``r2`` (E,) primary/secondary reward per entry. Element h of the policy list is
    the policy with h + 1 steps to go; once an iteration leaves both value functions
    unchanged every earlier step has the same policy, so the list may be shorter than
    ``horizon`` (about 30 iterations instead of 50 here).
    """
    v1, v2 = graph.terminal.copy(), graph.terminal.copy()
    policies: list[np.ndarray] = []
    row_of = np.repeat(np.arange(len(graph.starts)), graph.counts)
    # Preallocated work arrays: fresh ones of this size would page-fault on every iteration.
    q1, floor, mask = np.empty(len(row_of)), np.empty(len(row_of)), np.empty(len(row_of), dtype=bool)
    for _ in range(horizon):
        ext1, ext2 = np.append(v1, -np.inf), np.append(v2, -np.inf)
        np.take(gamma * ext1, graph.target, out=q1, mode="clip")  # indices are valid; clip avoids buffering
        q1 += r1
        m1 = np.maximum.reduceat(q1, graph.starts)
        # Rows that cannot finish their order keep their first entry; ties only matter elsewhere.
        np.take(np.where(np.isfinite(m1), m1 - TIE_TOL, np.inf), row_of, out=floor, mode="clip")
        near = np.flatnonzero(np.greater_equal(q1, floor, out=mask))
        near_rows = row_of[near]
        q2 = r2[near] + gamma * ext2[graph.target[near]]
        seg = np.flatnonzero(np.r_[True, near_rows[1:] != near_rows[:-1]])
        m2 = np.maximum.reduceat(q2, seg)
        best = q2 >= np.repeat(m2, np.diff(np.append(seg, len(near)))) - TIE_TOL
        best_entries, best_rows = near[best], near_rows[best]
        first = np.r_[True, best_rows[1:] != best_rows[:-1]]
        choice = graph.starts.copy()
        choice[best_rows[first]] = best_entries[first]
        new1 = q1[choice]
        new2 = r2[choice] + gamma * ext2[graph.target[choice]]
        policies.append(choice)
        converged = np.array_equal(new1, v1) and np.array_equal(new2, v2)
        v1, v2 = new1, new2
        if converged:
            break
    return policies, v1


def _rollout(graph: _Graph, policies: list[np.ndarray], row: int, tables: _Tables, horizon: int) -> list[int]:
    """The entries a plan takes from ``row``, until every agent is done or time is up."""
    entries = []
    for t in range(horizon):
        if tables.all_done[graph.state[row]]:
            break
        entry = int(policies[min(horizon - 1 - t, len(policies) - 1)][row])
        entries.append(entry)
        row = int(graph.target[entry])
        if row >= len(graph.starts):
            raise AssertionError("plan took a forbidden transition")
    return entries


def _reward_of_code(game: SwitchOptions) -> np.ndarray:
    """Reward of one agent on one step, by code: 0 already done, 1 the step cost, 2 reached the goal."""
    return np.array([0.0, game.step_cost, GOAL_REWARD])


def _plan_from_entries(tables: _Tables, base_entries: list[int], c: np.ndarray, gamma: float,
                       game: SwitchOptions) -> Plan:
    n = tables.n_agents
    cells = [tables.states[tables.start]] + [tables.states[tables.succ[e]] for e in base_entries]
    step_rewards = np.array([_reward_of_code(game)[tables.codes[e]] for e in base_entries]).reshape(-1, n)
    discounts = gamma ** np.arange(len(base_entries))
    returns = discounts @ step_rewards
    rewards = step_rewards.sum(0)
    arrived = [np.flatnonzero(tables.codes[base_entries, j] == 2) if base_entries else [] for j in range(n)]
    cells_arr = np.array(cells)
    return Plan(
        order=crossing_order(cells_arr, n),
        rewards=tuple(round(float(r), 9) for r in rewards),
        actions=tuple(tuple(int(a) for a in tables.actions[e]) for e in base_entries),
        value=float(returns @ c),
        returns=tuple(float(r) for r in returns),
        positions=tuple(tuple(cell_rc(x) for x in row) for row in cells_arr),
        crossing_steps=crossing_steps(cells_arr, n),
        arrival_steps=tuple(int(a[0]) + 1 if len(a) else None for a in arrived),
        team_weights=tuple(float(x) for x in c),
        gamma=gamma,
    )


def _check(network: RelationalNetwork | np.ndarray, gamma: float) -> np.ndarray:
    if not 0.0 <= gamma <= 1.0 or math.isnan(gamma):
        raise GvdnError(f"gamma must lie in [0, 1], got {gamma}")
    c = network.team_weights if isinstance(network, RelationalNetwork) else np.asarray(network, dtype=np.float64)
    if c.ndim != 1 or not 2 <= len(c) <= len(AGENT_NAMES):
        raise GvdnError(f"team weights must be a vector of 2-4 numbers, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise GvdnError("team weights must be finite numbers")
    return c


def _rewards(tables: _Tables, c: np.ndarray, game: SwitchOptions) -> tuple[np.ndarray, np.ndarray]:
    per_agent = _reward_of_code(game)[tables.codes]  # (E, n)
    return per_agent @ c, per_agent.sum(1)


def _game(options: SwitchOptions) -> SwitchOptions:
    """The part of ``options`` the planner depends on (step cost, step limit): one cache entry per game."""
    if not isinstance(options, SwitchOptions):
        raise GvdnError(f"options must be a gvdn.switch.SwitchOptions, got {type(options).__name__}")
    return SwitchOptions(step_cost=options.step_cost, max_steps=options.max_steps)


@functools.lru_cache(maxsize=128)
def _optimal_plan_cached(c: tuple[float, ...], gamma: float, game: SwitchOptions) -> Plan:
    cv = np.array(c)
    tables = _tables(len(c))
    graph = _plain_graph(len(c))
    r1, r2 = _rewards(tables, cv, game)
    policies, _ = _solve(graph, r1, r2, gamma, game.max_steps)
    entries = _rollout(graph, policies, tables.start, tables, game.max_steps)
    return _plan_from_entries(tables, entries, cv, gamma, game)


def optimal_plan(network: RelationalNetwork | np.ndarray, *, gamma: float = 0.99,
                 options: SwitchOptions = DEFAULT_OPTIONS) -> Plan:
    """The centrally optimal joint plan of Switch for ``network`` from the start state.

    ``network``: a RelationalNetwork (only its team weights c (n,) matter) or c itself;
    ``options``: the game (its step cost and step limit), the paper's by default.
    Exact: backward induction over every joint state and all steps (ties as in the
    module docstring). 4 agents: ~2.5 s the first time (0.6 s of it the DP, the rest the
    joint transition table, built once per agent count), cached per team weights and game afterwards.
    """
    c = _check(network, gamma)
    return _optimal_plan_cached(tuple(float(x) for x in c), float(gamma), _game(options))


@functools.lru_cache(maxsize=128)  # small results; the big cached object is _order_graph
def _plans_by_order_cached(c: tuple[float, ...], gamma: float, game: SwitchOptions) -> dict[Order, Plan]:
    cv = np.array(c)
    tables = _tables(len(c))
    graph, order_rows = _order_graph(len(c))
    r1, r2 = _rewards(tables, cv, game)
    policies, values = _solve(graph, r1[graph.base], r2[graph.base], gamma, game.max_steps)
    plans = {}
    for pending, row in order_rows.items():
        if values[row] == -np.inf:
            continue  # infeasible: no plan crosses in this order within the time limit
        entries = _rollout(graph, policies, row, tables, game.max_steps)
        base = [int(graph.base[e]) for e in entries]
        plan = _plan_from_entries(tables, base, cv, gamma, game)
        assert plan.order == tuple(AGENT_NAMES[j] for j in pending), (plan.order, pending)
        plans[plan.order] = plan
    return plans


def best_plans_by_order(network: RelationalNetwork | np.ndarray, *, gamma: float = 0.99,
                        options: SwitchOptions = DEFAULT_OPTIONS) -> dict[Order, Plan]:
    """The best plan for each feasible crossing order of the game ``options``, best first.

    Every agent must have crossed by the step limit; orders no plan can achieve are absent. Sorted
    by value (then the tie rules of the module docstring, then the order's agent indices).
    Exact DP over (crossed agents, pending order, state): ~65x the plain state space for 4
    agents, so it takes tens of seconds there the first time; cached per team weights and game.
    """
    c = _check(network, gamma)
    plans = _plans_by_order_cached(tuple(float(x) for x in c), float(gamma), _game(options))
    return dict(sorted(plans.items(), key=lambda kv: (-round(kv[1].value / TIE_TOL), -sum(kv[1].returns),
                                                      [AGENT_NAMES.index(x) for x in kv[0]])))


@dataclass(frozen=True)
class OrderRanking:
    """How the crossing orders compare for one network.

    ``plans``: best plan per feasible order, best first (the first is the optimum's order);
    ``margin``: optimum value minus the best value of any other order (inf if there is no
    other); ``unique``: margin > TIE_TOL, i.e. the optimal order is unique up to float ties;
    ``tied``: the orders whose value is within TIE_TOL of the optimum's.
    """

    plans: dict[Order, Plan]
    margin: float
    unique: bool
    tied: tuple[Order, ...]

    @property
    def best(self) -> Plan:
        return next(iter(self.plans.values()))


def rank_orders(network: RelationalNetwork | np.ndarray, *, gamma: float = 0.99,
                options: SwitchOptions = DEFAULT_OPTIONS) -> OrderRanking:
    """Compare every crossing order's best plan with the optimum (see :func:`best_plans_by_order`)."""
    plans = best_plans_by_order(network, gamma=gamma, options=options)
    optimum = optimal_plan(network, gamma=gamma, options=options)
    if optimum.order in plans:  # the tie-break of the plain DP decides among tied orders
        plans = {optimum.order: plans[optimum.order]} | plans
    values = [p.value for p in plans.values()]
    if values and abs(values[0] - optimum.value) > 1e-7:
        raise AssertionError(f"order DP ({values[0]}) and plain DP ({optimum.value}) disagree")
    margin = values[0] - max(values[1:]) if len(values) > 1 else math.inf
    tied = tuple(o for o, p in plans.items() if values[0] - p.value <= TIE_TOL)
    return OrderRanking(plans, margin, margin > TIE_TOL, tied)


def clear_caches() -> None:
    """Free the cached tables (the 4-agent per-order graph holds about 1.5 GB) and results."""
    for cached in (_tables, _plain_graph, _order_graph, _optimal_plan_cached, _plans_by_order_cached):
        cached.cache_clear()
