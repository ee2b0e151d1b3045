"""Network design: the linearity it relies on, the paper's orders, impossible orders, the CLI."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from gvdn import RelationalNetwork
from gvdn.cli.design_network import main
from gvdn.design import (
    check_simultaneous_optimality,
    design_network,
    design_stages,
    order_returns,
    parse_order,
    weights_for,
)
from gvdn.errors import GvdnError
from gvdn.planner import best_plans_by_order, optimal_plan, rank_orders

SLOW = os.environ.get("GVDN_SLOW") == "1"


@pytest.mark.parametrize("n_agents", [2, 3] + ([4] if SLOW else []))
def test_best_plan_of_each_order_is_best_for_every_agent(n_agents):
    assert check_simultaneous_optimality(n_agents) == pytest.approx(0.0, abs=1e-12)


def test_order_values_are_linear_in_team_weights():
    table = order_returns(3)
    rng = np.random.default_rng(0)
    for c in [*rng.uniform(0, 3, size=(3, 3)), np.array([0.0, 2.0, 3.0])]:
        plans = best_plans_by_order(c)
        assert set(plans) == set(table)
        for order, plan in plans.items():
            assert plan.value == pytest.approx(float(table[order] @ c), abs=1e-9)


# The paper's orders (fig2f and fig2i: the exact optimum's full order for those presets).
PAPER_ORDERS = [("fig2b", "B,R"), ("fig2c", "R,B"), ("fig2e", "R,G,B"), ("fig2f", "B,G,R"), ("fig2g", "G,B,R"),
                ("fig2i", "Y,B,G,R")]


@pytest.mark.slow
@pytest.mark.parametrize(("preset", "spec"), PAPER_ORDERS)
def test_design_makes_the_papers_orders_optimal(preset, spec):
    order = parse_order(spec)
    n = len(order)
    design = design_network(spec, verify_margin=n < 4 or SLOW)
    assert design.order == order
    assert optimal_plan(design.network).order == order
    assert design.plan.order == order and design.margin > 1e-3
    assert ((design.network.weights >= 0) & (design.network.weights <= 1)).all()
    if design.verified_margin is not None:
        assert design.verified_margin == pytest.approx(design.margin, abs=1e-9)
    # The paper's own network is one candidate, so the designed margin is at least as large.
    paper = RelationalNetwork.preset(preset)
    paper_values = {o: float(g @ paper.team_weights) for o, g in order_returns(n).items()}
    paper_margin = paper_values[order] - max(v for o, v in paper_values.items() if o != order)
    assert paper_margin > 0
    assert design.margin >= paper_margin - 1e-9
    if n < 4:
        assert rank_orders(paper).margin == pytest.approx(paper_margin, abs=1e-9)


def test_green_blue_red_needs_reds_self_loop_gone():
    with pytest.raises(GvdnError, match=r"no relational network .* self-loop kept makes green, blue, red"):
        design_network("G,B,R", self_loops=True)
    assert design_network("G,B,R", verify_margin=False).network.team_weights[0] == 0


def test_self_loops_are_kept_when_asked():
    design = design_network("B,R", self_loops=True)
    assert (np.diag(design.network.weights) == 1).all()
    assert design.plan.order == ("blue", "red")


@pytest.mark.parametrize(("spec", "n", "message"), [
    ("G,B", 3, "missing red"),
    ("R,R,B", None, "twice"),
    ("R,B,Y", 3, "not in a 3-agent game"),
    ("R,X", None, "unknown agent"),
    ("R", None, "2-4 agents"),
])
def test_bad_orders(spec, n, message):
    with pytest.raises(GvdnError, match=message):
        parse_order(spec, n_agents=n)


def test_parse_order_forms():
    assert parse_order("green, blue, red") == parse_order("G>B>R") == parse_order(["g", "b", "r"]) == (
        "green", "blue", "red")


def test_weights_for_has_the_column_sums():
    c = np.array([0.0, 2.5, 1.0])
    net = weights_for(c)
    np.testing.assert_allclose(net.team_weights, c)
    assert net.weights[1, 1] == 1 and net.weights[0, 1] == 1 and net.weights[2, 1] == 0.5
    with pytest.raises(GvdnError, match="exceeds"):
        weights_for(np.array([0.0, 2.5]))


def test_cli_prints_a_network_that_parses_back(capsys):
    assert main(["--agents", "3", "--order", "G,B,R", "--quick"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("network:"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # red's weight is zero by design
        net = RelationalNetwork.parse(line.split(":", 1)[1].strip(), n_agents=3)
    assert optimal_plan(net).order == ("green", "blue", "red")
    assert "margin:" in out and "red 3.20, blue 3.80, green 4.40" in out
    assert "G->B:0.164," in line  # rounded as designed, not 0.16400000000000015


def test_cli_warns_of_a_zero_weight_agent_with_the_self_loop_that_keeps_the_order(capsys):
    import json

    assert main(["--agents", "3", "--order", "G,B,R"]) == 0
    err = capsys.readouterr().err
    warning = next(line for line in err.splitlines() if line.startswith("warning: "))
    room = float(warning.rsplit("up to ", 1)[1].split()[0])
    assert "red has zero team weight" in warning and room == pytest.approx(0.217, abs=5e-4)
    assert main(["--agents", "3", "--order", "G,B,R", "--quick", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["unweighted"] == ["red"] and record["headroom"]["red"] == pytest.approx(room, abs=5e-4)
    # the headroom is exact: just under it the order holds, just over it green, red, blue wins
    designed = record["network"]
    for w, order in ((room - 0.002, ("green", "blue", "red")), (room + 0.002, ("green", "red", "blue"))):
        assert optimal_plan(RelationalNetwork.parse(f"R->R:{w}, {designed}")).order == order
    assert main(["--order", "B,R", "--self-loops"]) == 0 and "warning" not in capsys.readouterr().err


def test_design_reports_each_exact_solve_to_its_progress_callback():
    stages: list[str] = []
    design_network("B,R", progress=stages.append)
    assert len(stages) == design_stages() == 3 and "re-checking" in stages[-1]
    stages.clear()
    design_network("B,R", verify_margin=False, progress=stages.append)
    assert len(stages) == design_stages(verify_margin=False) == 2


def test_cli_json_and_errors(capsys):
    import json

    assert main(["--order", "B,R", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["order"] == ["blue", "red"] and record["margin"] > 0
    assert record["verified_margin"] == pytest.approx(record["margin"])
    assert main(["--order", "G,B,R", "--self-loops"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no relational network")
    assert main(["--agents", "3", "--order", "G,B"]) == 2


@pytest.mark.parametrize("gamma", [float("nan"), -1.0, 1.0, 2.0])
def test_bad_gamma_is_refused(gamma):
    with pytest.raises(GvdnError, match="gamma must lie in"):
        design_network("G,B,R", n_agents=3, gamma=gamma)
