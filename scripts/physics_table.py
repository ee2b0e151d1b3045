"""The nominal physics table: every shipped policy, barrier vs adg, both controllers.

    python scripts/physics_table.py --out results/physics/nominal [--cell-size 0.8]

Each cell is one real rollout (nominal: no disturbances, seed 0). Prints a Markdown table and writes
``table.json`` (every row, the provenance) and ``table.md`` into ``--out``;
``scripts/results_docs.py`` renders sim2real/README.md's table from ``table.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gvdn import load_policy
from gvdn.checkpoint import atomic_write_json, atomic_write_text
from gvdn.provenance import provenance
from gvdn.relational import PRESETS
from gvdn_lab.layout import GridLayout
from sim2real.report import RolloutReport
from sim2real.rollout import RolloutConfig, run_rollout

RUNS = {"barrier": RolloutConfig(execution="barrier"), "adg": RolloutConfig(execution="adg"),
        "adg, tb4-nav2": RolloutConfig(execution="adg", controller="tb4-nav2")}


def _verdict(r: RolloutReport) -> str:
    if r.agrees:
        return "agrees"
    return ", ".join(w for w, bad in (("unsafe", r.unsafe), ("stalled", r.stall is not None),
                                      ("diverged", bool(r.divergence)), ("differs", True)) if bad)


def _run_record(r: RolloutReport) -> dict[str, Any]:
    return {"makespan": r.makespan, "min_robot_clearance": r.min_robot_clearance, "min_wall_clearance": r.min_wall,
            "collisions": r.collisions, "verdict": _verdict(r)}


def markdown(rows: list[dict[str, Any]]) -> str:
    head = ["preset", "crossing order", "grid steps"]
    for name in RUNS:
        head += [f"{name} makespan", f"{name} min clearance robot / wall", f"{name} verdict"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["preset"], ", ".join(row["crossing_order"]), str(row["grid_steps"])]
        for name in RUNS:
            x = row["runs"][name]
            makespan = "stalled" if x["makespan"] is None else f"{x['makespan']:.1f} s"
            cells += [makespan, f"{x['min_robot_clearance']:.3f} / {x['min_wall_clearance']:.3f} m", x["verdict"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    """Run every preset in each mode, print the table, write it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="folder for table.json and table.md (default: print only)")
    parser.add_argument("--cell-size", type=float, default=0.8)
    args = parser.parse_args()
    prov = provenance()
    layout = GridLayout(cell_size=args.cell_size)
    rows = []
    for preset in sorted(PRESETS):
        policy = load_policy(preset)
        reports = {name: run_rollout(policy=policy, config=config, layout=layout) for name, config in RUNS.items()}
        first = next(iter(reports.values()))
        rows.append({"preset": preset, "crossing_order": first.grid_crossing_order, "grid_steps": len(first.steps),
                     "runs": {name: _run_record(r) for name, r in reports.items()}})
        print(markdown(rows).splitlines()[-1], flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out / "table.json", {"runs": list(RUNS), "cell_size": args.cell_size, "rows": rows,
                                                    "provenance": prov})
        atomic_write_text(args.out / "table.md", markdown(rows))
        print(f"wrote {args.out / 'table.json'} and {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
