"""Network design: relational weights that make a chosen crossing order the exact optimum.

The paper leaves choosing the relational network to the designer (its future work). Here
it is a linear program. For each crossing order sigma let ``G^sigma`` (n,) be the agents'
discounted returns in sigma's best plan. That plan is best *for every agent at once*
(an agent's return depends only on when it arrives, and the best plan of an order gets each
agent there as early as the order allows; :func:`check_simultaneous_optimality` verifies this
exactly with one DP per agent), so for any team weights ``c >= 0`` the best value of sigma is
``c @ G^sigma``: linear in c. Making sigma the optimum with the largest margin is then

    maximize m  subject to  c @ (G^sigma - G^tau) >= m  for every other order tau,
                            c_j = sum_i w_ij in [0, n]  (or [1, n] when self-loops are kept),

and weights w_ij in [0, 1] with those column sums always exist. Every answer is checked
against the exact planner before it is returned.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from gvdn.errors import GvdnError
from gvdn.planner import TIE_TOL, Order, Plan, _plans_by_order_cached, optimal_plan, rank_orders
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES, DEFAULT_OPTIONS

_SHORT = {name[0]: name for name in AGENT_NAMES}


@dataclass(frozen=True)
class Design:
    """A designed network and the evidence that it works.

    ``margin``: the optimum's discounted team value minus that of the best other order
    (``runner_up``), from the LP; ``verified_margin``: the same from the exact per-order DP
    on the designed network (None when not re-checked); ``plan``: the designed network's
    optimal plan (its order is ``order``).
    """

    order: Order
    network: RelationalNetwork
    margin: float
    runner_up: Order | None
    plan: Plan
    verified_margin: float | None
    headroom: dict[str, float] | None = None
    """For each agent of zero team weight, the largest weight it can be given (the others unchanged)
    with ``order`` still the optimum (LP values)."""

    @property
    def team_weights(self) -> tuple[float, ...]:
        return tuple(float(x) for x in self.network.team_weights)

    @property
    def unweighted(self) -> tuple[str, ...]:
        """Agents whose reward has zero team weight: the exact optimum holds, but G-VDN gets no
        signal to bring them home, so trained runs may leave them where they start."""
        return tuple(a for a, c in zip(self.network.names, self.team_weights, strict=True) if c <= 0.0)


def parse_order(spec: str | tuple[str, ...] | list[str], *, n_agents: int | None = None) -> Order:
    """``"G,B,R"`` / ``"green, blue, red"`` / a sequence of names -> ``("green", "blue", "red")``.

    Every one of the ``n_agents`` agents (default: as many as listed) must appear exactly once.
    """
    tokens = [t for t in re.split(r"[\s,>-]+", spec.strip())] if isinstance(spec, str) else list(spec)
    tokens = [t for t in tokens if t]
    n = len(tokens) if n_agents is None else n_agents
    if not 2 <= n <= len(AGENT_NAMES):
        raise GvdnError(f"Switch has 2-4 agents, got {n}")
    names = []
    for token in tokens:
        key = token.strip().lower()
        name = _SHORT.get(key, key) if len(key) == 1 else key
        if name not in AGENT_NAMES:
            raise GvdnError(f"unknown agent {token!r} in order (known: R/red, B/blue, G/green, Y/yellow)")
        if name not in AGENT_NAMES[:n]:
            raise GvdnError(f"{name} is not in a {n}-agent game ({', '.join(AGENT_NAMES[:n])})")
        if name in names:
            raise GvdnError(f"{name} appears twice in the order")
        names.append(name)
    missing = [a for a in AGENT_NAMES[:n] if a not in names]
    if missing:
        raise GvdnError(f"the order must list all {n} agents; missing {', '.join(missing)}")
    return tuple(names)


def order_returns(n_agents: int, *, gamma: float = 0.99) -> dict[Order, np.ndarray]:
    """Each feasible order's best-plan discounted returns ``G^sigma`` (n,), best VDN order first.

    Computed once per agent count (equal team weights; any positive weights give the same
    returns, see the module docstring).
    """
    plans = _plans_by_order_cached(tuple([1.0] * n_agents), float(gamma), DEFAULT_OPTIONS)
    return {order: np.array(plan.returns) for order, plan in plans.items()}


def check_simultaneous_optimality(n_agents: int, *, gamma: float = 0.99) -> float:
    """Largest shortfall of any agent's return in an order's best plan from the best return
    that agent can get at all within that order (one exact per-order DP per agent).

    Zero (to float precision) means the best plan of each order is best for every agent at
    once, so order values are linear in the team weights. 4 agents: about a minute.
    """
    joint = order_returns(n_agents, gamma=gamma)
    worst = 0.0
    for j in range(n_agents):
        alone = _plans_by_order_cached(tuple(float(i == j) for i in range(n_agents)), float(gamma),
                                       DEFAULT_OPTIONS)
        if set(alone) != set(joint):
            raise AssertionError("feasible orders depend on the team weights")
        for order, plan in alone.items():
            worst = max(worst, plan.returns[j] - joint[order][j])
    return worst


def weights_for(team_weights: np.ndarray, *, names: tuple[str, ...] | None = None) -> RelationalNetwork:
    """A network with the given column sums ``c`` (n,), each in [0, n]: the self-loop first,
    then edges from the other agents in index order, each weight at most 1."""
    c = np.asarray(team_weights, dtype=np.float64)
    n = len(c)
    w = np.zeros((n, n))
    for j in range(n):
        left = float(c[j])
        for i in [j] + [i for i in range(n) if i != j]:
            w[i, j] = round(min(1.0, max(0.0, left)), 12)  # 1.164 - 1 is 0.16400000000000015, not 0.164
            left -= w[i, j]
        if left > 1e-9:
            raise GvdnError(f"team weight {c[j]:g} of {AGENT_NAMES[j]} exceeds {n}")
    return RelationalNetwork(w, names=names, warn=False)


def _solve_lp(gains: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[float, np.ndarray]:
    """max m s.t. gains @ c >= m (one row per rival order), lower <= c <= upper.

    Then, among maximal-margin solutions, the smallest total weight (fewest edges)."""
    n = gains.shape[1]
    a_ub = np.hstack([-gains, np.ones((len(gains), 1))])  # m - gains @ c <= 0
    bounds = [(float(lo), float(hi)) for lo, hi in zip(lower, upper, strict=True)] + [(None, None)]
    first = linprog(np.r_[np.zeros(n), -1.0], A_ub=a_ub, b_ub=np.zeros(len(gains)), bounds=bounds, method="highs")
    if not first.success:
        raise AssertionError(f"design LP failed: {first.message}")
    best = -first.fun
    if best <= TIE_TOL:
        return best, first.x[:n]
    floor = best * (1 - 1e-7)
    second = linprog(np.r_[np.ones(n), 0.0], A_ub=a_ub, b_ub=np.zeros(len(gains)),
                     bounds=[*bounds[:-1], (floor, None)], method="highs")
    return (best, second.x[:n]) if second.success else (best, first.x[:n])


def design_stages(*, verify_margin: bool = True) -> int:
    """How many times ``design_network`` calls its ``progress`` (one per exact solve)."""
    return 3 if verify_margin else 2


def design_network(order: str | Order, *, n_agents: int | None = None, gamma: float = 0.99,
                   self_loops: bool = False, verify_margin: bool = True,
                   progress: Callable[[str], None] | None = None) -> Design:
    """Weights in [0, 1] that make ``order`` the exact optimum with the largest margin.

    ``self_loops``: keep every agent's self-loop at weight 1 (each agent cares about itself).
    ``verify_margin``: re-run the exact per-order DP on the result (4 agents: ~20 s); the
    optimal plan is always re-checked. ``progress(stage)`` is called before each exact solve
    (``design_stages`` of them; 4 agents take about a minute in all). Raises GvdnError when no
    network can do it.
    """
    say = progress or (lambda stage: None)
    if not (isinstance(gamma, int | float) and 0 < gamma < 1):
        raise GvdnError(f"gamma must lie in (0, 1), got {gamma}")
    target = parse_order(order, n_agents=n_agents)
    n = len(target)
    say("every order's best plan (exact per-order DP)")
    table = order_returns(n, gamma=gamma)
    label = ", ".join(target)
    if target not in table:
        raise GvdnError(f"no plan crosses in the order {label} within {DEFAULT_OPTIONS.max_steps} steps")
    rivals = [o for o in table if o != target]
    gains = np.array([table[target] - table[o] for o in rivals])
    lower = np.ones(n) if self_loops else np.zeros(n)
    margin, c = _solve_lp(gains, lower, np.full(n, float(n)))
    if margin <= TIE_TOL:
        slack = gains @ c
        binding = [rivals[k] for k in np.flatnonzero(slack <= margin + 1e-9)][:3]
        loops = " with every self-loop kept" if self_loops else ""
        raise GvdnError(
            f"no relational network with weights in [0, 1]{loops} makes {label} the unique optimum "
            f"(best achievable margin {margin:.4g}, against {' / '.join(', '.join(o) for o in binding)})")
    # Round for readability, to 3 decimals if that keeps 99.9 % of the margin, else to 6.
    for decimals in (3, 6):
        rounded = np.clip(np.round(c, decimals), lower, n)
        if (gains @ rounded).min() >= margin * (1 - 1e-3):
            break
    network = weights_for(rounded)
    values = {o: float(table[o] @ network.team_weights) for o in table}
    runner_up = max(rivals, key=lambda o: values[o]) if rivals else None
    margin = values[target] - values[runner_up] if runner_up else math.inf
    say("the designed network's optimal plan (exact DP)")
    plan = optimal_plan(network, gamma=gamma)
    if plan.order != target or abs(plan.value - values[target]) > 1e-7:
        raise AssertionError(f"exact planner disagrees with the LP: optimum {plan.order} value {plan.value}, "
                             f"LP predicts {target} value {values[target]}")
    verified = None
    if verify_margin:
        say("re-checking the margin over every order (exact per-order DP)")
        ranking = rank_orders(network, gamma=gamma)
        verified = ranking.margin
        if ranking.best.order != target or abs(verified - margin) > 1e-7:
            raise AssertionError(f"exact per-order DP disagrees with the LP: {ranking.best.order}, margin {verified}")
    headroom = {}
    gaps = gains @ network.team_weights  # the target's lead over each rival
    for j in np.flatnonzero(network.team_weights <= 0.0):
        slope = gains[:, j]  # d(gap)/d(c_j), per rival
        falling = slope < 0
        headroom[AGENT_NAMES[j]] = float(min(gaps[falling] / -slope[falling], default=float(n)))
    return Design(target, network, margin, runner_up, plan, verified, headroom)
