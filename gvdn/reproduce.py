"""The paper's six experiments (nine Table I columns), trained, scored and compared in one place.

``reproduce(out, ...)`` trains the 2-, 3- and 4-agent groups as three batched run folders
(in two worker processes, one per core), then writes Table I beside the paper's values,
crossing orders per seed, the exact optimum per column, and Figs. 3-5.

"After training completed" means here: the final policy's greedy episode (the game is
deterministic, so one greedy episode is the policy's exact return). The mean of the last
ten greedy tests (the last ``10 * test_every`` episodes) is reported beside it as a stability check.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gvdn.checkpoint import atomic_write_json, atomic_write_text, load_npz
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError
from gvdn.evaluate import greedy_rollout
from gvdn.experiment import RunFolder, mean_ci
from gvdn.parallel import train_parallel
from gvdn.planner import best_plans_by_order, optimal_plan
from gvdn.policy import load_policy
from gvdn.relational import RelationalNetwork
from gvdn.switch import AGENT_NAMES
from gvdn.trainer import Run


@dataclass(frozen=True)
class Column:
    """One column of the paper's Table I."""

    name: str
    """Column title, e.g. ``VDN-2`` or ``fig2b``."""
    preset: str
    paper: tuple[tuple[float, float], ...]
    """The paper's (mean, 95 % CI) per agent, red, blue, green, yellow."""
    paper_order: tuple[str, ...]
    """The crossing order (a prefix) the paper describes for this network; empty for VDN."""
    figure: str


COLUMNS = (
    Column("VDN-2", "fig2a", ((4.10, 0.19), (4.15, 0.15)), (), "fig3"),
    Column("fig2b", "fig2b", ((3.80, 0.00), (4.40, 0.00)), ("blue",), "fig3"),
    Column("fig2c", "fig2c", ((4.39, 0.02), (3.86, 0.06)), ("red",), "fig3"),
    Column("VDN-3", "fig2d", ((4.38, 0.04), (3.66, 0.04), (4.35, 0.02)), (), "fig4"),
    Column("fig2e", "fig2e", ((4.40, 0.00), (3.70, 0.00), (4.30, 0.00)), ("red", "green", "blue"), "fig4"),
    Column("fig2f", "fig2f", ((3.75, 0.03), (4.40, 0.00), (3.76, 0.07)), ("blue",), "fig4"),
    Column("fig2g", "fig2g", ((3.13, 0.03), (3.78, 0.02), (4.40, 0.00)), ("green", "blue", "red"), "fig4"),
    Column("VDN-4", "fig2h", ((3.70, 0.34), (3.78, 0.25), (3.77, 0.36), (3.80, 0.30)), (), "fig5"),
    Column("fig2i", "fig2i", ((3.43, 0.29), (3.61, 0.17), (3.54, 0.23), (4.34, 0.09)), ("yellow", "blue"), "fig5"),
)
GROUPS = {2: "agents-2", 3: "agents-3", 4: "agents-4"}


def _group_runs(n_agents: int, seeds: int, columns: tuple[Column, ...]) -> list[Run]:
    nets = [RelationalNetwork.preset(c.preset) for c in columns]
    return [Run(net, s) for net in nets if net.n_agents == n_agents for s in range(seeds)]


def group_jobs(out: Path, seeds: int) -> list[tuple[Path, list[Run]]]:
    """The run folders of a reproduction: one per agent count, with every column's seeds."""
    groups = {n: _group_runs(n, seeds, COLUMNS) for n in GROUPS}
    return [(out / GROUPS[n], runs) for n, runs in groups.items() if runs]


def train_groups(out: Path, config: TrainConfig, *, seeds: int, resume: bool, workers: int = 2,
                 on_progress: Callable[[int], None] | None = None, backend: str = "local",
                 ray_address: str | None = None) -> bool:
    """Train every agent-count group in ``workers`` processes (or Ray tasks, ``backend="ray"``);
    True when all finished.

    ``on_progress(run_episodes)`` is called as work is done. The first Ctrl-C lets every
    worker finish its episode and save a checkpoint; ``resume`` continues from there.
    """
    jobs = group_jobs(out, seeds)
    for folder, _ in jobs:
        if not resume and RunFolder(folder).checkpoint.exists():
            raise GvdnError(f"{out} already holds a reproduction: pass --resume to continue it")
    report = None if on_progress is None else lambda _job, added, _test: on_progress(added)
    return train_parallel(jobs, config, workers=workers, resume=resume, on_progress=report, backend=backend,
                          ray_address=ray_address)


# ---- scoring ---------------------------------------------------------------------------------


def _column_runs(out: Path, column: Column) -> tuple[RelationalNetwork, RunFolder, dict, dict, list[int]]:
    """A column's network, its group folder, that folder's metrics and header, and its runs' indices."""
    net = RelationalNetwork.preset(column.preset)
    folder = RunFolder(out / GROUPS[net.n_agents])
    metrics, meta = load_npz(folder.metrics, kind="metrics")
    index = [k for k, r in enumerate(meta["runs"]) if r["network"]["label"] == column.preset]
    return net, folder, metrics, meta, index


def score_column(out: Path, column: Column, config: TrainConfig) -> dict[str, Any]:
    """Everything Table I and the optimum comparison need for one column, from its run folder.

    The optimum is that of the game ``config`` trained in (its step cost and step limit)."""
    net, folder, metrics, meta, index = _column_runs(out, column)
    policies = [load_policy(folder.policy(k)) for k in index]
    if any(p.options != config.options for p in policies):
        raise GvdnError(f"{folder.path}: its policies were trained in another game than {config.options}")
    episodes = [greedy_rollout(p.act, n_envs=1, n_agents=net.n_agents, options=p.options) for p in policies]
    rewards = np.stack([e.totals[0] for e in episodes])
    orders = [e.order(0) for e in episodes]
    returns = np.array([e.team_return(net, gamma=config.gamma)[0] for e in episodes])
    plan = optimal_plan(net, gamma=config.gamma, options=config.options)
    by_order = best_plans_by_order(net, gamma=config.gamma, options=config.options)
    mean, ci = mean_ci(rewards)
    last10 = metrics["test_rewards"][index][:, -10:].mean(axis=1)
    return {
        "column": column.name, "preset": column.preset, "network": net.to_string(),
        "agents": list(net.names), "seeds": [meta["runs"][k]["seed"] for k in index],
        "mean": mean.tolist(), "ci95": np.nan_to_num(ci).tolist(),
        "last10_mean": last10.mean(axis=0).tolist(),
        "paper_mean": [m for m, _ in column.paper], "paper_ci95": [c for _, c in column.paper],
        "collective_mean": float(rewards.sum(axis=1).mean()),
        "paper_collective": float(sum(m for m, _ in column.paper)),
        "per_seed": [{"seed": meta["runs"][k]["seed"], "rewards": rewards[i].round(3).tolist(),
                      "order": list(orders[i]), "team_return": round(float(returns[i]), 4),
                      "order_optimal": bool(abs(by_order[orders[i]].value - returns[i]) < 1e-6)
                      if orders[i] in by_order else False}
                     for i, k in enumerate(index)],
        "paper_order": list(column.paper_order),
        "paper_order_fraction": float(np.mean([o[: len(column.paper_order)] == column.paper_order for o in orders])),
        "optimum": {"order": list(plan.order), "rewards": list(plan.rewards), "value": plan.value},
        "optimum_order_fraction": float(np.mean([o == tuple(plan.order) for o in orders])),
        "optimality_gap_mean": float(np.mean(plan.value - returns)),
    }


def _fmt(mean: float, ci: float) -> str:
    return f"{mean:.2f}±{ci:.2f}"


def _count(k: int, score: dict[str, Any]) -> str:
    return f"{k}/{len(score['seeds'])}"


def table_markdown(scores: list[dict[str, Any]]) -> str:
    """Table I: ours beside the paper's, per column and agent, plus orders and the optimum."""
    head = ["", *[s["column"] for s in scores]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for j, agent in enumerate(AGENT_NAMES):
        cells = []
        for s in scores:
            if j < len(s["agents"]):
                cells.append(f"{_fmt(s['mean'][j], s['ci95'][j])} ({_fmt(s['paper_mean'][j], s['paper_ci95'][j])})")
            else:
                cells.append("—")
        lines.append(f"| {agent} ours (paper) | " + " | ".join(cells) + " |")
    for j, agent in enumerate(AGENT_NAMES):
        cells = [f"{s['mean'][j] - s['paper_mean'][j]:+.2f}" if j < len(s["agents"]) else "—" for s in scores]
        lines.append(f"| {agent} difference | " + " | ".join(cells) + " |")
    rows = {
        "collective ours (paper)": lambda s: f"{s['collective_mean']:.2f} ({s['paper_collective']:.2f})",
        "paper's order": lambda s: "→".join(a[0].upper() for a in s["paper_order"]) or "any",
        "seeds in paper's order": lambda s: _count(round(s["paper_order_fraction"] * len(s["seeds"])), s),
        "exact optimum order": lambda s: "→".join(a[0].upper() for a in s["optimum"]["order"]),
        "optimum rewards": lambda s: ", ".join(f"{x:.1f}" for x in s["optimum"]["rewards"]),
        "seeds in optimum order": lambda s: _count(round(s["optimum_order_fraction"] * len(s["seeds"])), s),
        "seeds optimal for their order": lambda s: _count(sum(d["order_optimal"] for d in s["per_seed"]), s),
        "optimality gap (mean)": lambda s: f"{s['optimality_gap_mean']:.3f}",
    }
    for title, f in rows.items():
        lines.append(f"| {title} | " + " | ".join(f(s) for s in scores) + " |")
    return "\n".join(lines)


def table_csv(scores: list[dict[str, Any]]) -> str:
    """Table I as CSV: one row per column and agent, plus the collective reward."""
    rows = ["column,agent,mean,ci95,last10_mean,paper_mean,paper_ci95,difference"]
    for s in scores:
        for j, agent in enumerate(s["agents"]):
            rows.append(f"{s['column']},{agent},{s['mean'][j]:.4f},{s['ci95'][j]:.4f},{s['last10_mean'][j]:.4f},"
                        f"{s['paper_mean'][j]:.2f},{s['paper_ci95'][j]:.2f},{s['mean'][j] - s['paper_mean'][j]:.4f}")
        rows.append(f"{s['column']},collective,{s['collective_mean']:.4f},,,{s['paper_collective']:.2f},,"
                    f"{s['collective_mean'] - s['paper_collective']:.4f}")
    return "\n".join(rows) + "\n"


def orders_csv(scores: list[dict[str, Any]]) -> str:
    """Every seed's crossing order, rewards and team return, beside the paper's and the optimum's order."""
    rows = ["column,seed,order,rewards,team_return,order_optimal,paper_order,optimum_order"]
    for s in scores:
        for d in s["per_seed"]:
            rows.append(f"{s['column']},{d['seed']},{'-'.join(d['order'])},{' '.join(map(str, d['rewards']))},"
                        f"{d['team_return']},{d['order_optimal']},{'-'.join(s['paper_order'])},"
                        f"{'-'.join(s['optimum']['order'])}")
    return "\n".join(rows) + "\n"


# ---- figures ---------------------------------------------------------------------------------

_COLOURS = {"red": "tab:red", "blue": "tab:blue", "green": "tab:green", "yellow": "goldenrod", "collective": "black"}
_TITLES = {"fig3": "Two-agent experiments", "fig4": "Three-agent experiments", "fig5": "Four-agent experiments"}


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Moving average along the last axis (same length; shorter windows at the start)."""
    c = np.cumsum(np.pad(x, [(0, 0)] * (x.ndim - 1) + [(1, 0)]), axis=-1)
    idx = np.arange(1, x.shape[-1] + 1)
    lo = np.maximum(idx - window, 0)
    return (c[..., idx] - c[..., lo]) / (idx - lo)


def plot_figures(out: Path, *, window: int = 50) -> list[Path]:
    """Figs. 3-5: per experiment, each agent's training reward (mean line, shaded 95 % band over
    seeds, smoothed over ``window`` episodes) and greedy test rewards (solid), plus the collective."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for fig_name in ("fig3", "fig4", "fig5"):
        cols = [c for c in COLUMNS if c.figure == fig_name]
        if not cols:
            continue
        fig, axes = plt.subplots(1, len(cols), figsize=(4.2 * len(cols), 3.4), sharey=True, squeeze=False)
        for ax, column in zip(axes[0], cols, strict=True):
            net, _, metrics, _, index = _column_runs(out, column)
            train = metrics["train_rewards"][index]  # (S, E, N)
            test = metrics["test_rewards"][index]  # (S, T, N)
            episodes = np.arange(1, train.shape[1] + 1)
            series = {a: (train[:, :, j], test[:, :, j]) for j, a in enumerate(net.names)}
            series["collective"] = (train.sum(axis=2), test.sum(axis=2))
            for name, (tr, te) in series.items():
                smooth = _smooth(tr, window)
                mean, ci = mean_ci(smooth)
                colour = _COLOURS[name]
                ax.fill_between(episodes, mean - np.nan_to_num(ci), mean + np.nan_to_num(ci), color=colour,
                                alpha=0.18, linewidth=0)
                ax.plot(episodes, mean, color=colour, alpha=0.45, linewidth=0.8)
                ax.plot(metrics["test_episodes"], te.mean(axis=0), color=colour, linewidth=1.6,
                        label=name if ax is axes[0][0] else None)
            kind = "VDN" if net.is_self_interest else f"G-VDN, Fig. 2({column.preset[-1]})"
            ax.set_title(f"{column.name}: {kind}", fontsize=10)
            ax.set_xlabel("episode")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("reward")
        fig.legend(loc="lower center", ncol=5, fontsize=8, frameon=False)
        fig.suptitle(f"{_TITLES[fig_name]}: training (shaded: mean ± 95 % CI, {window}-episode average) "
                     "and greedy test rewards (solid)", fontsize=10)
        fig.tight_layout(rect=(0, 0.08, 1, 0.95))
        path = out / f"{fig_name}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def write_report(out: Path, config: TrainConfig, seconds: float | None) -> list[dict[str, Any]]:
    """Score every column from its run folder; write table1.md/.csv/.json, orders.csv and the figures."""
    scores = [score_column(out, c, config) for c in COLUMNS]
    md = table_markdown(scores)
    atomic_write_json(out / "table1.json", {"columns": scores, "seconds": seconds, "config": config.to_dict()})
    atomic_write_text(out / "table1.md", md + "\n")
    atomic_write_text(out / "table1.csv", table_csv(scores))
    atomic_write_text(out / "orders.csv", orders_csv(scores))
    plot_figures(out)
    return scores
