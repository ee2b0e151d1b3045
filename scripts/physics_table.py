"""The nominal physics table of the README: every shipped policy, barrier vs adg, both controllers.

    python scripts/physics_table.py [--cell-size 0.8]

Each cell is one real rollout (nominal: no disturbances, seed 0); prints a Markdown table.
"""

from __future__ import annotations

import argparse

from gvdn import load_policy
from gvdn.relational import PRESETS
from sim2real.layout import GridLayout
from sim2real.report import RolloutReport
from sim2real.rollout import RolloutConfig, run_rollout

RUNS = {"barrier": RolloutConfig(execution="barrier"), "adg": RolloutConfig(execution="adg"),
        "adg, tb4-nav2": RolloutConfig(execution="adg", controller="tb4-nav2")}


def _verdict(r: RolloutReport) -> str:
    if r.agrees:
        return "agrees"
    return ", ".join(w for w, bad in (("unsafe", r.unsafe), ("stalled", r.stall is not None),
                                      ("diverged", bool(r.divergence)), ("differs", True)) if bad)


def main() -> None:
    """Run every preset in each mode and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell-size", type=float, default=0.8)
    args = parser.parse_args()
    layout = GridLayout(cell_size=args.cell_size)
    head = ["preset", "crossing order", "grid steps"]
    for name in RUNS:
        head += [f"{name} makespan", f"{name} min clearance robot / wall", f"{name} verdict"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for preset in sorted(PRESETS):
        policy = load_policy(preset)
        row: list[str] = []
        for config in RUNS.values():
            r = run_rollout(policy=policy, config=config, layout=layout)
            if not row:
                row = [preset, ", ".join(r.grid_crossing_order), str(len(r.steps))]
            makespan = "stalled" if r.makespan is None else f"{r.makespan:.1f} s"
            row += [makespan, f"{r.min_robot_clearance:.3f} / {r.min_wall:.3f} m", _verdict(r)]
        print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
