"""Running trials: each worker's context (the policy, the layout, a compiled lab), one trial from its task,
and the runner that maps trials over this process, worker processes or Ray tasks."""

from __future__ import annotations

import math
import signal
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gvdn import backend as ray_backend
from gvdn.checkpoint import (
    atomic_write_bytes,
    read_bytes_file,
)
from gvdn.errors import GvdnError
from gvdn.workers import ctrl_c_blocked, spawn_context
from gvdn_lab.layout import GridLayout
from sim2real.lab import Lab, LabConfig
from sim2real.plan import PolicyLike
from sim2real.rollout import run_rollout
from sim2real.sweep.config import TRIALS_FILE, SweepConfig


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


@dataclass
class TrialRunner:
    """Runs trial tasks in this process (one worker), a pool of worker processes, or Ray tasks
    (``backend="ray"``); results as they finish."""

    config: SweepConfig
    workers: int
    pool: Any = None
    ray: Any = None
    _session: Any = None
    _streams: list[ray_backend.Streams] = field(default_factory=list)

    def __enter__(self) -> TrialRunner:
        if self.config.backend == "ray":
            self._session = ray_backend.session(address=self.config.ray_address)
            self.ray = self._session.__enter__()
            self.workers = ray_backend.cluster_cpus(self.ray)
        elif self.workers == 1:
            _init(self.config, in_worker=False)
        else:
            with ctrl_c_blocked():  # the workers ignore it once set up (_init)
                self.pool = spawn_context().Pool(self.workers, initializer=_init, initargs=(self.config, True))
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
