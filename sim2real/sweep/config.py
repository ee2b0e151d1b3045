"""The sweep's configuration: execution modes, disturbance levels and the ``SweepConfig`` of a run."""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gvdn import backend as ray_backend
from gvdn.checkpoint import (
    sha256_file,
)
from gvdn.errors import GvdnError
from gvdn_lab.facts import DEFAULT_MIN_CLEARANCE
from gvdn_lab.layout import GridLayout
from sim2real.disturbances import LEVELS, Disturbances, load_disturbances
from sim2real.layout import layout_from
from sim2real.rollout import RolloutConfig

TRIALS_FILE, CONFIG_FILE = "trials.jsonl", "config.json"
SWEEP_FILES = (CONFIG_FILE, TRIALS_FILE, "sweep.json", "sweep.csv", "sweep.md", "sweep.png")
TIMING_KEYS = ("real_time_factor",)
"""Summary entries that depend on the machine's speed, not on the trial."""
_LABEL = re.compile(r"^[A-Za-z0-9_.]+$")
MAX_TRIALS = 100_000
"""The most trials one sweep runs (all cells together): a day of MuJoCo on a big machine, a few hundred MB
of records; more is a typo, refused before anything is built for it."""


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
        graph_file = Path(self.graph) if self.graph and Path(self.graph).is_file() else None
        return {"graph": self.graph, "graph_sha256": sha256_file(graph_file) if graph_file else None,
                "policy": self.policy, "policy_sha256": self.policy_sha256,
                "layout": self.layout, "layout_sha256": self.layout_sha256, "cell_size": self.cell_size,
                "trials": self.trials, "seed": self.seed, "modes": [m.label for m in self.modes],
                "levels": [{"label": lv.label, "spec": lv.spec, "ranges": lv.disturbances.to_dict()}
                           for lv in self.levels],
                "rollout": base}

    @property
    def digest(self) -> str:
        """A short sha256 of ``identity``: every trial record carries it, so a resume takes no other sweep's."""
        return hashlib.sha256(json.dumps(self.identity(), sort_keys=True).encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """The identity plus the run options (config.json, sweep.json)."""
        return {**self.identity(), "out": self.out, "workers": self.workers, "record": self.record,
                "backend": self.backend}

    def make_layout(self) -> GridLayout:
        """The lab layout: the ``--layout`` file (with ``--cell-size`` overriding), else the nominal grid."""
        return layout_from(self.layout, cell_size=self.cell_size, strict=False)  # research layouts too

    def tasks(self) -> list[tuple[int, int, int]]:
        """(trial, mode index, level index) in trial-major order, so an interrupted sweep is even across cells."""
        return [(t, m, lv) for t in range(self.trials) for m in range(len(self.modes))
                for lv in range(len(self.levels))]
