"""What a sweep writes for people: the markdown table, the CSV and the plot."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np

from sim2real.sweep.config import SweepConfig


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None else format(x, fmt)


def _p(r: dict[str, Any] | None, ci: bool = False) -> str:
    if r is None:
        return "-"
    text = f"{100 * r['rate']:.1f} %"
    return text + (f" [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}]" if ci else "")


def safe_period_line(config: SweepConfig, safe: dict[str, float | None]) -> str:
    """``smallest safe period: moderate 4 s, harsh none of those tried (4, 5)``."""
    tried = [m.step_period for m in config.modes if m.execution == "period"]
    if not tried:
        return "smallest safe period: no period:P mode was tried"
    parts = [f"{lv} {p:g} s" if p is not None else f"{lv} none of those tried ({', '.join(f'{t:g}' for t in tried)})"
             for lv, p in safe.items()]
    return "smallest safe period (no contact, no clearance violation, no stall in any trial): " + "; ".join(parts)


def markdown(config: SweepConfig, cells: list[dict[str, Any]], safe: dict[str, float | None], command: str,
             graph: str) -> str:
    """The sweep's table (one row per cell), the smallest safe period and the command that made it."""
    head = ["mode", "level", "trials", "completed", "collision [95 % CI]", "robot-robot [95 % CI]", "near miss",
            "stall", "divergence", "order agrees", "makespan p50 / p95 s", "min clearance p5 m", "late moves"]
    rows = [[c["mode"], c["level"], str(c["trials"]), str(c["completed"]), _p(c["collision"], True),
             _p(c["robot_robot_collision"], True), _p(c["near_miss"]), _p(c["stall"]), _p(c["divergence"]),
             _p(c["order_agrees"]), f"{_f(c['makespan_p50'], '.1f')} / {_f(c['makespan_p95'], '.1f')}",
             _f(c["min_clearance_p5"], ".3f"), _p(c["late_move"])] for c in cells]
    lines = [f"# Physics sweep: {graph}, {config.trials} trials per cell (seeds {config.seed}.."
             f"{config.seed + config.trials - 1}, the same in every cell)", "",
             "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", safe_period_line(config, safe), "",
              "Rates are of trials (collision: >= 1 contact; near miss: a clearance below 5 cm; late moves: >= 1 "
              "move done after its slot); makespan over completed trials; clearance: the smaller of robot-robot and "
              "robot-wall per trial.", "", "Made by:", "", f"    {command}", ""]
    return "\n".join(lines)


CSV_COLUMNS = ("mode", "level", "trials", "completed", "collision_rate", "collision_lo", "collision_hi",
               "robot_robot_rate", "robot_robot_lo", "robot_robot_hi", "clearance_violation_rate", "near_miss_rate",
               "stall_rate", "divergence_rate", "order_agrees_rate", "late_move_rate", "makespan_p50",
               "makespan_p95", "min_clearance_p5", "worst_trial")


def to_csv(cells: list[dict[str, Any]]) -> str:
    """One row per cell; rates as fractions."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for c in cells:
        late = c["late_move"]
        w.writerow([c["mode"], c["level"], c["trials"], c["completed"],
                    c["collision"]["rate"], *c["collision"]["ci95"],
                    c["robot_robot_collision"]["rate"], *c["robot_robot_collision"]["ci95"],
                    c["clearance_violation"]["rate"], c["near_miss"]["rate"], c["stall"]["rate"],
                    c["divergence"]["rate"], c["order_agrees"]["rate"], "" if late is None else late["rate"],
                    *("" if c[k] is None else c[k] for k in ("makespan_p50", "makespan_p95", "min_clearance_p5")),
                    c["worst_trial"]])
    return buf.getvalue()


def plot(config: SweepConfig, cells: list[dict[str, Any]], graph: str) -> bytes:
    """PNG: collision rate (Wilson error bars), stall rate and makespan p50 / p95 by mode, a colour per level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes, levels = [m.label for m in config.modes], [lv.label for lv in config.levels]
    by = {(c["mode"], c["level"]): c for c in cells}
    x = np.arange(len(modes))
    width = 0.8 / len(levels)
    fig, axes = plt.subplots(1, 3, figsize=(4 + 1.6 * len(modes) * 3, 4.2))
    for j, lv in enumerate(levels):
        off = x - 0.4 + width * (j + 0.5)
        colour = f"C{j}"
        col = [by[(m, lv)]["collision"] for m in modes]
        rate = np.array([r["rate"] for r in col])
        err = np.array([[r["rate"] - r["ci95"][0] for r in col], [r["ci95"][1] - r["rate"] for r in col]]).clip(0)
        axes[0].bar(off, 100 * rate, width, yerr=100 * err, capsize=3, color=colour, label=lv)
        axes[1].bar(off, [100 * by[(m, lv)]["stall"]["rate"] for m in modes], width, color=colour, label=lv)
        p50 = [np.nan if by[(m, lv)]["makespan_p50"] is None else by[(m, lv)]["makespan_p50"] for m in modes]
        p95 = [np.nan if by[(m, lv)]["makespan_p95"] is None else by[(m, lv)]["makespan_p95"] for m in modes]
        axes[2].bar(off, p50, width, color=colour, label=f"{lv} p50")
        axes[2].scatter(off, p95, color=colour, marker="v", edgecolor="k", zorder=3, label=f"{lv} p95")
    for ax, title, unit in zip(axes, ("collision rate (95 % Wilson)", "stall rate", "makespan (completed)"),
                               ("% of trials", "% of trials", "s"), strict=True):
        ax.set_xticks(x, modes)
        ax.set_title(title)
        ax.set_ylabel(unit)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[:2]:
        ax.set_ylim(0, max(5.0, 1.1 * ax.get_ylim()[1]))
    axes[2].legend(fontsize="small")
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{graph}: {config.trials} trials per cell")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
