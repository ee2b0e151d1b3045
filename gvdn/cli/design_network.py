"""``design-network``: relational weights that make a chosen crossing order the exact optimum.

Example: ``design-network --agents 3 --order G,B,R`` prints the network (edge string, parses
back with ``RelationalNetwork.parse``), its margin over the runner-up order and the rewards
of the resulting optimal plan. Exit 0 on success, 2 with ``error: ...`` when no network can.
"""

from __future__ import annotations

import argparse
import json
import sys

from gvdn.cli.common import ArgumentParser, progress_bar, run_cli
from gvdn.design import design_network, design_stages


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="design-network",
        description="Find relational weights in [0, 1] that make a crossing order the exact optimum of Switch, "
                    "with the largest margin over every other order (linear program, checked by the exact planner).")
    parser.add_argument("--order", required=True, help="crossing order, e.g. G,B,R or green,blue,red")
    parser.add_argument("--agents", type=int, default=None, help="number of agents (default: as many as listed)")
    parser.add_argument("--gamma", type=float, default=0.99, help="discount of the team value [default: 0.99]")
    parser.add_argument("--self-loops", action="store_true", help="keep every agent's self-loop at weight 1")
    parser.add_argument("--quick", action="store_true",
                        help="skip re-checking the margin with the exact per-order DP (tens of seconds for 4 agents)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with progress_bar(total=design_stages(verify_margin=not args.quick), desc="design-network", unit="solve",
              file=sys.stderr, leave=False, disable=args.json or None) as bar:
        started = [False]

        def stage(text: str) -> None:
            """The previous solve is done; the next one begins."""
            if started[0]:
                bar.update()
            started[0] = True
            bar.set_description(text)

        design = design_network(args.order, n_agents=args.agents, gamma=args.gamma, self_loops=args.self_loops,
                                verify_margin=not args.quick, progress=stage)
    net, plan = design.network, design.plan
    for agent in design.unweighted:
        room = (design.headroom or {}).get(agent, 0.0)
        print(f"warning: {agent} has zero team weight: the order is the exact optimum, but G-VDN gets no signal "
              f"to bring {agent} home; a self-loop of {agent} up to {room:.3f} keeps the order", file=sys.stderr)
    if args.json:
        print(json.dumps({
            "order": list(design.order), "network": net.to_string(), "weights": net.weights.tolist(),
            "team_weights": list(design.team_weights), "margin": design.margin,
            "verified_margin": design.verified_margin, "unweighted": list(design.unweighted),
            "headroom": design.headroom,
            "runner_up": list(design.runner_up) if design.runner_up else None,
            "rewards": dict(zip(net.names, plan.rewards, strict=True)), "value": plan.value, "gamma": args.gamma,
        }, indent=2))
        return 0
    print(f"order:        {', '.join(design.order)}")
    print(f"network:      {net.to_string()}")
    print("team weights: " + ", ".join(f"{a} {c:g}" for a, c in zip(net.names, design.team_weights, strict=True)))
    runner = ", ".join(design.runner_up) if design.runner_up else "none"
    print(f"margin:       {design.margin:.4f} (discounted team value, gamma {args.gamma:g}) over {runner}")
    print("rewards:      " + ", ".join(f"{a} {r:.2f}" for a, r in zip(net.names, plan.rewards, strict=True))
          + f" (undiscounted; team value {plan.value:.4f})")
    if design.verified_margin is not None:
        print(f"verified:     exact DP over all orders gives margin {design.verified_margin:.4f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point: ``run`` with bad input reported as one ``error:`` line and exit status 2."""
    return run_cli(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
