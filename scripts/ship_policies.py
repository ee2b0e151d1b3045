"""Copy one trained policy per preset into ``gvdn/policies/`` from finished run folders.

    python scripts/ship_policies.py results/paper [runs/fig2i-more ...]

Every ``policies/run-K.npz`` under the given folders (``reproduce-paper`` or ``train-grid``
outputs) is replayed greedily; for each preset it ships the policy that follows the exact
optimum's crossing order with the best discounted team return (lowest seed among equals),
and records where it came from: the command, the seed, rewards, order and team return.
``load_policy("fig2i")`` then loads it, and ``tests/test_shipped_policies.py`` replays it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gvdn.checkpoint import atomic_write_json, atomic_write_text
from gvdn.evaluate import greedy_rollout
from gvdn.experiment import RunFolder
from gvdn.planner import optimal_plan
from gvdn.policy import GridPolicy, load_policy, save_policy
from gvdn.relational import PRESETS, RelationalNetwork

TARGET = Path(__file__).resolve().parents[1] / "gvdn" / "policies"


def candidates(folders: list[Path]) -> dict[str, list[dict]]:
    """Per preset label, every trained policy found with its greedy outcome."""
    found: dict[str, list[dict]] = {}
    for folder in folders:
        for path in sorted(folder.glob("**/policies/run-*.npz")):
            policy = load_policy(path)
            label = policy.network.label
            if label not in PRESETS or policy.network != RelationalNetwork.preset(label):
                continue
            episode = greedy_rollout(policy.act, n_envs=1, n_agents=policy.n_agents, options=policy.options)
            command = RunFolder(path.parents[1]).read_config().provenance["command"]
            found.setdefault(label, []).append({
                "path": path, "policy": policy, "command": command, "seed": policy.meta["seed"],
                "rewards": episode.totals[0].round(4).tolist(), "order": list(episode.order(0)),
                "team_return": float(episode.team_return(policy.network, gamma=0.99)[0])})
    return found


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folders", type=Path, nargs="+", help="run folders to take policies from")
    args = p.parse_args()
    found = candidates(args.folders)
    index, missing = {}, []
    for preset in PRESETS:
        plan = optimal_plan(RelationalNetwork.preset(preset))
        good = [c for c in found.get(preset, []) if c["order"] == list(plan.order)]
        if not found.get(preset):
            missing.append(preset)
            continue
        # No seed in the optimum's order: ship the best team return and say so in its record.
        best = max(good or found[preset], key=lambda c: (round(c["team_return"], 9), -c["seed"]))
        shipped = {"command": best["command"], "source": str(best["path"]), "seed": best["seed"],
                   "rewards": best["rewards"], "order": best["order"], "team_return": round(best["team_return"], 4),
                   "optimum": {"order": list(plan.order), "rewards": list(plan.rewards), "value": plan.value},
                   "candidates": len(found.get(preset, [])), "in_optimum_order": len(good),
                   "follows_optimum": bool(good)}
        policy: GridPolicy = best["policy"]
        save_policy(TARGET / f"{preset}.npz",
                    GridPolicy(policy.params, policy.network, policy.options, {**policy.meta, "shipped": shipped}))
        index[preset] = shipped
        print(f"{preset}: seed {best['seed']} ({len(good)}/{shipped['candidates']} in the optimum's order), "
              f"order {'-'.join(best['order'])}, rewards {best['rewards']}"
              + ("" if good else f"  NOT the optimum's order {'-'.join(plan.order)}"))
    atomic_write_json(TARGET / "index.json", index)
    lines = ["# Shipped policies", "", "One trained policy per preset, picked by `python scripts/ship_policies.py` "
             "among the seeds of the runs below: the seed that follows the exact optimum's crossing order with "
             "the best team return; where no seed does, the best team return (marked *not optimum order*).", "",
             "| preset | made by | seed | crossing order | rewards | team return | "
             "seeds in optimum order |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {k} | `{v['command']}` | {v['seed']} | {' → '.join(v['order'])}"
              f"{'' if v['follows_optimum'] else ' (*not optimum order*)'} | "
              f"{', '.join(f'{x:.1f}' for x in v['rewards'])} | {v['team_return']:.3f} | "
              f"{v['in_optimum_order']}/{v['candidates']} |" for k, v in index.items()]
    atomic_write_text(TARGET / "README.md", "\n".join(lines) + "\n")
    if missing:
        print(f"no trained policy at all for: {', '.join(missing)}")


if __name__ == "__main__":
    main()
