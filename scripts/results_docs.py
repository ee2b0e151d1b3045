"""The physics figures of README.md and sim2real/README.md, rendered from the committed result files.

    python scripts/results_docs.py            # rewrite every block from results/physics/
    python scripts/results_docs.py --check    # exit 1 naming each block that differs (a test runs this)

A block is the text between ``<!-- results: NAME -->`` and ``<!-- /results -->``; NAME is one of
``BLOCKS``. Every physics number in the two READMEs lives in such a block, so the docs cannot drift
from the files: a new sweep or table changes the files, and this script the docs. Each block names the
command and versions that made its numbers; the result files record the rest (commit, machine).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim2real.sweep import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
PHYSICS = ROOT / "results" / "physics"
DOCS = (ROOT / "README.md", ROOT / "sim2real" / "README.md")
BLOCK = re.compile(r"(<!-- results: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)


def _load(name: str) -> dict[str, Any]:
    return json.loads((PHYSICS / name).read_text(encoding="utf-8"))


def made_by(provenance: dict[str, Any], source: str) -> str:
    """'made by `command` with MuJoCo 4.1.0, ...; files in source' for a block's footer (the files keep the commit)."""
    v = provenance["versions"]
    return (f"Made by `{provenance['command']}` with MuJoCo {v['mujoco']}, numpy {v['numpy']}, "
            f"Python {v['python']}; every trial in `{source}`.")


def _cells(sweep: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(c["mode"], c["level"]): c for c in sweep["cells"]}


def _count(rate: dict[str, Any], n: int) -> str:
    lo, hi = rate["ci95"]
    return f"{rate['count']}/{n} [{100 * lo:.1f}-{100 * hi:.1f} %]"


def _pooled(cells: list[dict[str, Any]], key: str) -> str:
    """'k of n trials (95 % CI lo-hi %)' over several cells."""
    k, n = sum(c[key]["count"] for c in cells), sum(c["trials"] for c in cells)
    lo, hi = wilson_interval(k, n)
    return f"{k} of {n} trials (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)"


def _span(values: list[float]) -> str:
    """'11' or '11-14': the range of percentages, rounded."""
    lo, hi = f"{min(values):.0f}", f"{max(values):.0f}"
    return lo if lo == hi else f"{lo}-{hi}"


def _sweep_table(sweep: dict[str, Any]) -> str:
    lines = (PHYSICS / Path(sweep["config"]["out"]).name / "sweep.md").read_text(encoding="utf-8").splitlines()
    return "\n".join(line for line in lines if line.startswith("|"))


def block_headline() -> str:
    """README: fig2i under disturbances, the three modes, collisions / near misses / stalls with intervals."""
    sweep = _load("fig2i/sweep.json")
    cells, levels = _cells(sweep), [lv["label"] for lv in sweep["config"]["levels"]]
    rows = ["| execution | " + " | ".join(f"{lv}: collision / near miss / stall, of {sweep['config']['trials']}"
                                          for lv in levels) + " |", "|---|" + "---|" * len(levels)]
    for mode, name in (("adg", "`adg` (default)"), ("barrier", "`barrier`"), ("period:4", "`period:4` (a clock)")):
        parts = []
        for lv in levels:
            c = cells[(mode, lv)]
            parts.append(f"{_count(c['collision'], c['trials'])} / {c['near_miss']['count']} / {c['stall']['count']}")
        rows.append(f"| {name} | " + " | ".join(parts) + " |")
    adg = [cells[("adg", lv)] for lv in levels]
    barrier = [cells[("barrier", lv)] for lv in levels]
    speedup = [100 * (1 - a["makespan_p50"] / b["makespan_p50"]) for a, b in zip(adg, barrier, strict=True)]
    text = [
        "\n".join(rows), "",
        f"With `adg`, robots collided in {_pooled(adg, 'collision')}, came within 5 cm of each other or a wall in "
        f"{_pooled(adg, 'near_miss')} and stalled in {_pooled(adg, 'stall')}; the dependency graph needs no clock "
        f"and its median makespan is {_span(speedup)} % below the barrier's. "
        + made_by(sweep["provenance"], "results/physics/fig2i/trials.jsonl"),
    ]
    return "\n".join(text)


def block_nominal() -> str:
    """sim2real/README: the nominal table and what it shows."""
    doc = _load("nominal/table.json")
    rows = doc["rows"]
    runs = doc["runs"]
    head = ["preset", "crossing order", "grid steps"]
    for r in runs:
        head += [f"{r} makespan", f"{r} min clearance robot / wall", f"{r} verdict"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["preset"], ", ".join(row["crossing_order"]), str(row["grid_steps"])]
        for r in runs:
            x = row["runs"][r]
            makespan = "stalled" if x["makespan"] is None else f"{x['makespan']:.1f} s"
            cells += [makespan, f"{x['min_robot_clearance']:.3f} / {x['min_wall_clearance']:.3f} m", x["verdict"]]
        lines.append("| " + " | ".join(cells) + " |")
    every = [x for row in rows for x in row["runs"].values()]
    smallest = min(min(x["min_robot_clearance"], x["min_wall_clearance"]) for x in every)
    agree = sum(x["verdict"] == "agrees" for x in every)
    contacts = sum(x["collisions"] for x in every)
    sooner = [100 * (1 - r["runs"]["adg"]["makespan"] / r["runs"]["barrier"]["makespan"]) for r in rows]
    slower = [100 * (r["runs"]["adg, tb4-nav2"]["makespan"] / r["runs"]["adg"]["makespan"] - 1) for r in rows]
    best = max(rows, key=lambda r: sooner[rows.index(r)])
    worst = min(rows, key=lambda r: sooner[rows.index(r)])
    lines += [
        "",
        f"- {len(every)} runs ({len(rows)} policies x {len(runs)}): {contacts} contacts, the smallest clearance "
        f"{smallest:.3f} m, and {agree} of {len(every)} agree with the grid.",
        f"- adg's makespan is {min(sooner):.0f} % ({worst['preset']}) to {max(sooner):.0f} % ({best['preset']}) "
        "below the barrier's: it starts each move as soon as the cells it needs are free, where the barrier "
        "waits for every robot's previous move.",
        f"- tb4-nav2 is {_span(slower)} % slower than create3 with adg (lower limits, the final "
        "heading, the pause and the planning time per goal).",
        "",
        made_by(doc["provenance"], "results/physics/nominal/table.json"),
    ]
    return "\n".join(lines)


def block_sweep(name: str) -> Callable[[], str]:
    """sim2real/README: a committed sweep's table and the claims it supports."""
    def render() -> str:
        sweep = _load(f"{name}/sweep.json")
        cells, levels = _cells(sweep), [lv["label"] for lv in sweep["config"]["levels"]]
        modes = sweep["config"]["modes"]
        out = [_sweep_table(sweep), ""]
        for mode in modes:
            cs = [cells[(mode, lv)] for lv in levels]
            rr = [c["robot_robot_collision"]["count"] for c in cs]
            out.append(f"- `{mode}`: any contact in {_pooled(cs, 'collision')} (robot-robot in {sum(rr)}), a near "
                       f"miss in {_pooled(cs, 'near_miss')}, a stall in {_pooled(cs, 'stall')}; smallest clearance "
                       "p5 " + ", ".join(f"{c['min_clearance_p5']:.3f} m ({c['level']})" for c in cs) + ".")
        safe = sweep.get("smallest_safe_period") or {}
        if safe:
            out.append("- The smallest safe period (no contact, no clearance below the minimum and no stall in any "
                       "trial) of those tried: "
                       + ", ".join(f"{lv} {'none' if s is None else f'{s:g} s'}" for lv, s in safe.items()) + ".")
        timing = sweep["timing"]
        out += ["", made_by(sweep["provenance"], f"results/physics/{name}/trials.jsonl")
                + f" {timing['trials_run']} trials in {timing['wall_s'] / 60:.1f} min on {timing['workers']} "
                "workers."]
        return "\n".join(out)
    return render


STRESS = [("long-delays-tb4-nav2", "long delays, harsh localization"), ("long-delays-create3", "long delays, harsh "
           "localization"), *[(f"worse-{g}-{c}", "localization worse than harsh, budget ignored")
                              for c in ("create3", "tb4-nav2") for g in ("fig2e", "fig2h", "fig2i")]]


def block_stress() -> str:
    """sim2real/README: the release rule under delays and localization beyond the shipped levels."""
    head = ("| sweep | level | trials | completed | robot-robot contacts | robot-robot below the margin | "
            "releases into an occupied cell | smallest robot-robot m | stalls | makespan p50 s |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    commands, provenance = [], None
    for name, _ in STRESS:
        sweep = _load(f"stress/{name}/sweep.json")
        provenance = sweep["provenance"]
        commands.append(f"`{sweep['provenance']['command']}`")
        trials = [json.loads(line) for line in
                  (PHYSICS / "stress" / name / "trials.jsonl").read_text(encoding="utf-8").splitlines()]
        margin = sweep["config"]["rollout"]["min_clearance"]
        for cell in sweep["cells"]:
            mine = [t["summary"] for t in trials if t["level"] == cell["level"]]
            below = sum(t["min_robot_clearance"] is not None and t["min_robot_clearance"] < margin for t in mine)
            smallest = min((t["min_robot_clearance"] for t in mine if t["min_robot_clearance"] is not None),
                           default=None)
            p50 = "-" if cell["makespan_p50"] is None else f"{cell['makespan_p50']:.1f}"
            who = f"{sweep['config']['graph']} {sweep['config']['rollout']['controller']}"
            lines.append(f"| {who} | {cell['level']} | {cell['trials']} | {cell['completed']} | "
                         f"{cell['robot_robot_collision']['count']} | {below} | "
                         f"{sum(t['overlapping_releases'] for t in mine)} | "
                         f"{'-' if smallest is None else f'{smallest:.3f}'} | {cell['stall']['count']} | {p50} |")
    v = provenance["versions"]
    lines += ["", f"Made with MuJoCo {v['mujoco']}, numpy {v['numpy']}, Python {v['python']} by "
              + "; ".join(commands) + "; every trial in `results/physics/stress/*/trials.jsonl`."]
    return "\n".join(lines)


def block_cost() -> str:
    """sim2real/README: what the release rule with confidence (and nav2's 0.05 m tolerance) costs in makespan."""
    before = _load("baseline-release-rule.json")
    lines = ["| run | level | completed (baseline / this rule) | makespan p50 baseline s | this rule s | change |",
             "|---|---|---|---|---|---|"]
    for name, controller in (("fig2i", "create3"), ("fig2i-tb4-nav2", "tb4-nav2")):
        after = _cells(_load(f"{name}/sweep.json"))
        for key, old in before["sweeps"][name]["cells"].items():
            mode, level = key.split(" ")
            if mode not in ("adg", "barrier"):
                continue
            new = after[(mode, level)]
            change = 100 * (new["makespan_p50"] / old["makespan_p50"] - 1)
            lines.append(f"| fig2i {mode} {controller} | {level} | {old['completed']} / {new['completed']} of "
                         f"{new['trials']} | {old['makespan_p50']:.1f} | {new['makespan_p50']:.1f} | {change:+.1f} % |")
    nominal = {r["preset"]: r["runs"] for r in _load("nominal/table.json")["rows"]}
    for run in ("adg", "adg, tb4-nav2"):
        changes = [100 * (nominal[p][run]["makespan"] / old[run] - 1) for p, old in before["nominal"]["rows"].items()]
        lines.append(f"| nine shipped policies, {run} | nominal | - | - | - | {min(changes):+.1f} to "
                     f"{max(changes):+.1f} % |")
    lines += ["", "Baseline: a leaver counts as gone once its reported shell is 5 cm out of the cell, and nav2 stops "
              "within 0.25 m (`results/physics/baseline-release-rule.json`, with the commands that made it); this "
              "rule: the result files above."]
    return "\n".join(lines)


BLOCKS: dict[str, Callable[[], str]] = {
    "cost": block_cost,
    "stress": block_stress,
    "headline": block_headline,
    "nominal": block_nominal,
    "sweep-fig2i": block_sweep("fig2i"),
    "sweep-fig2i-tb4-nav2": block_sweep("fig2i-tb4-nav2"),
}


def render(text: str) -> tuple[str, list[str]]:
    """``text`` with every block re-rendered, and the names of the blocks that changed."""
    changed: list[str] = []

    def one(m: re.Match[str]) -> str:
        name = m["name"]
        if name not in BLOCKS:
            raise SystemExit(f"error: unknown results block {name!r} (known: {', '.join(BLOCKS)})")
        body = BLOCKS[name]() + "\n"
        if body != m["body"]:
            changed.append(name)
        return m.group(1) + body + m.group(4)

    return BLOCK.sub(one, text), changed


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block differs from the files")
    args = p.parse_args(argv)
    stale = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        new, changed = render(text)
        stale += [f"{doc.relative_to(ROOT)}: {name}" for name in changed]
        if changed and not args.check:
            doc.write_text(new, encoding="utf-8")
    if args.check and stale:
        print("stale results blocks (run python scripts/results_docs.py): " + "; ".join(stale), file=sys.stderr)
        return 1
    print("\n".join(f"updated {s}" for s in stale) or "every results block matches the files")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
