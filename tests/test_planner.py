"""The exact planner: the paper's facts, replay in the real env, the tables against VecSwitch."""

from __future__ import annotations

import numpy as np
import pytest

from gvdn import RelationalNetwork, Switch, VecSwitch
from gvdn.errors import GvdnError
from gvdn.planner import TIE_TOL, _tables, best_plans_by_order, optimal_plan, rank_orders
from gvdn.switch import GOAL_CELLS, GOAL_REWARD
from gvdn_lab.crossing import crossing_order, crossing_steps

R, B, G, Y = "red", "blue", "green", "yellow"

# (network, optimal crossing order, rewards in agent index order red, blue, green, yellow)
FACTS = [
    ("fig2a", (R, B), (4.4, 3.9)),
    ("fig2b", (B, R), (3.8, 4.4)),
    ("fig2c", (R, B), (4.4, 3.9)),
    ("fig2d", (R, G, B), (4.4, 3.7, 4.3)),
    ("fig2e", (R, G, B), (4.4, 3.7, 4.3)),
    ("fig2f", (B, G, R), (3.7, 4.4, 3.9)),
    ("fig2g", (G, B, R), (3.2, 3.8, 4.4)),
    ("fig2i", (Y, B, G, R), (3.5, 4.2, 3.7, 4.4)),
]


def replay(plan, n_agents: int) -> tuple[np.ndarray, list]:
    """Play ``plan.actions`` in the real Switch; returns summed rewards (n,) and positions."""
    env = Switch(n_agents=n_agents)
    env.reset()
    total, positions = np.zeros(n_agents), [tuple(env.positions)]
    discounted = 0.0
    for t, action in enumerate(plan.actions):
        _, rewards, _, _, _ = env.step(action)
        total += rewards
        discounted += plan.gamma**t * float(rewards @ np.array(plan.team_weights))
        positions.append(tuple(env.positions))
    assert env.agent_done.all(), "the plan must end the episode"
    assert discounted == pytest.approx(plan.value, abs=1e-9)
    return total, positions


@pytest.mark.parametrize(("preset", "order", "rewards"), FACTS)
def test_paper_facts(preset, order, rewards):
    net = RelationalNetwork.preset(preset)
    plan = optimal_plan(net)
    assert plan.order == order
    assert plan.rewards == pytest.approx(rewards, abs=1e-9)
    total, positions = replay(plan, net.n_agents)
    assert total == pytest.approx(rewards, abs=1e-9)
    assert positions == list(plan.positions)
    assert crossing_order(positions) == order


def test_vdn2_red_first_strictly_better_than_blue_first():
    ranking = rank_orders(RelationalNetwork.vdn(2))
    assert list(ranking.plans) == [(R, B), (B, R)]
    red_first, blue_first = ranking.plans[(R, B)], ranking.plans[(B, R)]
    assert red_first.rewards == pytest.approx((4.4, 3.9))
    assert blue_first.rewards == pytest.approx((3.8, 4.4))
    assert red_first.team_reward - blue_first.team_reward == pytest.approx(0.1)
    assert ranking.unique and ranking.tied == ((R, B),)
    assert ranking.margin == pytest.approx(red_first.value - blue_first.value)
    for plan in ranking.plans.values():
        total, _ = replay(plan, 2)
        assert total == pytest.approx(plan.rewards)


@pytest.mark.parametrize("preset", ["fig2b", "fig2d", "fig2f", "fig2g"])
def test_best_plan_per_order_is_consistent(preset):
    net = RelationalNetwork.preset(preset)
    plans = best_plans_by_order(net)
    assert len(plans) == 6 if net.n_agents == 3 else len(plans) == 2  # every order is feasible
    values = [p.value for p in plans.values()]
    assert values == sorted(values, reverse=True)
    assert values[0] == pytest.approx(optimal_plan(net).value, abs=1e-9)
    for order, plan in plans.items():
        assert plan.order == order
        total, positions = replay(plan, net.n_agents)
        assert total == pytest.approx(plan.rewards)
        assert crossing_order(positions) == order
        assert plan.value == pytest.approx(float(np.dot(plan.returns, net.team_weights)))


def test_zero_weight_agent_still_goes_as_fast_as_allowed():
    # fig2g without red's self-loop gives red no weight at all; the tie rule (plain sum of returns)
    # still sends red across.
    net = RelationalNetwork.from_string("R->B, R->G, B->B, B->G, G->G", warn=False)
    assert net.team_weights[0] == 0
    plan = optimal_plan(net)
    assert plan.arrival_steps[0] is not None and plan.rewards[0] == pytest.approx(3.2)


def test_constant_weights_scale_value_not_plan():
    base = optimal_plan(np.ones(3))
    scaled = optimal_plan(np.full(3, 2.5))
    assert scaled.actions == base.actions
    assert scaled.value == pytest.approx(2.5 * base.value)


def test_gamma_one_maximizes_undiscounted_team_reward():
    plan = optimal_plan(RelationalNetwork.vdn(2), gamma=1.0)
    assert plan.value == pytest.approx(plan.team_reward) and plan.team_reward == pytest.approx(8.3)


def test_bad_gamma_is_a_user_error():
    with pytest.raises(GvdnError, match="gamma"):
        optimal_plan(RelationalNetwork.vdn(2), gamma=1.5)


@pytest.mark.parametrize("n_agents", [2, 3, 4])
def test_transition_table_matches_vecswitch(n_agents):
    """Every listed successor is what VecSwitch does with the canonical action, and VecSwitch
    with random actions never leaves the listed successors."""
    t = _tables(n_agents)
    rng = np.random.default_rng(n_agents)
    rows = rng.choice(len(t.states), size=min(len(t.states), 3000), replace=False)
    counts = np.diff(np.append(t.starts, len(t.succ)))
    entries = np.concatenate([np.arange(t.starts[r], t.starts[r] + counts[r]) for r in rows])
    for actions, expect in ((t.actions[entries], t.succ[entries]), (None, None)):
        states = t.states[t.row_of[entries]] if actions is not None else t.states[rows]
        if actions is None:
            actions = rng.integers(0, 5, size=(len(states), n_agents))
        vec = VecSwitch(len(states), n_agents=n_agents)
        vec.cells[:] = states
        vec.done[:] = states == GOAL_CELLS[:n_agents]
        vec._occupied[:] = False  # the test sets the env's private occupancy grid to match
        vec._occupied[np.arange(len(states))[:, None], states] = True
        _, rewards, _, _ = vec.step(actions)
        if expect is not None:
            np.testing.assert_array_equal(vec.cells, t.states[expect])
            codes = t.codes[entries]
            expected_rewards = np.select([codes == 0, codes == 1], [0.0, -0.1], GOAL_REWARD)
            np.testing.assert_allclose(rewards, expected_rewards)
        else:
            index = {tuple(cells): i for i, cells in enumerate(t.states.tolist())}
            for state_row, cells in zip(rows, vec.cells.tolist(), strict=True):
                succ = t.succ[t.starts[state_row]: t.starts[state_row] + counts[state_row]]
                assert index[tuple(cells)] in set(succ.tolist())
    assert len(t.states) == {2: 15 * 14, 3: 15 * 14 * 13, 4: 32760}[n_agents]


@pytest.fixture(scope="module")
def vdn4_ranking():
    return rank_orders(RelationalNetwork.vdn(4))


@pytest.mark.slow
def test_four_agents_every_order_and_the_optimum(vdn4_ranking):
    plans = vdn4_ranking.plans
    assert len(plans) == 24
    best = vdn4_ranking.best
    assert best.order == optimal_plan(RelationalNetwork.vdn(4)).order
    assert vdn4_ranking.margin > TIE_TOL
    for order in [best.order, (Y, B, G, R), (R, B, G, Y)]:
        total, positions = replay(plans[order], 4)
        assert total == pytest.approx(plans[order].rewards)
        assert crossing_order(positions) == order


def test_crossing_order_definition():
    # red (left to right) crosses on step 2, blue (right to left) on step 3; cells and (row, col) agree.
    trace_rc = [[(1, 3), (1, 5)], [(1, 4), (1, 5)], [(1, 5), (0, 5)], [(1, 6), (1, 4)], [(0, 6), (1, 1)]]
    trace_cells = [[r * 7 + c for r, c in step] for step in trace_rc]
    assert crossing_steps(trace_rc) == (2, 4)
    assert crossing_order(trace_rc) == crossing_order(trace_cells) == (R, B)
    assert crossing_steps(trace_cells) == (2, 4)
    assert crossing_steps(trace_rc[:3]) == (2, None)
    assert crossing_order(trace_rc[:3]) == (R,)  # blue has not crossed yet: left out
    with pytest.raises(ValueError, match="shape"):
        crossing_order(np.zeros((3, 2, 3)))
    with pytest.raises(ValueError, match="expected 3"):
        crossing_order(trace_rc, n_agents=3)


def test_plan_crossing_steps_match_order():
    plan = optimal_plan(RelationalNetwork.preset("fig2i"))
    steps = [plan.crossing_steps[["red", "blue", "green", "yellow"].index(a)] for a in plan.order]
    assert steps == sorted(steps) and len(set(steps)) == 4
    assert all(c < a for c, a in zip(plan.crossing_steps, plan.arrival_steps, strict=True))
