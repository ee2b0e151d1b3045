"""Evidence for the trainer's defaults: train variants of the config on presets, 10 seeds each,
and score every seed's final greedy policy against the exact optimum.

Usage::

    python scripts/sweep_defaults.py --graph fig2a fig2h --episodes 4000 \
        --variant paper:target_rule=every --variant magym:target_rule=except

Each variant is ``name:key=value,key=value`` over ``TrainConfig`` fields. Results go to
``results/sweep/<variant>/<graph>.json`` and a table is printed; the README quotes it.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import typing
from pathlib import Path

import numpy as np

from gvdn import RelationalNetwork
from gvdn.checkpoint import atomic_write_json
from gvdn.config import TrainConfig
from gvdn.planner import optimal_plan
from gvdn.trainer import BatchTrainer, Run


def parse_variant(text: str) -> tuple[str, dict]:
    name, _, body = text.partition(":")
    hints = typing.get_type_hints(TrainConfig)
    overrides = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        hint = hints[key]
        if hint is bool:
            overrides[key] = value.lower() in ("1", "true", "yes")
        elif hint in (int, float):
            overrides[key] = hint(value)
        elif value.lower() == "none":
            overrides[key] = None
        else:
            try:
                overrides[key] = float(value)
            except ValueError:
                overrides[key] = value
    return name, overrides


def team_return(rewards: np.ndarray, network: RelationalNetwork) -> float:
    return float(rewards @ network.team_weights)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--graph", nargs="+", default=["fig2a"])
    p.add_argument("--variant", action="append", required=True)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("results/sweep"))
    args = p.parse_args()
    rows = []
    for text in args.variant:
        name, overrides = parse_variant(text)
        if args.episodes is not None:
            overrides.setdefault("episodes", args.episodes)
        config = dataclasses.replace(TrainConfig(), **overrides)
        for graph in args.graph:
            net = RelationalNetwork.preset(graph)
            plan = optimal_plan(net, gamma=config.gamma, options=config.options)  # the game this variant trains in
            best = team_return(np.array(plan.rewards), net)
            start = time.perf_counter()
            trainer = BatchTrainer(config, [Run(net, s) for s in range(args.seeds)])
            trainer.train()
            episode = trainer.greedy_episode()
            rewards = episode.totals
            orders = [episode.order(k) for k in range(args.seeds)]
            gaps = [best - team_return(r, net) for r in rewards]
            last = trainer.metrics["test_rewards"][:, -10:].mean(axis=1)
            record = {
                "variant": name, "graph": graph, "overrides": overrides, "config": config.to_dict(),
                "seconds": time.perf_counter() - start, "optimum": {"order": plan.order, "rewards": plan.rewards},
                "rewards": rewards.round(3).tolist(), "orders": orders, "gaps": np.round(gaps, 3).tolist(),
                "last10_test_mean": last.round(3).tolist(),
                "n_optimal": int(sum(abs(g) < 1e-6 for g in gaps)),
                "n_optimum_order": int(sum(tuple(o) == tuple(plan.order) for o in orders)),
                "n_all_reached": int((rewards > 0).all(axis=1).sum()),
            }
            atomic_write_json(args.out / name / f"{graph}.json", record)
            rows.append(record)
            print(f"{name:>18} {graph}: optimal {record['n_optimal']}/{args.seeds}, optimum order "
                  f"{record['n_optimum_order']}/{args.seeds}, all reach goal {record['n_all_reached']}/{args.seeds}, "
                  f"mean {rewards.mean(axis=0).round(2).tolist()}, {record['seconds']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
