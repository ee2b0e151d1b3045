"""Summarize ``results/sweep/<variant>/<graph>.json`` (written by ``sweep_defaults.py``) as Markdown.

    python scripts/sweep_table.py [results/sweep]

The "differs from the defaults" column compares each record's full config with today's
``TrainConfig()``, so old records stay readable after the defaults change.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from gvdn.config import TrainConfig

# Fields added after some records were written, with the behaviour those records had.
_BEFORE_THE_FIELD_EXISTED = {"mask_done": False, "lr_end": None}
_NOT_HYPER_PARAMETERS = ("episodes", "threads")


def differences(config: dict) -> str:
    current = TrainConfig().to_dict()
    full = {**_BEFORE_THE_FIELD_EXISTED, **config}
    diff = [f"{k}={full[k]}" for k in current if k not in _NOT_HYPER_PARAMETERS and full.get(k) != current[k]]
    return ", ".join(diff) or "(the defaults)"


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/sweep")
    rows = [json.loads(p.read_text()) for p in sorted(root.glob("*/*.json"))]
    print("| variant | differs from the defaults | graph | episodes | seeds in optimum order | exactly optimal | "
          "every agent reaches its goal | mean final rewards |")
    print("|---|---|---|---:|---:|---:|---:|---|")
    for r in sorted(rows, key=lambda r: (r["graph"], r["variant"])):
        n = len(r["rewards"])
        mean = [round(sum(x[j] for x in r["rewards"]) / n, 2) for j in range(len(r["rewards"][0]))]
        print(f"| {r['variant']} | {differences(r['config'])} | {r['graph']} | {r['config']['episodes']} | "
              f"{r['n_optimum_order']}/{n} | {r['n_optimal']}/{n} | {r['n_all_reached']}/{n} | {mean} |")


if __name__ == "__main__":
    main()
