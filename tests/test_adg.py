"""The dependency graph of a grid plan: hand-made traces (following, crossing paths, swaps), and every
shipped policy and optimal plan."""

from __future__ import annotations

import numpy as np
import pytest

from gvdn import RelationalNetwork, load_policy
from gvdn.errors import GvdnError
from gvdn.relational import PRESETS
from gvdn_lab.adg import build_graph
from sim2real.plan import PlanPolicy, play_grid


def _edges(graph) -> set[tuple[str, str, tuple[int, int]]]:
    """(waiting move, the move it waits for, the cell) for every edge."""
    return {(d.after.name, d.before.name, d.cell) for d in graph.edges}


def test_following_into_the_cell_a_leader_leaves_is_one_edge() -> None:
    # red leads east along the corridor, blue follows one cell behind, in the same grid steps
    trace = [[(1, 2), (1, 1)], [(1, 3), (1, 2)], [(1, 4), (1, 3)]]
    graph = build_graph(trace)
    assert [[(m.src, m.dst, m.step) for m in ms] for ms in graph.moves] == [
        [((1, 2), (1, 3), 1), ((1, 3), (1, 4), 2)],
        [((1, 1), (1, 2), 1), ((1, 2), (1, 3), 2)],
    ]
    assert _edges(graph) == {("blue#0", "red#0", (1, 2)), ("blue#1", "red#1", (1, 3))}
    assert graph.edges[0].describe() == "blue waits until red has left (1, 2)"
    order = [m.name for m in graph.topological_order()]
    assert order.index("red#0") < order.index("blue#0") and order.index("red#1") < order.index("blue#1")


def test_waits_and_noops_are_not_moves_and_earlier_occupants_are_waited_for() -> None:
    # red crosses (1, 3) first and goes on; blue waits two steps, then takes (1, 3) long after red left it
    trace = [[(1, 2), (0, 5)], [(1, 3), (0, 5)], [(1, 4), (0, 5)], [(1, 5), (0, 5)], [(1, 6), (0, 5)],
             [(1, 6), (1, 5)], [(1, 6), (1, 4)], [(1, 6), (1, 3)]]
    graph = build_graph(trace)
    assert len(graph.moves[0]) == 4 and len(graph.moves[1]) == 3  # NOOP steps are no nodes
    assert _edges(graph) == {("blue#0", "red#3", (1, 5)), ("blue#1", "red#2", (1, 4)),
                             ("blue#2", "red#1", (1, 3))}


def test_only_the_latest_departure_of_a_robot_is_kept() -> None:
    # red visits (1, 3) twice; blue enters it after red's second departure: one edge, to that departure
    trace = [[(1, 3), (1, 5)], [(1, 2), (1, 5)], [(1, 3), (1, 5)], [(1, 2), (1, 5)],
             [(1, 2), (1, 4)], [(1, 2), (1, 3)]]
    graph = build_graph(trace)
    (dep,) = graph.deps[(1, 1)]
    assert dep.before.name == "red#2" and dep.before.step == 3 and dep.cell == (1, 3)
    assert (1, 0) not in graph.deps  # blue's move into (1, 4): nobody was there before


def test_a_swap_is_a_cycle_and_is_refused() -> None:
    with pytest.raises(GvdnError, match="cycle"):
        build_graph([[(1, 2), (1, 3)], [(1, 3), (1, 2)]])


def test_a_chain_is_ordered_and_a_rotation_is_a_cycle() -> None:
    # three robots in an L, each stepping into the cell the next one leaves: a chain, the last goes first
    chain = build_graph([[(0, 0), (0, 1), (1, 1)], [(0, 1), (1, 1), (1, 0)]])
    assert [m.name for m in chain.topological_order()] == ["green#0", "blue#0", "red#0"]
    # four robots round a 2 x 2 square in one step: each waits for the next, for ever
    with pytest.raises(GvdnError, match="cycle"):
        build_graph([[(0, 0), (0, 1), (1, 1), (1, 0)], [(0, 1), (1, 1), (1, 0), (0, 0)]])


@pytest.mark.parametrize(("trace", "message"), [
    ([[(1, 2), (1, 2)]], "share a cell"),
    ([[(1, 1), (0, 0)], [(1, 3), (0, 0)]], "jumps"),
    (np.zeros((3, 2)), "shape"),
])
def test_traces_that_are_not_plans_are_refused(trace, message: str) -> None:
    with pytest.raises(GvdnError, match=message):
        build_graph(trace)


@pytest.mark.parametrize("graph", sorted(PRESETS))
def test_every_shipped_policy_and_optimal_plan_has_an_acyclic_graph(graph: str) -> None:
    for policy in (load_policy(graph), PlanPolicy.optimal(RelationalNetwork.preset(graph))):
        plan = play_grid(policy)
        dag = build_graph(plan.trace)
        moves = [m for ms in dag.moves for m in ms]
        assert len(dag.topological_order()) == len(moves) == sum(
            int((plan.trace[t] != plan.trace[t - 1]).any(axis=1).sum()) for t in range(1, len(plan.trace)))
        for d in dag.edges:  # each edge points back in plan time to the leaving robot's departure
            assert d.before.step <= d.after.step and d.before.robot != d.after.robot and d.before.src == d.after.dst
