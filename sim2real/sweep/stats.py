"""The statistics of a sweep's cells: rates with Wilson intervals, makespan percentiles, the worst trial, the
smallest safe period."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import binomtest

from sim2real.sweep.config import Level, Mode, SweepConfig


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n (scipy's): sensible at 0 and n successes, unlike the
    normal approximation (0 / 200 collisions still leaves up to 1.9 % at 95 %)."""
    if n <= 0:
        return 0.0, 1.0
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson_interval(k, n)
    return {"count": k, "rate": k / n if n else None, "ci95": [lo, hi]}


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else None


def worst_key(rec: dict[str, Any]) -> tuple:
    """Larger is worse: robot-robot contact, then any contact, then a stall, then the smallest
    clearance; the earliest trial among equals."""
    s = rec["summary"]
    clear = rec["min_clearance"] if rec["min_clearance"] is not None else math.inf
    return (s["robot_robot_collisions"] > 0, s["collisions"] > 0, s["stalled"], -clear, -rec["trial"])


def cell_stats(mode: Mode, level: Level, recs: list[dict[str, Any]]) -> dict[str, Any]:
    """One cell's figures over its trials (rates with 95 % Wilson intervals)."""
    n = len(recs)
    s = [r["summary"] for r in recs]
    makespans = [r["makespan"] for r in recs if r["summary"]["completed"] and r["makespan"] is not None]
    clear = [r["min_clearance"] for r in recs if r["min_clearance"] is not None]
    worst = max(recs, key=worst_key)
    return {
        "mode": mode.label, "level": level.label, "trials": n,
        "completed": sum(x["completed"] for x in s),
        "collision": _rate(sum(x["collisions"] > 0 for x in s), n),
        "robot_robot_collision": _rate(sum(x["robot_robot_collisions"] > 0 for x in s), n),
        "clearance_violation": _rate(sum(x["clearance_violations"] > 0 for x in s), n),
        "near_miss": _rate(sum(x["near_miss"] for x in s), n),
        "stall": _rate(sum(x["stalled"] for x in s), n),
        "divergence": _rate(sum(x["divergences"] > 0 for x in s), n),
        "order_agrees": _rate(sum(x["order_agrees"] for x in s), n),
        "late_move": _rate(sum(x["late_moves"] > 0 for x in s), n) if mode.execution == "period" else None,
        "late_moves_mean": float(np.mean([x["late_moves"] for x in s])) if mode.execution == "period" else None,
        "makespan_p50": _pct(makespans, 50), "makespan_p95": _pct(makespans, 95),
        "min_clearance_p5": _pct(clear, 5),
        "worst_trial": worst["trial"], "worst_seed": worst["seed"],
    }


def smallest_safe_period(config: SweepConfig, cells: list[dict[str, Any]]) -> dict[str, float | None]:
    """Per level, the smallest period P among the ``period:P`` modes tried with no contact, no
    clearance violation and no stall in any trial (None: none of them); a period that is only
    collision-free because the robots deadlock is not one a lab can use."""
    out: dict[str, float | None] = {}
    for level in config.levels:
        safe = [m.step_period for m in config.modes for c in cells
                if m.execution == "period" and c["mode"] == m.label and c["level"] == level.label
                and c["collision"]["count"] == 0 and c["clearance_violation"]["count"] == 0
                and c["stall"]["count"] == 0]
        out[level.label] = min(safe) if safe else None  # type: ignore[type-var]
    return out
