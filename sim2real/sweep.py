"""Monte Carlo sweep of the physics rollout: execution modes x disturbance levels, many trials each.

A cell is one (execution mode, disturbance level). Trial t of every cell uses seed ``seed + t``,
so every mode meets the same disturbance draws (common random numbers) and the modes are
compared on equal luck. A trial depends on its seed alone, so the table is the same for any
number of workers. Each finished trial is appended to ``trials.jsonl`` (fsync per line), which is
also the resume state: an interrupted sweep keeps what finished, and ``--resume`` runs the rest.

``backend="ray"`` runs chunks of trials as Ray tasks (``gvdn.backend``) instead of worker
processes: each task gets the policy and layout files' bytes, sends every trial record (and a
worst-trial recording's bytes) back as it finishes, and this process writes them as before.

Outputs in the sweep folder: ``config.json`` (exact config and provenance, written first),
``trials.jsonl``, ``sweep.json``, ``sweep.csv``, ``sweep.md``, ``sweep.png`` and, unless recording
is off, ``worst-<mode>-<level>.rrd``: the worst trial of each cell re-run with a ``Recorder``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import multiprocessing as mp
import os
import re
import signal
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gvdn import backend as ray_backend
from gvdn.checkpoint import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    folder_lock,
    open_append,
    open_regular,
    read_bytes_file,
    read_json_file,
    sha256_file,
)
from gvdn.cli.common import progress_bar
from gvdn.errors import GvdnError
from gvdn.provenance import provenance
from gvdn_lab.adg import build_graph
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from gvdn_lab.layout import GridLayout
from sim2real.disturbances import LEVELS, Disturbances, load_disturbances
from sim2real.lab import Lab, LabConfig
from sim2real.layout import layout_from
from sim2real.plan import PolicyLike, play_grid
from sim2real.rollout import RolloutConfig, check_passable, error_budget, run_rollout

Z95 = 1.959963984540054
"""The standard normal quantile of 0.975."""
TRIALS_FILE, CONFIG_FILE = "trials.jsonl", "config.json"
SWEEP_FILES = (CONFIG_FILE, TRIALS_FILE, "sweep.json", "sweep.csv", "sweep.md", "sweep.png")
TIMING_KEYS = ("real_time_factor",)
"""Summary entries that depend on the machine's speed, not on the trial."""
_LABEL = re.compile(r"^[A-Za-z0-9_.]+$")
MAX_TRIALS = 100_000
"""The most trials one sweep runs (all cells together): a day of MuJoCo on a big machine, a few hundred MB
of records; more is a typo, refused before anything is built for it."""
RECORD_BYTES = 4096
"""Far more than one ``trials.jsonl`` record takes: with ``MAX_TRIALS`` it caps what a resume reads."""

# The trial summary's fields and their JSON types, checked on every record read back.
_BOOL_KEYS = ("completed", "stalled", "unsafe", "near_miss", "order_agrees", "agrees_with_grid")
_INT_KEYS = ("grid_steps", "collisions", "robot_robot_collisions", "clearance_violations", "divergences",
             "late_moves", "retries")
_NUM_KEYS = ("makespan", "min_robot_clearance", "min_wall_clearance", "real_time_factor")  # number or null (inf)


# --- configuration ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Mode:
    """One execution mode: ``barrier``, ``adg`` or ``period:P`` (P seconds per grid step)."""

    execution: str
    step_period: float | None = None

    @property
    def label(self) -> str:
        """``barrier``, ``adg``, ``period:4`` (``RolloutConfig.label``)."""
        return f"period:{self.step_period:g}" if self.execution == "period" else self.execution

    @property
    def slug(self) -> str:
        """The label as a file-name part: ``period4``."""
        return self.label.replace(":", "")


def parse_mode(text: str) -> Mode:
    """``barrier`` | ``adg`` | ``period:P`` with P a positive number of seconds."""
    text = text.strip()
    if text in ("barrier", "adg"):
        return Mode(text)
    if text == "period":
        raise GvdnError("execution mode 'period' needs its period: period:P (seconds per grid step), e.g. period:4")
    if text.startswith("period:"):
        try:
            p = float(text.split(":", 1)[1])
        except ValueError:
            p = math.nan
        if not (math.isfinite(p) and p > 0):
            raise GvdnError(f"execution mode {text!r}: the period must be a positive number of seconds")
        return Mode("period", p)
    raise GvdnError(f"unknown execution mode {text!r}: use barrier, adg or period:P (e.g. period:4)")


@dataclass(frozen=True)
class Level:
    """A disturbance level: its label (a ``LEVELS`` name, or a TOML file's stem) and its ranges."""

    label: str
    spec: str
    disturbances: Disturbances


def parse_level(spec: str) -> Level:
    """A ``LEVELS`` name or a TOML file (``sim2real.disturbances.load_disturbances``)."""
    spec = spec.strip()
    if not spec:
        raise GvdnError("empty disturbance level in --disturb")
    dist = load_disturbances(spec)
    label = spec if spec in LEVELS else Path(spec).stem
    if not _LABEL.match(label):
        raise GvdnError(f"disturbance file {spec}: its name must be letters, digits, _ or . (it names the outputs)")
    return Level(label, spec, dist)


def split_list(text: str, what: str) -> list[str]:
    """A comma-separated option: items stripped, none empty."""
    items = [s.strip() for s in text.split(",")]
    if not text.strip() or any(not s for s in items):
        raise GvdnError(f"{what} must be a comma-separated list with no empty items, got {text!r}")
    return items


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs. ``identity`` (everything that changes a trial or the table) must match
    the folder's ``config.json`` to resume; ``workers``, ``resume``, ``record`` and the backend may differ."""

    out: str
    graph: str | None = None
    policy: str | None = None
    layout: str | None = None
    cell_size: float | None = None
    controller: str = "create3"
    min_clearance: float = DEFAULT_MIN_CLEARANCE
    step_timeout: float = RolloutConfig.step_timeout
    goal_tolerance: float | None = None
    ignore_error_budget: bool = False
    trials: int = 200
    modes: tuple[Mode, ...] = (Mode("barrier"), Mode("adg"))
    levels: tuple[Level, ...] = ()
    seed: int = 0
    workers: int = 1
    resume: bool = False
    record: bool = True
    backend: str = "local"
    ray_address: str | None = None
    policy_sha256: str | None = field(default=None, compare=False)
    layout_sha256: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise GvdnError(f"--trials must be >= 1, got {self.trials}")
        if self.trials > MAX_TRIALS:
            raise GvdnError(f"--trials {self.trials} is more than a sweep runs (at most {MAX_TRIALS} trials in all)")
        if self.workers < 1:
            raise GvdnError(f"--workers must be >= 1, got {self.workers}")
        ray_backend.check_backend(backend=self.backend, ray_address=self.ray_address)
        if self.seed < 0:
            raise GvdnError(f"--seed must be >= 0, got {self.seed}")
        if not self.modes:
            raise GvdnError("--execution needs at least one mode")
        if not self.levels:
            raise GvdnError("--disturb needs at least one level")
        for what, labels in (("execution mode", [m.label for m in self.modes]),
                             ("disturbance level", [lv.label for lv in self.levels])):
            dup = sorted({x for x in labels if labels.count(x) > 1})
            if dup:
                raise GvdnError(f"{what} {', '.join(dup)} is given more than once")
        total = self.trials * len(self.modes) * len(self.levels)
        if total > MAX_TRIALS:
            raise GvdnError(f"--trials {self.trials} x {len(self.modes)} mode(s) x {len(self.levels)} level(s) = "
                            f"{total} trials, more than a sweep runs (at most {MAX_TRIALS} in all)")
        for mode in self.modes:  # every mode and level, so none fails after the first trials ran
            for level in self.levels:
                self.rollout(mode, level, 0)  # also checks controller and min_clearance
        if self.policy is not None and self.policy_sha256 is None:
            object.__setattr__(self, "policy_sha256", sha256_file(self.policy, what="policy file"))
        if self.layout is not None and self.layout_sha256 is None:
            object.__setattr__(self, "layout_sha256", sha256_file(self.layout, what="layout file"))

    def rollout(self, mode: Mode, level: Level, trial: int) -> RolloutConfig:
        """The rollout options of one trial (seed ``seed + trial``)."""
        return RolloutConfig(execution=mode.execution, step_period=mode.step_period,
                             disturbances=level.disturbances, seed=self.seed + trial,
                             controller=self.controller, min_clearance=self.min_clearance,
                             step_timeout=self.step_timeout, goal_tolerance=self.goal_tolerance,
                             ignore_error_budget=self.ignore_error_budget)

    def identity(self) -> dict[str, Any]:
        """Everything a trial's result or the table depends on, as JSON data (the resume check)."""
        base = asdict(self.rollout(self.modes[0], self.levels[0], 0))
        for k in ("execution", "step_period", "disturbances", "seed"):
            base.pop(k)
        return {"graph": self.graph, "policy": self.policy, "policy_sha256": self.policy_sha256,
                "layout": self.layout, "layout_sha256": self.layout_sha256, "cell_size": self.cell_size,
                "trials": self.trials, "seed": self.seed, "modes": [m.label for m in self.modes],
                "levels": [{"label": lv.label, "spec": lv.spec, "ranges": lv.disturbances.to_dict()}
                           for lv in self.levels],
                "rollout": base}

    def to_dict(self) -> dict[str, Any]:
        """The identity plus the run options (config.json, sweep.json)."""
        return {**self.identity(), "out": self.out, "workers": self.workers, "record": self.record,
                "backend": self.backend}

    def make_layout(self) -> GridLayout:
        """The lab layout: the ``--layout`` file (with ``--cell-size`` overriding), else the nominal grid."""
        return layout_from(self.layout, cell_size=self.cell_size)

    def tasks(self) -> list[tuple[int, int, int]]:
        """(trial, mode index, level index) in trial-major order, so an interrupted sweep is even across cells."""
        return [(t, m, lv) for t in range(self.trials) for m in range(len(self.modes))
                for lv in range(len(self.levels))]


# --- one trial (in a worker, or in-process with one worker) ----------------------------------------------
@dataclass
class _Context:
    policy: PolicyLike
    layout: GridLayout
    graph: str
    policy_label: str
    config: SweepConfig
    labs: dict[tuple, Lab] = field(default_factory=dict)


_CTX: _Context | None = None


def resolve(config: SweepConfig) -> tuple[PolicyLike, str, str, int]:
    """(policy, graph label, policy label, agents) as ``rollout-physics`` resolves them."""
    from sim2real.cli import resolve_policy  # the CLI module imports the recorder; keep this module light

    resolved = resolve_policy(config.graph, config.policy)
    return resolved.policy, resolved.network.label or "rollout", resolved.label, resolved.network.n_agents


def _init(config: SweepConfig, in_worker: bool) -> None:
    """Set up a process for trials: the policy and layout once, not per trial. Workers ignore
    Ctrl-C (the parent's alone, which stops the pool); it stays blocked from before they started."""
    global _CTX
    if in_worker:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    policy, graph, label, _ = resolve(config)
    _CTX = _Context(policy=policy, layout=config.make_layout(), graph=graph, policy_label=label, config=config)


def _lab(ctx: _Context, n: int, timestep: float) -> Lab:
    """The process's compiled lab for this team (``Lab.reset`` puts everything back as compiled)."""
    key = (n, ctx.layout.cell_size, tuple(ctx.layout.origin), timestep)
    if key not in ctx.labs:
        ctx.labs[key] = Lab(LabConfig(n_robots=n, cell_size=ctx.layout.cell_size, origin=ctx.layout.origin,
                                      timestep=timestep))
    return ctx.labs[key]


def _clean(x: Any) -> Any:
    """numpy scalars -> Python's, inf and nan -> None (JSON has neither), so a record reads back equal."""
    if isinstance(x, np.generic):
        x = x.item()
    return None if isinstance(x, float) and not math.isfinite(x) else x


def run_trial(task: tuple[int, int, int], record: str | None = None) -> dict[str, Any]:
    """Run one trial in this process (``_init`` first); returns its ``trials.jsonl`` record."""
    assert _CTX is not None, "_init first"
    ctx, (t, m, lv) = _CTX, task
    config = ctx.config
    mode, level = config.modes[m], config.levels[lv]
    rc = config.rollout(mode, level, t)
    hooks = None
    if record is not None:
        from sim2real.recording import Recorder

        hooks = Recorder(record, layout=ctx.layout, n_agents=int(ctx.policy.n_agents),
                         name=f"{ctx.graph} {mode.label} {level.label} trial {t}",
                         network=getattr(ctx.policy, "network", None), min_clearance=config.min_clearance)
    start = time.perf_counter()
    report = run_rollout(policy=ctx.policy, config=rc, layout=ctx.layout, hooks=hooks, graph=ctx.graph,
                         policy_label=ctx.policy_label, lab=_lab(ctx, int(ctx.policy.n_agents), rc.timestep))
    if hooks is not None:
        hooks.close()
    summary = {k: _clean(v) for k, v in report.summary().items()}
    clear = min(report.min_robot_clearance, report.min_wall)
    return {"mode": mode.label, "level": level.label, "trial": t, "seed": rc.seed, "summary": summary,
            "makespan": summary["makespan"], "min_clearance": _clean(clear),
            "wall_s": time.perf_counter() - start}


def _worker_trial(args: tuple[tuple[int, int, int], str | None]) -> dict[str, Any]:
    return run_trial(*args)


# --- the resume state ---------------------------------------------------------------------------------------
def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def check_record(rec: Any, config: SweepConfig) -> str | None:
    """Why ``rec`` is not a trial record of this sweep (None: it is one)."""
    if not isinstance(rec, dict):
        return "not an object"
    want = {"mode", "level", "trial", "seed", "summary", "makespan", "min_clearance", "wall_s"}
    if set(rec) != want:
        return f"its fields are {sorted(rec)}, not {sorted(want)}"
    if rec["mode"] not in [m.label for m in config.modes]:
        return f"mode {rec['mode']!r} is not one of this sweep's"
    if rec["level"] not in [lv.label for lv in config.levels]:
        return f"level {rec['level']!r} is not one of this sweep's"
    t = rec["trial"]
    if not (isinstance(t, int) and not isinstance(t, bool) and 0 <= t < config.trials):
        return f"trial {t!r} is not in 0..{config.trials - 1}"
    if not (isinstance(rec["seed"], int) and not isinstance(rec["seed"], bool) and rec["seed"] == config.seed + t):
        return f"seed {rec['seed']!r} is not {config.seed + t}"
    s = rec["summary"]
    if not isinstance(s, dict):
        return "summary is not an object"
    for keys, ok, kind in ((_BOOL_KEYS, lambda v: isinstance(v, bool), "true/false"),
                           (_INT_KEYS, lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                            "a count"),
                           (_NUM_KEYS, lambda v: v is None or _is_num(v), "a number or null")):
        for k in keys:
            if k not in s:
                return f"summary has no {k}"
            if not ok(s[k]):
                return f"summary {k} is {s[k]!r}, not {kind}"
    for k in ("makespan", "min_clearance"):
        if not (rec[k] is None or _is_num(rec[k])):
            return f"{k} is {rec[k]!r}, not a number or null"
    if rec["makespan"] != s["makespan"]:
        return "makespan differs from the summary's"
    if not _is_num(rec["wall_s"]):
        return "wall_s is not a number"
    return None


def read_trials(path: Path, config: SweepConfig) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The finished trials of ``trials.jsonl`` by (mode, level, trial). A torn last line (an interrupted
    write) is cut off the file; any other bad line is refused, so nothing unchecked is trusted."""
    if not os.path.lexists(path):
        return {}
    limit = RECORD_BYTES * config.trials * len(config.modes) * len(config.levels) + 2**20
    data = read_bytes_file(path, what="trial log", max_bytes=limit, follow_links=False)  # a FIFO or a link: refused
    lines = data.split(b"\n")
    good_end = len(data) if data.endswith(b"\n") or not data else len(data) - len(lines[-1])
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    for no, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        torn = no == len(lines) and not data.endswith(b"\n")
        try:
            rec = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            if torn:
                break
            why = "nested too deeply" if isinstance(exc, RecursionError) else exc
            raise GvdnError(f"{path} line {no} is not a JSON trial record ({why}); remove the line to resume") from None
        why = check_record(rec, config)
        if why is not None:
            if torn:
                break
            raise GvdnError(f"{path} line {no} is not a trial record of this sweep: {why}")
        if torn:  # a whole record with only its newline missing
            good_end = len(data)
        key = (rec["mode"], rec["level"], rec["trial"])
        if key in out:
            raise GvdnError(f"{path} line {no}: trial {key[2]} of {key[0]} / {key[1]} is there twice")
        out[key] = rec
    if good_end < len(data) or (data and not data.endswith(b"\n")):
        with open_regular(path, what="trial log", follow_links=False, mode="r+b") as f:
            f.truncate(good_end)  # cut the torn line, end the last record, so appends start a fresh line
            if good_end and not data[:good_end].endswith(b"\n"):
                f.seek(0, os.SEEK_END)
                f.write(b"\n")
            f.flush()
            os.fsync(f.fileno())
    return out


class TrialLog:
    """``trials.jsonl``, appended one record per line, each flushed and fsynced as it finishes."""

    def __init__(self, path: Path) -> None:
        self.f = open_append(path)  # never through a link, never blocking on a FIFO

    def append(self, rec: dict[str, Any]) -> dict[str, Any]:
        """Write ``rec``; returns it as it reads back, so the table is the same fresh or resumed."""
        line = json.dumps(rec, allow_nan=False)
        self.f.write(line + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())
        return json.loads(line)

    def close(self) -> None:
        self.f.close()


# --- statistics ---------------------------------------------------------------------------------------------
def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n: sensible at 0 and n successes, unlike the
    normal approximation (0 / 200 collisions still leaves up to 1.9 % at 95 %)."""
    if n <= 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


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


# --- outputs ------------------------------------------------------------------------------------------------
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


# --- the sweep ----------------------------------------------------------------------------------------------
def _check_folder(config: SweepConfig, out: Path) -> dict[str, Any] | None:
    """Refuse a folder that has a sweep (or, to resume, one without this sweep), writing nothing; returns the
    stored config.json of the sweep to resume, None for a new sweep."""
    if out.exists() and not out.is_dir():
        raise GvdnError(f"--out {out} is a file, not a folder")
    cfg_path = out / CONFIG_FILE
    if config.resume:
        if not os.path.lexists(cfg_path):
            raise GvdnError(f"nothing to resume in {out}: it has no {CONFIG_FILE} (run without --resume to start)")
        stored = read_json_file(cfg_path, what=str(cfg_path), follow_links=False)
        old = stored.get("sweep") if isinstance(stored, dict) else None
        new = json.loads(json.dumps(config.identity()))
        if not isinstance(old, dict):
            raise GvdnError(f"{cfg_path} is not a sweep's config")
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            raise GvdnError(f"cannot resume {out}: this command's sweep differs from {cfg_path} in "
                            f"{', '.join(diff)}; rerun the command that started it (see {cfg_path}) with --resume")
        return stored
    found = [name for name in SWEEP_FILES if os.path.lexists(out / name)]
    if found:
        raise GvdnError(f"{out} already has a sweep ({', '.join(found)}): pass --resume to finish it, "
                        f"or choose another --out")
    return None


def _start_folder(config: SweepConfig, out: Path, argv: Sequence[str] | None) -> dict[str, Any]:
    """Write a new sweep's config.json (the first file of the sweep); returns it."""
    doc = {"sweep": config.identity(), "options": config.to_dict(), "provenance": provenance(argv)}
    atomic_write_json(out / CONFIG_FILE, doc)
    return doc


@dataclass
class _Runner:
    """Runs trial tasks in this process (one worker), a pool of worker processes, or Ray tasks
    (``backend="ray"``); results as they finish."""

    config: SweepConfig
    workers: int
    pool: Any = None
    ray: Any = None
    _session: Any = None
    _streams: list[ray_backend.Streams] = field(default_factory=list)

    def __enter__(self) -> _Runner:
        if self.config.backend == "ray":
            self._session = ray_backend.session(address=self.config.ray_address)
            self.ray = self._session.__enter__()
            self.workers = ray_backend.cluster_cpus(self.ray)
        elif self.workers == 1:
            _init(self.config, in_worker=False)
        else:
            ctx = mp.get_context("spawn")
            mask = hasattr(signal, "pthread_sigmask")
            if mask:  # workers are born with Ctrl-C blocked, and ignore it once set up
                old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                self.pool = ctx.Pool(self.workers, initializer=_init, initargs=(self.config, True))
            finally:
                if mask:
                    signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return self

    def map(self, jobs: list[tuple[tuple[int, int, int], str | None]]) -> Iterator[dict[str, Any]]:
        if self.ray is not None:
            return self._ray_map(jobs)
        if self.pool is None:
            return (run_trial(*job) for job in jobs)
        return self.pool.imap_unordered(_worker_trial, jobs, chunksize=1)

    def _ray_map(self, jobs: list[tuple[tuple[int, int, int], str | None]]) -> Iterator[dict[str, Any]]:
        """Chunks of trials as Ray tasks (four per CPU, so uneven trials even out); a recording comes back
        as bytes and is written at its path here. A failed task: the records already sent are written,
        then one error."""
        n = min(len(jobs), 4 * self.workers)
        files = {key: read_bytes_file(path, what=f"{key} file", max_bytes=None)
                 for key, path in (("policy", self.config.policy), ("layout", self.config.layout)) if path is not None}
        chunks = [[(task, None if rec is None else Path(rec).name) for task, rec in jobs[k::n]] for k in range(n)]
        paths = {task: rec for task, rec in jobs}
        streams = ray_backend.Streams(self.ray, _ray_trials, [(self.config, files, chunk) for chunk in chunks])
        self._streams.append(streams)
        failed: str | None = None
        with streams:
            while streams.running:
                for _, item in streams.poll(timeout=0 if failed else 0.5):
                    if isinstance(item, ray_backend.Failed):
                        failed = failed or item.message
                        continue
                    rec, recording = item
                    if recording is not None:
                        path = paths[(rec["trial"], [m.label for m in self.config.modes].index(rec["mode"]),
                                      [lv.label for lv in self.config.levels].index(rec["level"]))]
                        atomic_write_bytes(Path(path), recording)
                    yield rec
                if failed is not None:
                    break
        if failed is not None:
            raise GvdnError(f"a Ray sweep task failed ({failed}); the finished trials are kept in "
                            f"{Path(self.config.out) / TRIALS_FILE}: rerun the same command with --resume")

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
        for streams in self._streams:
            streams.cancel()
        if self._session is not None:
            self._session.__exit__(None, None, None)


def _ray_trials(config: SweepConfig, files: dict[str, bytes],
                jobs: list[tuple[tuple[int, int, int], str | None]]) -> Iterator[tuple[dict[str, Any], bytes | None]]:
    """One Ray task: ``_init`` from the files sent along (the worker may not see the driver's disk),
    then each trial's record, with its recording's bytes when one was asked for."""
    with tempfile.TemporaryDirectory(prefix="gvdn-sweep-") as tmp:
        local = {}
        for key, data in files.items():
            path = Path(tmp) / key / Path(getattr(config, key)).name
            path.parent.mkdir()
            path.write_bytes(data)
            local[key] = str(path)
        _init(replace(config, **local), in_worker=False)
        assert _CTX is not None
        _CTX.config = config  # the trials and labels name the driver's files, as the local workers' do
        if "policy" in local:
            _CTX.policy_label = _CTX.policy_label.replace(local["policy"], str(config.policy))
        for task, name in jobs:
            path = None if name is None else str(Path(tmp) / name)
            rec = run_trial(task, path)
            yield rec, None if path is None else Path(path).read_bytes()


def run_sweep(config: SweepConfig, argv: Sequence[str] | None = None) -> int:
    """Run (or resume) the sweep into ``config.out``, write its outputs and print its table; returns 0,
    or 130 after Ctrl-C (finished trials kept for ``--resume``)."""

    out = Path(config.out)
    policy, graph, _, n_agents = resolve(config)  # bad --graph / --policy fail here, before anything is written
    layout = config.make_layout()
    probe = Lab(LabConfig(n_robots=n_agents, cell_size=layout.cell_size, origin=layout.origin))
    check_passable(layout, radius=probe.hull_radius, min_clearance=config.min_clearance)
    if not config.ignore_error_budget:  # every level's budget, before a trial runs
        plan = play_grid(policy)
        graph_of_plan = build_graph(plan.trace)
        for level in config.levels:
            for mode in config.modes:
                if mode.execution == "period":
                    continue
                verdict = error_budget(graph_of_plan, plan.trace[0], config=config.rollout(mode, level, 0),
                                       layout=layout, radius=probe.hull_radius)
                if not verdict.ok:
                    raise GvdnError(f"{level.label}: {verdict.describe()} (--ignore-error-budget runs it anyway)")
                break
    del policy, probe
    ray_backend.reach_cluster(backend=config.backend, ray_address=config.ray_address)
    _check_folder(config, out)  # the refusals that need no folder come before one is made
    with contextlib.ExitStack() as stack:
        if config.backend == "ray":  # joined (or started) before the folder is made; the runner uses this Ray
            stack.enter_context(ray_backend.session(address=config.ray_address))
        with folder_lock(out):  # a second sweep-physics on this --out gets one error line
            return _sweep(config, out, graph, argv)


def _sweep(config: SweepConfig, out: Path, graph: str, argv: Sequence[str] | None) -> int:
    """``run_sweep`` in the locked folder: the trials still to run, then the outputs."""
    stored = _check_folder(config, out)  # again, now that this process holds the folder
    log_path = out / TRIALS_FILE
    done = read_trials(log_path, config) if config.resume else {}
    todo = [task for task in config.tasks()
            if (config.modes[task[1]].label, config.levels[task[2]].label, task[0]) not in done]
    total = len(config.tasks())
    workers = min(config.workers, max(len(todo), 1))
    where = "Ray tasks" if config.backend == "ray" else f"{workers} worker(s)"
    print(f"sweep-physics: {graph}, {len(config.modes)} mode(s) x {len(config.levels)} level(s) x "
          f"{config.trials} trials = {total}; {len(done)} done, {len(todo)} to run, {where} -> {out}",
          flush=True)
    started = time.perf_counter()
    log: TrialLog | None = None
    bar = None
    try:
        with _Runner(config, workers) as runner:  # Ray is reached and the workers start before the first write
            if stored is None:
                stored = _start_folder(config, out, argv)
            log = TrialLog(log_path)
            bar = progress_bar(total=total, initial=len(done), unit="trial", desc="sweep", dynamic_ncols=True,
                               file=sys.stderr)
            workers = runner.workers  # with Ray: the cluster's CPUs
            for rec in runner.map([(task, None) for task in todo]):
                rec = log.append(rec)
                done[(rec["mode"], rec["level"], rec["trial"])] = rec
                bar.update()
            elapsed = time.perf_counter() - started
            bar.close()
            cells = [cell_stats(m, lv, sorted((done[(m.label, lv.label, t)] for t in range(config.trials)),
                                              key=lambda r: r["trial"]))
                     for m in config.modes for lv in config.levels]
            recordings = _record_worst(config, cells, runner, out, done) if config.record else []
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if stored is None:
            print("error: interrupted before the first trial: nothing was written", file=sys.stderr)
        else:
            print(f"error: interrupted: {len(done)} of {total} trials are kept in {log_path}; "
                  f"rerun the same command with --resume to finish", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
        if log is not None:
            log.close()
    ran = len(todo)
    safe = smallest_safe_period(config, cells)
    prov = provenance(argv)
    timing = {"trials_run": ran, "workers": workers, "wall_s": elapsed,
              "trials_per_s": ran / elapsed if ran and elapsed > 0 else None}
    doc = {"graph": graph, "config": config.to_dict(), "provenance": prov, "started_by": stored.get("provenance"),
           "cells": cells, "smallest_safe_period": safe, "recordings": recordings, "timing": timing}
    atomic_write_json(out / "sweep.json", doc)
    atomic_write_text(out / "sweep.csv", to_csv(cells))
    table = markdown(config, cells, safe, prov["command"], graph)
    atomic_write_text(out / "sweep.md", table)
    atomic_write_bytes(out / "sweep.png", plot(config, cells, graph))
    print()
    print(table, end="")
    rate = f", {timing['trials_per_s']:.2f} trials/s" if timing["trials_per_s"] else ""
    where = f"as Ray tasks on {workers} CPU(s)" if config.backend == "ray" else f"with {workers} worker(s)"
    print(f"{ran} trials in {elapsed:.1f} s {where}{rate}; outputs in {out}")
    return 0


def _record_worst(config: SweepConfig, cells: list[dict[str, Any]], runner: _Runner, out: Path,
                  done: dict[tuple[str, str, int], dict[str, Any]]) -> list[dict[str, Any]]:
    """Re-run each cell's worst trial with a recorder (a trial depends only on its seed, so it is the same
    trial); warns if its summary differs from the sweep's record."""
    jobs, meta = [], []
    for c in cells:
        m = next(i for i, mode in enumerate(config.modes) if mode.label == c["mode"])
        lv = next(i for i, level in enumerate(config.levels) if level.label == c["level"])
        path = out / f"worst-{config.modes[m].slug}-{config.levels[lv].label}.rrd"
        jobs.append(((c["worst_trial"], m, lv), str(path)))
        meta.append((c, path))
    print(f"recording the worst trial of each of {len(jobs)} cell(s)", flush=True)
    made = []
    recs = {(r["mode"], r["level"], r["trial"]): r for r in runner.map(jobs)}
    for c, path in meta:
        key = (c["mode"], c["level"], c["worst_trial"])
        same = _without_timing(recs[key]["summary"]) == _without_timing(done[key]["summary"])
        if not same:
            print(f"warning: the recorded re-run of {key[0]} / {key[1]} trial {key[2]} differs from the sweep's",
                  file=sys.stderr)
        made.append({"mode": c["mode"], "level": c["level"], "trial": c["worst_trial"], "seed": c["worst_seed"],
                     "file": path.name, "same_as_sweep": same})
    return made


def _without_timing(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}

