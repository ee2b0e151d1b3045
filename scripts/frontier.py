"""Measure the error budget's frontier: for each disturbance field alone, from nominal up, the largest value
the budget accepts (``gvdn_lab.budget``), and trials there and just past it.

    python scripts/frontier.py [--graphs fig2i] [--controllers create3,tb4-nav2] [--trials 60]
        [--past-trials 10] [--fields loc_bias,...] [--pairs loc_bias+yaw_noise,...] [--workers 2]
        [--out docs/frontier]

For each controller, graph and field the budget is bisected (to 1 % of the field's cap) to its last accepted
value; a pair of fields is walked along the ray from nominal through harsh's values of both (to 1 % of
harsh). ``--trials`` rollouts run there (seeds 0..N-1) and ``--past-trials`` at 1.25 x that point, past the
frontier, with ``--ignore-error-budget`` (the term the budget names is printed); a field the budget accepts
up to its cap has no point past it. An accepted point must show no robot-robot contact, at least 95 %
completion, and wall contacts no more often than the budget accepts (95 % Wilson intervals beside each).
Points already in ``--out`` are kept (a rerun resumes); ``--render`` only redraws the table and plot.
Writes ``frontier.json`` (every trial's summary, the command, versions), ``frontier.md`` and ``frontier.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

from gvdn import load_policy
from gvdn.provenance import provenance
from gvdn_lab.adg import build_graph
from gvdn_lab.facts import ROBOT_RADIUS
from gvdn_lab.layout import GridLayout
from gvdn_lab.safe_files import atomic_write_json, atomic_write_text
from sim2real.disturbances import _CAPS, _FRACTIONS, LEVELS, Disturbances
from sim2real.plan import play_grid
from sim2real.rollout import RolloutConfig, error_budget, run_rollout
from sim2real.sweep.stats import wilson_interval

FIELDS = ("loc_bias", "loc_noise", "calibration_error", "yaw_noise", "slowdown", "latency", "drop_rate")
PAST = 1.25
"""The point past the frontier is this many times the last accepted value."""


def budget_of(graph: str, controller: str, disturbances: Disturbances) -> Any:
    plan = play_grid(load_policy(graph))
    return error_budget(build_graph(plan.trace), plan.trace[0], layout=GridLayout(), radius=ROBOT_RADIUS,
                        config=RolloutConfig(controller=controller, disturbances=disturbances))


def point(field: str, t: float) -> Disturbances:
    """Field ``a`` at ``t``, or the pair ``a+b`` at ``t`` times harsh's values of both."""
    if "+" in field:
        return replace(Disturbances(), **{f: round(t * getattr(LEVELS["harsh"], f), 6) for f in field.split("+")})
    return replace(Disturbances(), **{field: t})


def last_accepted(graph: str, controller: str, field: str) -> float:
    """The largest value of ``field`` alone the budget accepts, to 1 % of its cap (the cap if it accepts it), or
    of the factor on harsh's values of a pair ``a+b``, to 1 % (up to 5 x harsh)."""
    pair = "+" in field
    cap = 5.0 if pair else _CAPS[field] * (0.99 if field in ("slowdown", "drop_rate") else 1.0)
    step = 0.01 if pair else 0.01 * _CAPS[field]

    def ok(value: float) -> bool:
        return budget_of(graph, controller, point(field, value)).ok

    if ok(cap):
        return cap
    lo, hi = 0.0, cap
    while hi - lo > step:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return round(lo, 4)


def trial(args: tuple[str, str, str, float, int, bool]) -> dict[str, Any]:
    graph, controller, field, value, seed, ignore = args
    config = RolloutConfig(controller=controller, disturbances=point(field, value), seed=seed,
                           ignore_error_budget=ignore)
    report = run_rollout(policy=load_policy(graph), config=config, graph=graph)
    s = report.summary()
    return {"seed": seed, "completed": s["completed"], "robot_contact": s["robot_robot_collisions"] > 0,
            "wall_contact": s["collisions"] - s["robot_robot_collisions"] > 0,
            "min_robot_clearance": s["min_robot_clearance"], "min_wall_clearance": s["min_wall_clearance"],
            "below_certificate": bool(report.error_budget) and s["min_robot_clearance"] < report.error_budget.get(
                "certified", -math.inf) - 1e-9}


def tally(trials: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(trials)

    def rate(key: str) -> dict[str, Any]:
        k = sum(t[key] for t in trials)
        lo, hi = wilson_interval(k, n)
        return {"count": k, "rate": k / n if n else None, "ci95": [lo, hi]}

    return {"trials": n, "completed": rate("completed"), "robot_contact": rate("robot_contact"),
            "wall_contact": rate("wall_contact"), "below_certificate": rate("below_certificate"),
            "min_wall_clearance": min((t["min_wall_clearance"] for t in trials), default=None)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graphs", default="fig2i")
    p.add_argument("--controllers", default="create3,tb4-nav2")
    p.add_argument("--fields", default=",".join(FIELDS))
    p.add_argument("--pairs", default="", help="pairs of fields a+b, walked along harsh's direction")
    p.add_argument("--trials", type=int, default=60)
    p.add_argument("--past-trials", type=int, default=10)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("docs/frontier"))
    p.add_argument("--render", action="store_true", help="only write the table and plot of --out's frontier.json")
    args = p.parse_args()
    path = args.out / "frontier.json"
    doc = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {"commands": [], "rows": []}
    if not args.render:
        run_points(args, doc, path)
    atomic_write_text(args.out / "frontier.md", table(doc["rows"], doc["commands"]))
    plot(doc["rows"], args.out / "frontier.png")


def run_points(args: argparse.Namespace, doc: dict[str, Any], path: Path) -> None:
    """Measure every point asked for that ``doc`` lacks, saving ``doc`` after each (a rerun resumes)."""
    command = " ".join(["python scripts/frontier.py", *sys.argv[1:]])
    if command not in doc["commands"]:
        doc["commands"].append(command)
    doc["provenance"] = provenance(sys.argv)
    done = {(r["graph"], r["controller"], r["field"]) for r in doc["rows"]}
    args.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(args.workers) as pool:
        for graph in args.graphs.split(","):
            for controller in args.controllers.split(","):
                for field in [f for f in (*args.fields.split(","), *args.pairs.split(",")) if f]:
                    if (graph, controller, field) in done:
                        continue
                    value = last_accepted(graph, controller, field)
                    past: float | None = value * PAST if value > 0 else 0.01 * (1.0 if "+" in field else _CAPS[field])
                    if "+" not in field:
                        top = _CAPS[field] * (0.99 if field in _FRACTIONS else 1.0)
                        # accepted over the field's whole range: nothing past it; else at most its cap
                        past = None if value >= top - 1e-9 else min(past, top)
                    refused = [] if past is None else budget_of(graph, controller, point(field, past)).failing
                    at = list(pool.map(trial, [(graph, controller, field, value, s, False)
                                               for s in range(args.trials)]))
                    beyond = [] if past is None else list(pool.map(trial, [(graph, controller, field, past, s, True)
                                                                           for s in range(args.past_trials)]))
                    row = {"graph": graph, "controller": controller, "field": field, "accepted": value,
                           "at": tally(at), "past": past, "refused_by": refused,
                           "past_trials": tally(beyond), "trials": at, "trials_past": beyond,
                           "commit": doc["provenance"]["git"]["commit"]}
                    doc["rows"].append(row)
                    atomic_write_json(path, doc)
                    print(line(row), flush=True)


def _ci(rate: dict[str, Any]) -> str:
    lo, hi = rate["ci95"]
    return f"{rate['count']} [{100 * lo:.0f}-{100 * hi:.0f} %]"


def line(row: dict[str, Any]) -> str:
    a, b = row["at"], row["past_trials"]
    return (f"{row['graph']} {row['controller']} {row['field']}: accepted {row['accepted']:g}: completed "
            f"{_ci(a['completed'])} of {a['trials']}, robot contacts {_ci(a['robot_contact'])}, wall contacts "
            f"{_ci(a['wall_contact'])}; " + ("accepted up to its cap" if row["past"] is None else
            f"past {row['past']:g} (refused: {', '.join(row['refused_by']) or 'no'}): completed "
            f"{b['completed']['count']} of {b['trials']}, contacts {b['robot_contact']['count']} robot, "
            f"{b['wall_contact']['count']} wall"))


def touched(stats: dict[str, Any]) -> int:
    """Trials with a contact of either kind."""
    return stats["robot_contact"]["count"] + stats["wall_contact"]["count"]


def table(rows: list[dict[str, Any]], commands: list[str]) -> str:
    head = ("| graph | controller | field | last accepted | completed [95 % CI] | robot-robot contacts [95 % CI] | "
            "wall contacts [95 % CI] | min wall clearance m | below certificate | past it | refused by | "
            "past: completed / contacts |")
    out = ["# The error budget's frontier", "", "Made by:", "", *(f"    {c}" for c in commands), "",
           "A pair a+b is walked along harsh's values of both: its value is the factor on them.", "", head,
           "|" + "---|" * 12]
    for r in rows:
        a, b = r["at"], r["past_trials"]
        out.append(f"| {r['graph']} | {r['controller']} | {r['field']} | {r['accepted']:g} | "
                   f"{_ci(a['completed'])} of {a['trials']} | {_ci(a['robot_contact'])} | {_ci(a['wall_contact'])} | "
                   f"{a['min_wall_clearance']:.3f} | {a['below_certificate']['count']} | "
                   + ("its cap | - | - |" if r["past"] is None else
                      f"{r['past']:g} | {', '.join(r['refused_by']) or '-'} | "
                      f"{b['completed']['count']} of {b['trials']} / {touched(b)} |"))
    return "\n".join(out) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fields = list(dict.fromkeys(r["field"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    cols = min(5, len(fields))
    rows_n = math.ceil(len(fields) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(2.6 * cols, 2.8 * rows_n), squeeze=False)
    for ax in axes.flat[len(fields):]:
        ax.set_visible(False)
    for ax, field in zip(axes.flat, fields, strict=False):
        for k, controller in enumerate(controllers):
            for r in (r for r in rows if r["field"] == field and r["controller"] == controller):
                for value, stats, marker in ((r["accepted"], r["at"], "o"), (r["past"], r["past_trials"], "x")):
                    if value is None or not stats["trials"]:
                        continue
                    done = stats["completed"]["rate"]
                    bad = touched(stats) > 0 or done < 0.95
                    ax.scatter(k, value, marker=marker, s=60, color="tab:red" if bad else "tab:green")
        ax.set_xticks(range(len(controllers)), controllers, rotation=30, fontsize=7)
        ax.set_title(field, fontsize=8)
    fig.suptitle("fig2i: last accepted (o) and 1.25 x past it (x); green: no contact and >= 95 % completed, "
                 "red: a contact or fewer completed", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
