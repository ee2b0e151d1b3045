"""Training on several cores: run folders trained in worker processes, one per core.

Small batched matmuls scale badly with threads, and two threads of one process lose
badly when the other core is busy, so cores are used by processes, each training
whole run folders (``experiment.train_folder``). Runs never depend on the rest of their
batch, so splitting them over processes changes no result: ``train_sharded`` splits a
batch into ``shard-K`` folders and merges their outputs into the usual run-folder
layout, bit-identical to training the batch in one process (a test checks it).

Ctrl-C is the parent's alone (workers keep SIGINT blocked). The first one asks every
worker to stop, and each saves a checkpoint after its current episode; a second one
ends them at once (checkpoints are written atomically, so the last one stands). A
worker that fails stops the others the same way, and workers stop if the parent dies.

``backend="ray"`` runs each worker's share as one Ray task instead (``gvdn.backend``), on this
machine or a cluster: the task trains in a temporary folder on its worker and sends each run
folder's files back when the folder finishes or stops (Ctrl-C: after the current episode, with
its checkpoint), and this process writes them. A task that is killed sends nothing, so its
folder restarts from the last state written here (its checkpoint from an earlier stop, or the
start) on ``--resume``; the folders that came back stand.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gvdn import backend as ray_backend
from gvdn.checkpoint import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    load_npz,
    read_bytes_file,
    read_text_file,
    save_npz,
)
from gvdn.config import TrainConfig
from gvdn.errors import GvdnError
from gvdn.experiment import RunFolder, RunResult, format_summary, runs_to_json, summarize, train_folder
from gvdn.policy import load_policy
from gvdn.switch import AGENT_NAMES
from gvdn.trainer import PER_RUN_METRICS, BatchTrainer, Run
from gvdn.trainer_state import checkpoint_episode
from gvdn.workers import ctrl_c_blocked, spawn_context

Job = tuple[Path, list[Run]]
Progress = Callable[[int, int, "list[float] | None"], None]
"""``on_progress(job, run_episodes_added, latest_test_means_or_None)``."""

_INTERRUPTED, _BAD_INPUT = 3, 2
_MAX_AGENTS = len(AGENT_NAMES)
_POLL_S = 0.2


class _Shared:
    """What workers tell the parent, in shared memory (a queue's pipe fills up if the parent is
    suspended, and a worker then hangs on exit): per job, run-episodes done, the latest greedy
    test means per agent and a counter of tests; plus a queue for a worker's one error message."""

    def __init__(self, ctx: Any, n_jobs: int) -> None:
        self.done = ctx.Array("q", n_jobs, lock=False)
        self.tests = ctx.Array("d", n_jobs * _MAX_AGENTS, lock=False)
        self.n_tests = ctx.Array("q", n_jobs, lock=False)
        self.errors = ctx.Queue()
        self.stop = ctx.Event()


def _worker(jobs: list[tuple[int, Job]], config: TrainConfig, resume: bool, argv: list[str] | None,
            checkpoint_every_s: float, shared: _Shared, parent: int) -> None:
    """One process: train its folders in turn; exit 0 when all finished, 3 when stopped, 2 on bad input."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # inherited already; stays so

    def stopped() -> bool:
        return shared.stop.is_set() or os.getppid() != parent  # asked to, or the parent died

    try:
        for index, (folder, runs) in jobs:
            if RunFolder(folder).summary.exists():
                check_finished(folder, config, runs)
                shared.done[index] = len(runs) * config.episodes
                continue
            if stopped():
                sys.exit(_INTERRUPTED)

            def report(trainer: BatchTrainer, index: int = index) -> None:
                e, every = trainer.episode, trainer.config.test_every
                if e % every == 0:
                    means = trainer.metrics["test_rewards"][:, e // every - 1].mean(axis=0)
                    shared.tests[index * _MAX_AGENTS: index * _MAX_AGENTS + len(means)] = means.tolist()
                    shared.n_tests[index] += 1
                shared.done[index] = len(trainer.runs) * e

            started = RunFolder(folder).checkpoint.exists()
            result = train_folder(folder, config, runs, resume=resume and started, argv=argv, on_episode=report,
                                  checkpoint_every_s=checkpoint_every_s, should_stop=stopped)
            if result.interrupted:
                sys.exit(_INTERRUPTED)
    except GvdnError as exc:
        shared.errors.put(str(exc))
        sys.exit(_BAD_INPUT)


def check_finished(folder: Path, config: TrainConfig, runs: Sequence[Run]) -> None:
    """A finished folder is reused only if it holds exactly these runs with this config."""
    try:
        stored = RunFolder(folder).read_config()
        same = stored.config == config and runs_to_json(stored.runs) == runs_to_json(runs)
    except GvdnError:  # no record, or one that says nothing true about these runs
        same = False
    if not same:
        raise GvdnError(f"{folder} holds finished runs of another config or seeds")


def progress_so_far(jobs: Sequence[Job], config: TrainConfig) -> list[int]:
    """Run-episodes already done per job: all of a finished folder, a checkpoint's episode otherwise."""
    done = []
    for path, runs in jobs:
        folder = RunFolder(path)
        if folder.summary.exists():
            done.append(len(runs) * config.episodes)
        elif folder.checkpoint.exists():
            _, meta = load_npz(folder.checkpoint, kind="checkpoint", header_only=True, follow_links=False)
            try:
                done.append(len(runs) * checkpoint_episode(meta.get("episode", 0), config))
            except GvdnError as exc:
                raise GvdnError(f"corrupted checkpoint {folder.checkpoint}: {exc}") from None
        else:
            done.append(0)
    return done


def _cost(job: Job) -> int:
    runs = job[1]
    return len(runs) * runs[0].network.n_agents


def _shares(jobs: Sequence[Job], workers: int) -> list[list[tuple[int, Job]]]:
    """Jobs balanced by cost (runs x agents) over ``workers``, the biggest first."""
    shares: list[list[tuple[int, Job]]] = [[] for _ in range(max(1, min(workers, len(jobs))))]
    for index, job in sorted(enumerate(jobs), key=lambda ij: -_cost(ij[1])):
        min(shares, key=lambda share: sum(_cost(j) for _, j in share)).append((index, job))
    return shares


def train_parallel(jobs: Sequence[Job], config: TrainConfig, *, workers: int, resume: bool,
                   argv: Sequence[str] | None = None, checkpoint_every_s: float = 60.0,
                   on_progress: Progress | None = None, backend: str = "local",
                   ray_address: str | None = None) -> bool:
    """Train each ``(folder, runs)`` job with ``train_folder`` in ``workers`` processes (or, with
    ``backend="ray"``, as many Ray tasks); True when all finished.

    Jobs are balanced by cost (runs x agents), the biggest first. ``on_progress`` hears of
    run-episodes as they are done, counted from ``progress_so_far`` when resuming.
    """
    shares = _shares(jobs, workers)
    if backend == "ray":
        return _train_on_ray(jobs, shares, config, resume=resume, argv=argv, on_progress=on_progress,
                             address=ray_address)
    if backend != "local":
        raise GvdnError(f"unknown backend {backend!r}: use local or ray")
    ctx = spawn_context()
    shared = _Shared(ctx, len(jobs))
    seen = progress_so_far(jobs, config) if resume else [0] * len(jobs)
    shared.done[:] = seen
    seen_tests = [0] * len(jobs)
    argv = None if argv is None else list(argv)
    procs = [ctx.Process(target=_worker, args=(share, config, resume, argv, checkpoint_every_s, shared, os.getpid()))
             for share in shares]
    interrupts = [0]
    previous = signal.signal(signal.SIGINT, lambda *_: interrupts.__setitem__(0, interrupts[0] + 1))
    errors: list[str] = []
    try:
        with ctrl_c_blocked():
            for p in procs:
                p.start()
        handled, running = 0, True
        while running:
            running = any(p.is_alive() for p in procs)
            if interrupts[0] > handled:
                handled = interrupts[0]
                if not shared.stop.is_set():
                    print("\nstopping: each worker saves a checkpoint after its current episode "
                          "(Ctrl-C again: stop now) ...", file=sys.stderr)
                    shared.stop.set()
                else:
                    print("\nstopping now: the last checkpoints stand", file=sys.stderr)
                    for p in procs:
                        p.terminate()
            try:
                while True:
                    errors.append(shared.errors.get_nowait())
                    shared.stop.set()  # bad input in one folder: the others save and stop
            except queue.Empty:
                pass
            if any(p.exitcode not in (None, 0, _INTERRUPTED, _BAD_INPUT) for p in procs):
                shared.stop.set()  # a worker died: the others save and stop
            for j in range(len(jobs)):
                total, n_tests = shared.done[j], shared.n_tests[j]
                test = None
                if n_tests > seen_tests[j]:
                    seen_tests[j] = n_tests
                    n_agents = jobs[j][1][0].network.n_agents
                    test = list(shared.tests[j * _MAX_AGENTS: j * _MAX_AGENTS + n_agents])
                if (total > seen[j] or test is not None) and on_progress is not None:
                    on_progress(j, total - seen[j], test)
                seen[j] = total
            if running:
                time.sleep(_POLL_S)
        for p in procs:
            p.join()
    finally:
        signal.signal(signal.SIGINT, previous)
    if errors:
        raise GvdnError(errors[0])
    crashed = [p.exitcode for p in procs if p.exitcode not in (0, _INTERRUPTED, -signal.SIGTERM)]
    if crashed:
        raise GvdnError(f"a training worker ended unexpectedly (exit code {crashed[0]}); the others saved "
                        "checkpoints, so --resume continues from there")
    return all(p.exitcode == 0 for p in procs)


# ---- the same shares as Ray tasks ------------------------------------------------------------------

_SYNC_S = 0.25
"""How often a Ray task reports progress and asks whether to stop."""


def _ray_share(share: list[tuple[int, str, list[Run], dict[str, bytes]]], config: TrainConfig, argv: list[str] | None,
               control: Any) -> Iterator[tuple[int, dict[str, bytes], bool, str | None]]:
    """One Ray task: ``_worker``'s loop in a temporary folder. Yields ``(job, files, finished, error)``
    for each folder it trained (a folder stopped or failed part-way sends its checkpoint)."""
    import ray

    stop, last = [False], [-math.inf]

    def sync(index: int, done: int, n_tests: int, test: list[float] | None, *, now: bool = False) -> None:
        if now or time.monotonic() - last[0] >= _SYNC_S:
            stop[0] = ray.get(control.update.remote(index, done, n_tests, test))
            last[0] = time.monotonic()

    with tempfile.TemporaryDirectory(prefix="gvdn-ray-") as tmp:
        for index, name, runs, files in share:
            sync(index, 0, 0, None, now=True)
            if stop[0]:
                return
            folder = Path(tmp) / str(index)
            ray_backend.write_files(folder=folder, files=files)
            tests: list[Any] = [0, None]  # tests done, the latest one's means

            def report(trainer: BatchTrainer, index: int = index, tests: list[Any] = tests) -> None:
                e, every = trainer.episode, trainer.config.test_every
                if e % every == 0:
                    tests[:] = [tests[0] + 1, trainer.metrics["test_rewards"][:, e // every - 1].mean(axis=0).tolist()]
                sync(index, len(trainer.runs) * e, tests[0], tests[1])

            try:  # no periodic checkpoints (the worker's disk is not kept): the one saved on stopping goes back
                result = train_folder(folder, config, runs, resume=bool(files), argv=argv, on_episode=report,
                                      checkpoint_every_s=math.inf, should_stop=lambda: stop[0])
            except GvdnError as exc:
                yield index, ray_backend.folder_files(folder=folder), False, str(exc).replace(str(folder), name)
                return
            yield index, ray_backend.folder_files(folder=folder), not result.interrupted, None
            if result.interrupted:
                return


def _train_on_ray(jobs: Sequence[Job], shares: list[list[tuple[int, Job]]], config: TrainConfig, *, resume: bool,
                  argv: Sequence[str] | None, on_progress: Progress | None, address: str | None) -> bool:
    """``train_parallel`` with one Ray task per share; each folder's files are written here as they come."""
    seen = progress_so_far(jobs, config) if resume else [0] * len(jobs)
    finished = set()
    payloads: list[list[tuple[int, str, list[Run], dict[str, bytes]]]] = []
    for share in shares:
        payload = []
        for index, (path, runs) in share:
            folder = RunFolder(path)
            if folder.summary.exists():
                check_finished(path, config, runs)  # here, before any task starts
                finished.add(index)
                continue
            if folder.checkpoint.exists() and not resume:
                raise GvdnError(f"{path} already holds a run: pass --resume to continue it or choose another --out")
            state = ({file.name: read_bytes_file(file, max_bytes=None, follow_links=False)
                      for file in (folder.config, folder.checkpoint) if file.exists()}
                     if resume and folder.checkpoint.exists() else {})
            payload.append((index, str(path), list(runs), state))
        if payload:
            payloads.append(payload)
    if not payloads:
        return True
    errors: list[str] = []
    failures: list[str] = []
    totals = [len(runs) * config.episodes for _, runs in jobs]
    seen_tests = [0] * len(jobs)

    def progress(index: int, done: int, test: list[float] | None) -> None:
        if on_progress is not None and (done > seen[index] or test is not None):
            on_progress(index, max(done - seen[index], 0), test)
        seen[index] = max(seen[index], done)

    argv = None if argv is None else list(argv)
    with ray_backend.session(address=address) as ray:
        ctl = ray_backend.control(ray)
        interrupts = [0]
        previous = signal.signal(signal.SIGINT, lambda *_: interrupts.__setitem__(0, interrupts[0] + 1))
        handled, cancelled = 0, False
        try:
            with ray_backend.Streams(ray, _ray_share, [(p, config, argv, ctl) for p in payloads]) as streams:
                while streams.running:
                    for _, item in streams.poll(timeout=_POLL_S):
                        if isinstance(item, ray_backend.Failed):
                            failures.append(item.message)
                            ctl.stop.remote()  # the others save and stop
                            continue
                        index, files, done, error = item
                        ray_backend.write_files(folder=jobs[index][0], files=files,
                                                last=RunFolder(jobs[index][0]).summary.name)
                        if done:
                            finished.add(index)
                            progress(index, totals[index], None)
                        if error is not None:
                            errors.append(error)
                            ctl.stop.remote()
                    if interrupts[0] > handled:
                        handled = interrupts[0]
                        if handled == 1:
                            print("\nstopping: each Ray task sends its folders back after its current episode "
                                  "(Ctrl-C again: stop now) ...", file=sys.stderr)
                            ctl.stop.remote()
                        else:
                            print("\nstopping now: the folders already written here stand", file=sys.stderr)
                            cancelled = True
                            streams.cancel()
                    for index, (done, n_tests, test) in ray.get(ctl.take.remote()).items():
                        if index not in finished:
                            new_test = test if n_tests > seen_tests[index] else None
                            seen_tests[index] = max(seen_tests[index], n_tests)
                            progress(index, done, new_test)
        finally:
            signal.signal(signal.SIGINT, previous)
    if errors:
        raise GvdnError(errors[0])
    if failures and not cancelled:
        raise GvdnError(f"a Ray training task failed ({failures[0]}); the folders the others sent back are "
                        "kept, so --resume continues from there (the failed task's folder from its last "
                        "checkpoint here)")
    return len(finished) == len(jobs)


# ---- one batch split over processes ------------------------------------------------------------


def shard_folders(out: Path, shards: int) -> list[Path]:
    return [RunFolder(Path(out)).shard(k) for k in range(shards)]


def split_runs(runs: Sequence[Run], shards: int) -> list[list[Run]]:
    """Contiguous, near-equal parts (the first ones one run longer), in order."""
    size, extra = divmod(len(runs), shards)
    ends = np.cumsum([size + (k < extra) for k in range(shards)])
    return [list(runs[end - size - (k < extra):end]) for k, end in enumerate(ends)]


def shard_jobs(out: Path, runs: Sequence[Run], shards: int) -> list[Job]:
    return list(zip(shard_folders(out, shards), split_runs(runs, shards), strict=True))


def train_sharded(out: Path, config: TrainConfig, runs: Sequence[Run], *, shards: int, workers: int,
                  resume: bool, argv: Sequence[str] | None = None, checkpoint_every_s: float = 60.0,
                  on_progress: Progress | None = None, backend: str = "local",
                  ray_address: str | None = None) -> list[RunResult] | None:
    """Train ``runs`` as ``shards`` run folders ``out/shard-K`` in ``workers`` processes (or Ray tasks),
    then merge them into ``out`` (the one-process layout); returns the results, or None when interrupted."""
    jobs = shard_jobs(out, runs, shards)
    if not train_parallel(jobs, config, workers=workers, resume=resume, argv=argv,
                          checkpoint_every_s=checkpoint_every_s, on_progress=on_progress, backend=backend,
                          ray_address=ray_address):
        return None
    return merge_shards(out, [folder for folder, _ in jobs], runs)


def merge_shards(out: Path, folders: Sequence[Path], runs: Sequence[Run]) -> list[RunResult]:
    """Write ``out``'s metrics, CSVs, policies and summary from its finished shard folders, runs renumbered."""
    merged, shards = RunFolder(out), [RunFolder(folder) for folder in folders]
    parts = [load_npz(shard.metrics, kind="metrics", follow_links=False) for shard in shards]
    arrays = {k: np.concatenate([a[k] for a, _ in parts]) if k in PER_RUN_METRICS else parts[0][0][k]
              for k in parts[0][0]}
    save_npz(merged.metrics, arrays, {**parts[0][1], "runs": runs_to_json(runs)}, kind="metrics")
    results, k = [], 0
    for shard, (_, meta) in zip(shards, parts, strict=True):
        for j in range(len(meta["runs"])):
            for kind in ("train", "test"):
                atomic_write_text(merged.run_csv(k, kind), read_text_file(shard.run_csv(j, kind), follow_links=False))
            source = shard.policy(j)
            final = load_policy(source).meta["final"]
            merged.policy(k).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(merged.policy(k), read_bytes_file(source, max_bytes=None, follow_links=False))
            results.append(RunResult(runs[k], np.array(final["rewards"]), tuple(final["order"]), int(final["steps"])))
            k += 1
    if k != len(runs):
        raise GvdnError(f"the shard folders of {out} hold {k} runs, expected {len(runs)}")
    summary = summarize(results)
    atomic_write_json(merged.summary, summary)
    atomic_write_text(merged.summary_md, format_summary(summary) + "\n")
    return results

